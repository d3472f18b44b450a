//! The feed's TCP server: one task per client, bounded in every direction.
//!
//! A client's backlog is its broadcast receiver (capacity
//! `feed.client_queue`); a client that falls behind it, or whose socket
//! will not take a write within `feed.write_timeout_ms`, gets
//! `slow_consumer` and is closed. The pipeline never waits for a client.
//! A write that blocks mid-line is finished, with the `slow_consumer` line
//! after it, by a short farewell task that owns only the socket, so the
//! client reads the error (once it reads at all) rather than a torn line
//! and EOF. Before authentication anything but `auth` gets `auth_required`
//! and a close; failed authentications are limited per peer
//! ([`AuthLimiter`]).

use std::net::IpAddr;
use std::sync::{Arc, Mutex};
use std::time::Duration;

use futures_util::StreamExt;
use tokio::io::AsyncWriteExt;
use tokio::net::tcp::OwnedWriteHalf;
use tokio::net::{TcpListener, TcpStream};
use tokio::sync::{Semaphore, broadcast, watch};
use tokio::time::{Instant, sleep_until, timeout};
use tokio_util::codec::{FramedRead, LinesCodec, LinesCodecError};
use tokio_util::sync::CancellationToken;

use crate::config::Config;
use crate::feed::auth_limit::AuthLimiter;
use crate::feed::protocol::{ClientMsg, PROTOCOL_VERSION, ServerMsg, Topic};
use crate::hazard::utc_string;
use crate::health::{Component, State};
use crate::hub::Hub;

/// Lines read from the log per replay chunk.
const REPLAY_CHUNK: usize = 10_000;

/// Accepts clients until `shutdown`; each client gets its own task.
pub async fn serve(
    listener: Arc<TcpListener>,
    hub: Arc<Hub>,
    cfg: watch::Receiver<Arc<Config>>,
    shutdown: CancellationToken,
    health: Arc<Component>,
) -> anyhow::Result<()> {
    let max_clients = cfg.borrow().feed.max_clients;
    let permits = Arc::new(Semaphore::new(max_clients));
    let clients = tokio_util::task::TaskTracker::new();
    let mut beat = tokio::time::interval(Duration::from_millis(500));
    let listening = format!("listening on {}", listener.local_addr()?);
    health.set(State::Ok, listening.clone());
    let limiter = Arc::new(Mutex::new(AuthLimiter::default()));
    loop {
        tokio::select! {
            _ = shutdown.cancelled() => break,
            _ = beat.tick() => {
                health.beat();
                let max = cfg.borrow().feed.max_auth_failures_per_minute;
                let l = limiter.lock().unwrap_or_else(|p| p.into_inner());
                let limited = l.limited_peers(std::time::Instant::now(), max);
                let msg = match l.failures {
                    0 => listening.clone(),
                    n => format!("{listening}; {n} failed authentication(s), {} connection(s) refused, {limited} peer(s) rate-limited now", l.refused),
                };
                drop(l);
                health.set(State::Ok, msg);
            },
            accepted = listener.accept() => {
                let (stream, peer) = match accepted {
                    Ok(x) => x,
                    Err(e) => {
                        // EMFILE and friends: back off instead of spinning.
                        tracing::warn!(error = %e, "feed accept failed");
                        tokio::time::sleep(Duration::from_millis(100)).await;
                        continue;
                    }
                };
                health.data(1);
                let _ = stream.set_nodelay(true);
                let c = cfg.borrow().clone();
                if c.feed.send_buffer_bytes > 0 {
                    let _ = socket2::SockRef::from(&stream).set_send_buffer_size(c.feed.send_buffer_bytes);
                }
                let allowed = limiter
                    .lock()
                    .unwrap_or_else(|p| p.into_inner())
                    .allow(peer.ip(), std::time::Instant::now(), c.feed.max_auth_failures_per_minute);
                if !allowed {
                    tokio::spawn(refuse(stream, ServerMsg::error(
                        "auth_rate_limited",
                        format!("more than {} failed authentications from {} within a minute; try again later", c.feed.max_auth_failures_per_minute, peer.ip()),
                    )));
                    continue;
                }
                match permits.clone().try_acquire_owned() {
                    Ok(permit) => {
                        let hub = hub.clone();
                        let cfg = cfg.clone();
                        let shutdown = shutdown.clone();
                        let limiter = limiter.clone();
                        clients.spawn(async move {
                            tracing::debug!(%peer, "feed client connected");
                            let client = Client::new(permit, stream, hub, cfg, shutdown, (peer.ip(), limiter));
                            match client.run().await {
                                Ok(reason) => tracing::info!(%peer, %reason, "feed client closed"),
                                Err(e) => tracing::info!(%peer, error = %e, "feed client dropped"),
                            }
                        });
                    }
                    Err(_) => {
                        tokio::spawn(refuse(stream, ServerMsg::error(
                            "too_many_clients",
                            format!("the feed serves at most {max_clients} clients"),
                        )));
                    }
                }
            }
        }
    }
    clients.close();
    // Clients see the same token and send their goodbye; do not wait on a
    // client that will not read it.
    let _ = timeout(Duration::from_millis(1000), clients.wait()).await;
    Ok(())
}

async fn refuse(stream: TcpStream, msg: ServerMsg) {
    let (mut rd, mut wr) = stream.into_split();
    let _ = timeout(
        Duration::from_secs(1),
        wr.write_all(msg.to_line().as_bytes()),
    )
    .await;
    linger_close(&mut rd, wr).await;
}

/// How long a closing connection drains what the client still sends.
const LINGER: Duration = Duration::from_millis(500);

/// Closes after a last message so that the client can read it: our side
/// is shut down first (the client sees EOF after the message), and what
/// the client has sent meanwhile is read and dropped for a moment. Closing
/// with unread input makes the kernel send a reset instead of a FIN, and
/// a reset discards whatever the client had not read yet — the error line
/// it most needs.
async fn linger_close(rd: &mut tokio::net::tcp::OwnedReadHalf, mut wr: OwnedWriteHalf) {
    use tokio::io::AsyncReadExt;
    let _ = timeout(Duration::from_millis(200), wr.shutdown()).await;
    let mut sink = [0u8; 4096];
    let _ = timeout(LINGER, async {
        while matches!(rd.read(&mut sink).await, Ok(n) if n > 0) {}
    })
    .await;
}

/// Compares secrets in time independent of where they differ.
pub fn constant_time_eq(a: &[u8], b: &[u8]) -> bool {
    let mut diff = (a.len() ^ b.len()) as u8 | ((a.len() ^ b.len()) >> 8) as u8;
    for i in 0..a.len().max(b.len()) {
        let x = a.get(i).copied().unwrap_or(0);
        let y = b.get(i).copied().unwrap_or(0xff);
        diff |= x ^ y;
    }
    diff == 0 && a.len() == b.len()
}

struct Client {
    /// The client's slot under `max_clients`. First field, so it is freed
    /// before the socket closes: a client that sees the close and connects
    /// again finds its slot free.
    _permit: tokio::sync::OwnedSemaphorePermit,
    lines: FramedRead<tokio::net::tcp::OwnedReadHalf, LinesCodec>,
    wr: OwnedWriteHalf,
    hub: Arc<Hub>,
    cfg: watch::Receiver<Arc<Config>>,
    shutdown: CancellationToken,
    authed: bool,
    topics: Vec<Topic>,
    live: Option<broadcast::Receiver<Outbound>>,
    last_seq: u64,
    /// The peer's address and the shared failed-authentication limiter.
    peer: (IpAddr, Arc<Mutex<AuthLimiter>>),
    /// The rest of a line whose write blocked past the write timeout.
    stalled: Option<Vec<u8>>,
    /// `slow_consumer` was (being) sent.
    told_slow: bool,
    /// When the last `get_map` was answered (its rate limit).
    last_map_request: Option<Instant>,
}

/// How long a dropped slow consumer's socket is given to take the rest of
/// its last line and the `slow_consumer` error.
const FAREWELL: Duration = Duration::from_secs(5);

/// Finishes a blocked client's torn line, adds the error, and closes.
async fn farewell(mut wr: OwnedWriteHalf, tail: Vec<u8>) {
    let _ = timeout(FAREWELL, async {
        wr.write_all(&tail).await?;
        wr.shutdown().await
    })
    .await;
}

use crate::hub::Outbound;

/// Why the connection ended, for the log.
type Reason = &'static str;

enum Flow {
    Continue,
    Close(Reason),
}

impl Client {
    fn new(
        permit: tokio::sync::OwnedSemaphorePermit,
        stream: TcpStream,
        hub: Arc<Hub>,
        cfg: watch::Receiver<Arc<Config>>,
        shutdown: CancellationToken,
        peer: (IpAddr, Arc<Mutex<AuthLimiter>>),
    ) -> Client {
        let max_line = cfg.borrow().feed.max_line_bytes;
        let (rd, wr) = stream.into_split();
        let authed = cfg.borrow().feed.auth_token.is_none();
        Client {
            _permit: permit,
            lines: FramedRead::new(rd, LinesCodec::new_with_max_length(max_line)),
            wr,
            hub,
            cfg,
            shutdown,
            authed,
            topics: Vec::new(),
            live: None,
            last_seq: 0,
            peer,
            stalled: None,
            told_slow: false,
            last_map_request: None,
        }
    }

    fn feed_cfg(&self) -> crate::config::FeedConfig {
        self.cfg.borrow().feed.clone()
    }

    /// Writes one line within the write timeout; on a timeout, keeps what
    /// is left of it for the farewell.
    async fn send(&mut self, line: &str) -> anyhow::Result<()> {
        let t = Duration::from_millis(self.feed_cfg().write_timeout_ms);
        let deadline = Instant::now() + t;
        let bytes = line.as_bytes();
        let mut written = 0;
        while written < bytes.len() {
            match tokio::time::timeout_at(deadline, self.wr.write(&bytes[written..])).await {
                Ok(Ok(0)) => anyhow::bail!("the client closed its end"),
                Ok(Ok(n)) => written += n,
                Ok(Err(e)) => return Err(e.into()),
                Err(_) => {
                    self.stalled = Some(bytes[written..].to_vec());
                    anyhow::bail!("slow consumer: write blocked for {t:?}");
                }
            }
        }
        Ok(())
    }

    async fn send_msg(&mut self, msg: &ServerMsg) -> anyhow::Result<()> {
        self.send(&msg.to_line()).await
    }

    /// The session; a client dropped for a blocked write gets its
    /// farewell (module doc).
    async fn run(mut self) -> anyhow::Result<Reason> {
        let r = self.session().await;
        let Some(mut tail) = self.stalled.take() else {
            if r.is_ok() {
                // A close we chose (an error line, goodbye): let it arrive.
                let Client {
                    _permit, lines, wr, ..
                } = self;
                drop(_permit);
                let mut rd = lines.into_inner();
                linger_close(&mut rd, wr).await;
            }
            return r;
        };
        if !self.told_slow {
            let t = self.feed_cfg().write_timeout_ms;
            let msg = ServerMsg::error(
                "slow_consumer",
                format!(
                    "a write blocked for {t} ms; reconnect with since_seq {}",
                    self.last_seq
                ),
            );
            tail.extend_from_slice(msg.to_line().as_bytes());
        }
        let Client { _permit, wr, .. } = self;
        // The slot is free at once; the farewell holds only the socket.
        drop(_permit);
        tokio::spawn(farewell(wr, tail));
        Ok("slow consumer")
    }

    async fn session(&mut self) -> anyhow::Result<Reason> {
        let c = self.cfg.borrow().clone();
        self.send_msg(&ServerMsg::Hello {
            protocol_version: PROTOCOL_VERSION,
            daemon_version: env!("CARGO_PKG_VERSION").into(),
            robot: c.robot.name.clone(),
            seq: self.hub.seq(),
            auth_required: !self.authed,
            heartbeat_period_ms: Some(c.feed.heartbeat_period_ms),
        })
        .await?;
        let mut heartbeat =
            tokio::time::interval(Duration::from_millis(c.feed.heartbeat_period_ms));
        heartbeat.tick().await;
        let mut idle_deadline = Instant::now() + Duration::from_millis(c.feed.idle_timeout_ms);
        loop {
            tokio::select! {
                _ = self.shutdown.cancelled() => {
                    self.send_msg(&ServerMsg::Goodbye { reason: "shutdown".into() }).await?;
                    return Ok("shutdown");
                }
                _ = sleep_until(idle_deadline) => {
                    let ms = self.feed_cfg().idle_timeout_ms;
                    self.send_msg(&ServerMsg::error("idle_timeout", format!("nothing received for {ms} ms; send ping to stay connected"))).await?;
                    return Ok("idle timeout");
                }
                _ = heartbeat.tick() => {
                    let hb = ServerMsg::Heartbeat { seq: self.hub.seq(), time: utc_string(std::time::SystemTime::now()) };
                    self.send_msg(&hb).await?;
                }
                out = recv_live(&mut self.live) => {
                    match out {
                        Ok(o) => {
                            if !self.topics.contains(&o.topic) { continue; }
                            if let Some(seq) = o.seq {
                                if seq <= self.last_seq { continue; }
                                self.last_seq = seq;
                            }
                            self.send(&o.line).await?;
                        }
                        Err(broadcast::error::RecvError::Lagged(n)) => {
                            self.told_slow = true;
                            self.send_msg(&ServerMsg::error("slow_consumer", format!("fell {n} messages behind; reconnect with since_seq {}", self.last_seq))).await?;
                            return Ok("slow consumer");
                        }
                        Err(broadcast::error::RecvError::Closed) => return Ok("hub closed"),
                    }
                }
                line = self.lines.next() => {
                    idle_deadline = Instant::now() + Duration::from_millis(self.feed_cfg().idle_timeout_ms);
                    match line {
                        None => return Ok("client closed"),
                        Some(Err(LinesCodecError::MaxLineLengthExceeded)) => {
                            let max = self.feed_cfg().max_line_bytes;
                            self.send_msg(&ServerMsg::error("line_too_long", format!("lines are limited to {max} bytes"))).await?;
                            return Ok("line too long");
                        }
                        Some(Err(LinesCodecError::Io(e))) if e.kind() == std::io::ErrorKind::InvalidData => {
                            // The line codec cannot resynchronise after bytes
                            // that are not UTF-8: say so, then close.
                            self.send_msg(&ServerMsg::error("bad_request", "a line is not valid UTF-8 (the protocol is JSON lines); closing")).await?;
                            return Ok("invalid UTF-8");
                        }
                        Some(Err(LinesCodecError::Io(e))) => return Err(e.into()),
                        Some(Ok(l)) => {
                            if let Flow::Close(r) = self.handle_line(&l).await? {
                                return Ok(r);
                            }
                        }
                    }
                }
            }
        }
    }

    async fn handle_line(&mut self, line: &str) -> anyhow::Result<Flow> {
        if line.trim().is_empty() {
            return Ok(Flow::Continue);
        }
        let msg: Option<ClientMsg> = match serde_json::from_str(line) {
            Ok(m) => Some(m),
            Err(_) if !self.authed => None,
            Err(e) => {
                self.send_msg(&ServerMsg::error("bad_request", e.to_string()))
                    .await?;
                return Ok(Flow::Continue);
            }
        };
        if !self.authed {
            let Some(ClientMsg::Auth { token }) = msg else {
                self.send_msg(&ServerMsg::error(
                    "auth_required",
                    "send {\"type\":\"auth\",\"token\":...} first",
                ))
                .await?;
                return Ok(Flow::Close("unauthenticated"));
            };
            let expected = self.feed_cfg().auth_token.unwrap_or_default();
            if constant_time_eq(token.as_bytes(), expected.as_bytes()) {
                self.authed = true;
                self.send_msg(&ServerMsg::Authenticated).await?;
                return Ok(Flow::Continue);
            }
            self.peer
                .1
                .lock()
                .unwrap_or_else(|p| p.into_inner())
                .failed(self.peer.0, std::time::Instant::now());
            self.send_msg(&ServerMsg::error("auth_failed", "wrong token"))
                .await?;
            return Ok(Flow::Close("auth failed"));
        }
        let Some(msg) = msg else {
            return Ok(Flow::Continue);
        };
        match msg {
            ClientMsg::Auth { .. } => self.send_msg(&ServerMsg::Authenticated).await?,
            ClientMsg::Ping { id } => self.send_msg(&ServerMsg::Pong { id }).await?,
            ClientMsg::Subscribe { topics, since_seq } => self.subscribe(topics, since_seq).await?,
            ClientMsg::GetMap { layers } => self.get_map(layers).await?,
            ClientMsg::Ingest {
                readings,
                pose,
                odometry,
            } => {
                let now = vlp16::source::now_ns();
                if let Some(p) = pose.filter(|_| !self.hub.slam_owns_pose(now)) {
                    self.hub.set_pose_from(p, now, "ingest");
                }
                if let Some(o) = odometry {
                    self.hub.push_odometry(o, vlp16::source::now_ns(), "ingest");
                }
                let known: Vec<String> = self
                    .cfg
                    .borrow()
                    .monitors
                    .gas
                    .species
                    .iter()
                    .map(|s| s.name.clone())
                    .collect();
                let (ok, bad): (Vec<_>, Vec<_>) = readings.into_iter().partition(|r| {
                    r.species.as_ref().is_none_or(|s| known.contains(s))
                        && r.ppm.is_none_or(f64::is_finite)
                });
                let accepted = ok.len();
                if !ok.is_empty() {
                    self.hub.push_readings(ok);
                }
                if !bad.is_empty() {
                    let names: Vec<String> = bad.iter().filter_map(|r| r.species.clone()).collect();
                    self.send_msg(&ServerMsg::error(
                        "unknown_species",
                        format!("rejected {} reading(s): unknown species or bad value {names:?}; configured: {known:?}", bad.len()),
                    ))
                    .await?;
                }
                self.send_msg(&ServerMsg::Ingested { accepted }).await?;
            }
        }
        Ok(Flow::Continue)
    }

    async fn subscribe(&mut self, topics: Vec<Topic>, since: Option<u64>) -> anyhow::Result<()> {
        // Subscribe before reading history so nothing falls in between;
        // the seq check in `run` drops the overlap.
        self.live = Some(self.hub.subscribe());
        self.topics = topics.clone();
        let mut replayed = 0u64;
        if topics.contains(&Topic::Hazards) {
            match since {
                Some(since) => {
                    let dir = self.hub.log_dir.clone();
                    let max_files = self.hub.log_max_files;
                    let mut from = since;
                    let mut first = true;
                    loop {
                        let d = dir.clone();
                        let (lines, complete) = tokio::task::spawn_blocking(move || {
                            crate::hazlog::read_since(&d, max_files, from, REPLAY_CHUNK)
                        })
                        .await??;
                        if first && !complete {
                            self.send_msg(&ServerMsg::error(
                                "history_truncated",
                                format!("events after seq {since} were partly rotated out of the log; replaying what is kept"),
                            ))
                            .await?;
                        }
                        first = false;
                        let n = lines.len();
                        for (seq, line) in lines {
                            self.send(&line).await?;
                            from = seq;
                            replayed += 1;
                        }
                        if n < REPLAY_CHUNK {
                            break;
                        }
                    }
                    self.last_seq = from;
                }
                None => {
                    let (seq, active) = self.hub.snapshot();
                    for (_, line) in active {
                        self.send(&line).await?;
                        replayed += 1;
                    }
                    self.last_seq = seq;
                }
            }
        }
        if topics.contains(&Topic::Map) {
            let snap = self.hub.map.borrow().clone();
            if let Some(snap) = snap {
                self.send(&snap.info_line()).await?;
                replayed += 1;
            }
        }
        let seq = self.last_seq;
        self.send_msg(&ServerMsg::Subscribed {
            topics,
            seq,
            replayed,
        })
        .await
    }
}

impl Client {
    /// Answers `get_map`: the latest snapshot's `map_info`, then its
    /// layers as `map_layer` chunks, at most once per
    /// `map.request_min_interval_ms`.
    async fn get_map(&mut self, layers: Option<Vec<String>>) -> anyhow::Result<()> {
        let snap = self.hub.map.borrow().clone();
        let Some(snap) = snap else {
            return self
                .send_msg(&ServerMsg::error(
                    "no_map",
                    "no map yet: [map] is disabled or no rotation has been mapped",
                ))
                .await;
        };
        let names: Vec<&str> = snap
            .stitched
            .layers
            .iter()
            .map(|l| l.name.as_str())
            .collect();
        let wanted: Vec<usize> = match &layers {
            None => (0..names.len()).collect(),
            Some(ls) => {
                let unknown: Vec<&String> =
                    ls.iter().filter(|l| !names.contains(&l.as_str())).collect();
                if !unknown.is_empty() {
                    return self
                        .send_msg(&ServerMsg::error(
                            "unknown_layer",
                            format!("no layer {unknown:?}; the map has {names:?}"),
                        ))
                        .await;
                }
                ls.iter()
                    .filter_map(|l| names.iter().position(|n| n == l))
                    .collect()
            }
        };
        // A bad request is answered at once; only answers are limited.
        let min = Duration::from_millis(self.cfg.borrow().map.request_min_interval_ms);
        if let Some(at) = self.last_map_request
            && at.elapsed() < min
        {
            let wait = min - at.elapsed();
            return self
                .send_msg(&ServerMsg::error(
                    "rate_limited",
                    format!(
                        "one get_map per {} ms; ask again in {} ms",
                        min.as_millis(),
                        wait.as_millis() + 1
                    ),
                ))
                .await;
        }
        self.last_map_request = Some(Instant::now());
        // Encoding is CPU work, once per snapshot whoever asks.
        let s = snap.clone();
        tokio::task::spawn_blocking(move || {
            s.layer_lines();
        })
        .await?;
        // The chunks' grid: the snapshot may be newer than the last
        // `map_info` this client saw.
        self.send(&snap.info_line()).await?;
        for k in wanted {
            for line in &snap.layer_lines()[k] {
                self.send(line).await?;
            }
        }
        Ok(())
    }
}

async fn recv_live(
    live: &mut Option<broadcast::Receiver<Outbound>>,
) -> Result<Outbound, broadcast::error::RecvError> {
    match live {
        Some(rx) => rx.recv().await,
        None => std::future::pending().await,
    }
}

#[cfg(test)]
mod tests {
    use super::constant_time_eq;

    #[test]
    fn constant_time_eq_is_equality() {
        assert!(constant_time_eq(b"secret-token", b"secret-token"));
        assert!(!constant_time_eq(b"secret-token", b"secret-tokex"));
        assert!(!constant_time_eq(b"secret", b"secret-token"));
        assert!(!constant_time_eq(b"", b"x"));
        assert!(constant_time_eq(b"", b""));
    }
}
