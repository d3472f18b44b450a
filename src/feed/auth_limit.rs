//! Failed authentications, limited per peer address.
//!
//! A token guessed at 490 attempts a second is a token found; a peer that
//! fails `max` times within a minute has its connections refused for the
//! rest of that minute. Per address, not per connection: reconnecting does
//! not reset it. Pure bookkeeping over instants, so it is unit-tested
//! without sockets.

use std::collections::HashMap;
use std::net::IpAddr;
use std::time::{Duration, Instant};

/// The window failures are counted in.
pub const WINDOW: Duration = Duration::from_secs(60);
/// Peers remembered at most; past it, expired windows are pruned first and
/// then the oldest window goes (a flood of spoofed addresses cannot grow it).
const MAX_PEERS: usize = 4096;

/// Per-peer failure counts, and totals for health.
#[derive(Debug, Default)]
pub struct AuthLimiter {
    peers: HashMap<IpAddr, (Instant, u32)>,
    /// Failed authentications since start-up.
    pub failures: u64,
    /// Connections refused for too many failures since start-up.
    pub refused: u64,
}

impl AuthLimiter {
    /// Notes a failed authentication from `peer`.
    pub fn failed(&mut self, peer: IpAddr, now: Instant) {
        self.failures += 1;
        if self.peers.len() >= MAX_PEERS && !self.peers.contains_key(&peer) {
            self.peers
                .retain(|_, (t, _)| now.duration_since(*t) < WINDOW);
            if self.peers.len() >= MAX_PEERS
                && let Some(oldest) = self
                    .peers
                    .iter()
                    .min_by_key(|(_, (t, _))| *t)
                    .map(|(p, _)| *p)
            {
                self.peers.remove(&oldest);
            }
        }
        let e = self.peers.entry(peer).or_insert((now, 0));
        if now.duration_since(e.0) >= WINDOW {
            *e = (now, 0);
        }
        e.1 += 1;
    }

    /// Whether `peer` may connect; `max` failures a minute (0: no limit).
    /// A refusal is counted.
    pub fn allow(&mut self, peer: IpAddr, now: Instant, max: u32) -> bool {
        let limited = max > 0
            && self
                .peers
                .get(&peer)
                .is_some_and(|(t, n)| now.duration_since(*t) < WINDOW && *n >= max);
        self.refused += u64::from(limited);
        !limited
    }

    /// Peers refused right now.
    pub fn limited_peers(&self, now: Instant, max: u32) -> usize {
        match max {
            0 => 0,
            _ => self
                .peers
                .values()
                .filter(|(t, n)| now.duration_since(*t) < WINDOW && *n >= max)
                .count(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_peer_is_refused_after_max_failures_until_the_minute_is_over() {
        let (a, b): (IpAddr, IpAddr) = ("10.0.0.1".parse().unwrap(), "10.0.0.2".parse().unwrap());
        let t0 = Instant::now();
        let mut l = AuthLimiter::default();
        for i in 0..5 {
            assert!(l.allow(a, t0, 5), "attempt {i}");
            l.failed(a, t0);
        }
        assert!(!l.allow(a, t0 + Duration::from_secs(30), 5));
        assert!(l.allow(b, t0, 5), "per peer");
        assert_eq!(l.limited_peers(t0, 5), 1);
        assert!(l.allow(a, t0 + WINDOW, 5), "the window is over");
        assert!(l.allow(a, t0, 0), "0 is no limit");
        assert_eq!((l.failures, l.refused), (5, 1));
    }

    #[test]
    fn the_table_of_peers_is_bounded() {
        let t0 = Instant::now();
        let mut l = AuthLimiter::default();
        for i in 0..(MAX_PEERS as u32 + 100) {
            l.failed(IpAddr::from(i.to_be_bytes()), t0);
        }
        assert!(l.peers.len() <= MAX_PEERS);
    }
}
