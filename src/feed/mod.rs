//! The hazard feed: the operator station's TCP protocol (docs/protocol.md).

pub mod auth_limit;
pub mod client;
pub mod map_codec;
pub mod protocol;
pub mod server;
