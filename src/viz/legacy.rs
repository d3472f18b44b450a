//! Viewers that speak the Foxglove WebSocket protocol under its old name.
//!
//! The Foxglove SDK's server negotiates the subprotocol `foxglove.sdk.v1`
//! (or `foxglove.sdk.v1.1`). Lichtblick (1.10.8, checked here) and older
//! Foxglove releases offer only `foxglove.websocket.v1`, the same protocol
//! under its earlier name, and the SDK answers them with a 400. The live
//! view therefore listens itself and relays each connection to the SDK's
//! server on loopback; before the relay becomes a plain byte pipe it
//! rewrites the handshake of a viewer that offered only the old name
//! (the request's `Sec-WebSocket-Protocol` to `foxglove.sdk.v1`, the
//! answer's back to `foxglove.websocket.v1`). Everything after the
//! handshake passes untouched. Pure: the relay's I/O is the task's.

/// The old name of the protocol.
pub const LEGACY: &str = "foxglove.websocket.v1";
/// The name the SDK's server accepts for the same protocol.
pub const CURRENT: &str = "foxglove.sdk.v1";

/// The largest handshake head read before giving up, bytes.
pub const MAX_HEAD: usize = 16 * 1024;

/// The length of an HTTP head (through its blank line) at the start of
/// `buf`, once it is all there.
pub fn head_len(buf: &[u8]) -> Option<usize> {
    buf.windows(4).position(|w| w == b"\r\n\r\n").map(|p| p + 4)
}

/// Whether a header line is `Sec-WebSocket-Protocol` (any case), with its
/// value.
fn protocol_value(line: &str) -> Option<&str> {
    let (name, value) = line.split_once(':')?;
    name.trim()
        .eq_ignore_ascii_case("sec-websocket-protocol")
        .then(|| value.trim())
}

/// The upgrade request with the old subprotocol name replaced by the
/// current one, if the viewer offered the old name and none the server
/// knows; `None` when the request needs no change.
pub fn rewrite_request(head: &str) -> Option<String> {
    let offered: Vec<&str> = head
        .split("\r\n")
        .filter_map(protocol_value)
        .flat_map(|v| v.split(','))
        .map(str::trim)
        .collect();
    let knows_current = offered.iter().any(|p| p.starts_with("foxglove.sdk."));
    if knows_current || !offered.contains(&LEGACY) {
        return None;
    }
    let lines: Vec<String> = head
        .split("\r\n")
        .map(|line| match protocol_value(line) {
            Some(_) => format!("Sec-WebSocket-Protocol: {CURRENT}"),
            None => line.to_string(),
        })
        .collect();
    Some(lines.join("\r\n"))
}

/// The server's answer to a rewritten request with the subprotocol it
/// chose named as the viewer asked.
pub fn rewrite_response(head: &str) -> String {
    head.split("\r\n")
        .map(|line| match protocol_value(line) {
            Some(v) if v == CURRENT => format!("Sec-WebSocket-Protocol: {LEGACY}"),
            _ => line.to_string(),
        })
        .collect::<Vec<_>>()
        .join("\r\n")
}

#[cfg(test)]
mod tests {
    use super::*;

    const REQUEST: &str = "GET / HTTP/1.1\r\nHost: 127.0.0.1:8765\r\nConnection: Upgrade\r\nUpgrade: websocket\r\nsec-websocket-protocol: foxglove.websocket.v1\r\nSec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==\r\nSec-WebSocket-Version: 13\r\n\r\n";

    #[test]
    fn an_old_viewer_is_offered_under_the_current_name_and_answered_under_its_own() {
        assert_eq!(head_len(REQUEST.as_bytes()), Some(REQUEST.len()));
        assert_eq!(head_len(&REQUEST.as_bytes()[..40]), None);
        let req = rewrite_request(REQUEST).expect("rewritten");
        assert!(req.contains("\r\nSec-WebSocket-Protocol: foxglove.sdk.v1\r\n"));
        assert!(!req.contains(LEGACY));
        // Every other line, and the blank line that ends the head, stay.
        assert!(req.ends_with("Sec-WebSocket-Version: 13\r\n\r\n"));
        assert!(req.contains("Sec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==\r\n"));
        let res = rewrite_response(
            "HTTP/1.1 101 Switching Protocols\r\nUpgrade: websocket\r\nSec-WebSocket-Protocol: foxglove.sdk.v1\r\nSec-WebSocket-Accept: s3pPLMBiTxaQ9kYGzzhZRbK+xOo=\r\n\r\n",
        );
        assert!(res.contains("\r\nSec-WebSocket-Protocol: foxglove.websocket.v1\r\n"));
        assert!(res.ends_with("xOo=\r\n\r\n"));
    }

    #[test]
    fn a_viewer_that_knows_the_current_name_passes_untouched() {
        let both = REQUEST.replace(
            "foxglove.websocket.v1",
            "foxglove.websocket.v1, foxglove.sdk.v1.1",
        );
        assert_eq!(rewrite_request(&both), None);
        let other = REQUEST.replace("foxglove.websocket.v1", "chat");
        assert_eq!(rewrite_request(&other), None);
        let none = REQUEST.replace("sec-websocket-protocol: foxglove.websocket.v1\r\n", "");
        assert_eq!(rewrite_request(&none), None);
    }
}
