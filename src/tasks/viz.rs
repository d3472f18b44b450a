//! The live-view task (`[viz]`, cargo feature `viz`): a Foxglove WebSocket
//! server publishing the recording's processed channels, decimated for
//! the link ([`crate::viz`]).
//!
//! The sensor tasks hand their data to the hub's tap ([`crate::record::
//! Tap::viz`]), which only `try_send`s into a bounded queue; one thread
//! decimates, encodes (the recording's own encoders) and logs into the
//! server's channels, and only for channels some viewer subscribed to.
//! The SDK queues per viewer, dropping a slow viewer's oldest messages
//! (`client_backlog`), so neither a slow viewer nor a stuck one ever
//! reaches back into the pipeline.
//!
//! A viewer that subscribes late gets the active hazards and the latest
//! map at once, to itself only: they change seldom, and a view without
//! them would look like a building without hazards.

use std::time::Duration;

use crate::health::State;
use crate::supervisor::TaskCtx;

/// The supervised live-view task.
pub async fn run(ctx: TaskCtx) -> anyhow::Result<()> {
    if !ctx.wait_enabled(|c| c.viz.enabled).await {
        return Ok(());
    }
    serve(ctx).await
}

#[cfg(not(feature = "viz"))]
async fn serve(ctx: TaskCtx) -> anyhow::Result<()> {
    tracing::warn!(
        "viz.enabled = true, but this build has no live view: build with `--features viz`"
    );
    ctx.health.set(
        State::Disabled,
        "viz.enabled, but built without the `viz` feature",
    );
    while ctx.sleep(Duration::from_secs(1)).await {
        ctx.health.beat();
    }
    Ok(())
}

#[cfg(feature = "viz")]
async fn serve(ctx: TaskCtx) -> anyhow::Result<()> {
    use std::sync::Arc;
    use std::sync::atomic::Ordering;
    use std::time::Instant;

    use crate::record::Item;

    let cfg = ctx.config().viz.clone();
    let addr: std::net::SocketAddr = cfg
        .bind
        .parse()
        .map_err(|e| anyhow::anyhow!("viz.bind {:?}: {e}", cfg.bind))?;
    let fctx = foxglove::Context::new();
    let channels = Arc::new(server::Channels::new(&fctx)?);
    let late = Arc::new(server::LateSubscribers::default());
    // Viewers connect to our listener, which relays them to the SDK's
    // server on loopback, renaming the subprotocol for those that offer
    // only its old name (viz::legacy).
    let listener = tokio::net::TcpListener::bind(addr)
        .await
        .map_err(|e| anyhow::anyhow!("viz.bind {}: {e}", cfg.bind))?;
    let local = listener.local_addr()?;
    let server = foxglove::WebSocketServer::new()
        .name(format!("hazardd {}", ctx.config().robot.name))
        .context(&fctx)
        .bind("127.0.0.1", 0)
        .message_backlog_size(cfg.client_backlog)
        .listener(late.clone())
        .tokio_runtime(&tokio::runtime::Handle::current())
        .start()
        .await
        .map_err(|e| anyhow::anyhow!("the live view's server on loopback: {e}"))?;
    let upstream = std::net::SocketAddr::from(([127, 0, 0, 1], server.port()));
    let relay = tokio::spawn(relay::accept(listener, upstream));
    let url = format!("ws://{local}");
    tracing::info!(%url, "live view: open it in Foxglove or Lichtblick");

    let stats = ctx.hub.tap.viz.stats.clone();
    let live = Arc::new(std::sync::Mutex::new(cfg.clone()));
    let (tx, rx) = std::sync::mpsc::sync_channel(cfg.queue.max(1));
    let publisher = {
        let (channels, late, hub, live, stats) = (
            channels.clone(),
            late.clone(),
            ctx.hub.clone(),
            live.clone(),
            stats.clone(),
        );
        std::thread::Builder::new()
            .name("hazardd-viz".into())
            .spawn(move || server::publish(rx, &channels, &late, &hub, &live, &stats))?
    };
    ctx.hub.tap.viz.start(tx);
    let mut lines = ctx.hub.subscribe();
    let mut tick = tokio::time::interval(Duration::from_millis(500));
    let mut map_mark: (Option<u64>, Instant) = (None, Instant::now());
    let mut reported = (0u64, 0u64);
    loop {
        tokio::select! {
            _ = ctx.shutdown.cancelled() => break,
            l = lines.recv() => if !ctx.hub.tap.viz.feed_line(l) {
                break;
            },
            _ = tick.tick() => {
                ctx.health.beat();
                let now_cfg = ctx.config().viz.clone();
                if map_mark.1.elapsed() >= Duration::from_millis(now_cfg.map_period_ms) {
                    let snap = ctx.hub.map.borrow().clone();
                    if let Some(s) = snap.filter(|s| Some(s.version) != map_mark.0) {
                        map_mark = (Some(s.version), Instant::now());
                        ctx.hub.tap.viz.send(Item::Map {
                            log_ns: vlp16::source::now_ns().max(0) as u64,
                            snapshot: s,
                        });
                    }
                }
                if let Ok(mut g) = live.lock() {
                    *g = now_cfg;
                }
                if publisher.is_finished() {
                    anyhow::bail!("the live view's thread stopped");
                }
                let (w, d) = stats.report(&ctx.health, &mut reported);
                ctx.health.set(
                    State::Ok,
                    format!(
                        "{url}: {} viewer(s), {w} messages ({:.1} MiB), {d} dropped before sending",
                        server.client_count(),
                        stats.bytes.load(Ordering::Relaxed) as f64 / (1024.0 * 1024.0),
                    ),
                );
            }
        }
    }
    ctx.hub.tap.viz.stop();
    relay.abort();
    let _ = tokio::task::spawn_blocking(move || publisher.join()).await;
    server.stop().wait().await;
    Ok(())
}

#[cfg(feature = "viz")]
mod relay {
    //! The viewers' listener: each connection relayed to the SDK's server,
    //! its handshake renamed for an old viewer ([`crate::viz::legacy`]).

    use std::net::SocketAddr;
    use std::time::Duration;

    use tokio::io::{AsyncRead, AsyncReadExt, AsyncWriteExt};
    use tokio::net::{TcpListener, TcpStream};

    use crate::viz::legacy::{MAX_HEAD, head_len, rewrite_request, rewrite_response};

    /// How long a viewer may take to send its handshake.
    const HANDSHAKE: Duration = Duration::from_secs(10);

    /// Accepts viewers until aborted; a failed accept (out of file
    /// descriptors) is retried after a pause, never the end of the view.
    pub(super) async fn accept(listener: TcpListener, upstream: SocketAddr) {
        loop {
            match listener.accept().await {
                Ok((client, peer)) => {
                    tokio::spawn(async move {
                        if let Err(e) = relay(client, upstream).await {
                            tracing::debug!(%peer, error = %e, "live view connection ended");
                        }
                    });
                }
                Err(e) => {
                    tracing::warn!(error = %e, "live view: accept failed");
                    tokio::time::sleep(Duration::from_millis(200)).await;
                }
            }
        }
    }

    /// Reads an HTTP head (and whatever came after it) from `s`.
    async fn read_head(s: &mut (impl AsyncRead + Unpin)) -> std::io::Result<(Vec<u8>, usize)> {
        let mut buf = Vec::with_capacity(2048);
        let mut chunk = [0u8; 2048];
        loop {
            if let Some(n) = head_len(&buf) {
                return Ok((buf, n));
            }
            if buf.len() > MAX_HEAD {
                return Err(std::io::Error::other("handshake head too long"));
            }
            let n = s.read(&mut chunk).await?;
            if n == 0 {
                return Err(std::io::ErrorKind::UnexpectedEof.into());
            }
            buf.extend_from_slice(&chunk[..n]);
        }
    }

    async fn relay(mut client: TcpStream, upstream: SocketAddr) -> std::io::Result<()> {
        client.set_nodelay(true)?;
        let (buf, n) = tokio::time::timeout(HANDSHAKE, read_head(&mut client))
            .await
            .map_err(|_| std::io::Error::from(std::io::ErrorKind::TimedOut))??;
        let rewritten = std::str::from_utf8(&buf[..n])
            .ok()
            .and_then(rewrite_request);
        let mut server = TcpStream::connect(upstream).await?;
        server.set_nodelay(true)?;
        match &rewritten {
            Some(head) => server.write_all(head.as_bytes()).await?,
            None => server.write_all(&buf[..n]).await?,
        }
        server.write_all(&buf[n..]).await?;
        if rewritten.is_some() {
            let (answer, m) = read_head(&mut server).await?;
            match std::str::from_utf8(&answer[..m]) {
                Ok(head) => client.write_all(rewrite_response(head).as_bytes()).await?,
                Err(_) => client.write_all(&answer[..m]).await?,
            }
            client.write_all(&answer[m..]).await?;
        }
        tokio::io::copy_bidirectional(&mut client, &mut server).await?;
        Ok(())
    }
}

#[cfg(feature = "viz")]
mod server {
    //! The server side: the channels, the late subscribers, the publishing
    //! thread.

    use std::sync::atomic::Ordering;
    use std::sync::mpsc::{Receiver, RecvTimeoutError};
    use std::sync::{Arc, Mutex};
    use std::time::Duration;

    use foxglove::{PartialMetadata, RawChannel, SinkId};

    use crate::hub::Hub;
    use crate::record::encode::{self, CHANNELS, Channel};
    use crate::record::{Item, Stats};
    use crate::viz::VizConfig;
    use crate::viz::decimate::{Decimator, thin_step};

    /// The channels a viewer sees: the recording's processed ones.
    const LIVE: [Channel; 9] = [
        Channel::Thermal,
        Channel::LidarPoints,
        Channel::ScanFused,
        Channel::ScanTempered,
        Channel::Tf,
        Channel::Hazards,
        Channel::HazardEvents,
        Channel::Health,
        Channel::Map,
    ];

    /// The server's channels, by [`Channel`].
    pub struct Channels(Vec<Option<Arc<RawChannel>>>);

    impl Channels {
        /// Advertises the live channels in `ctx`.
        pub fn new(ctx: &Arc<foxglove::Context>) -> anyhow::Result<Self> {
            let mut v = vec![None; CHANNELS.len()];
            for spec in encode::topics() {
                if LIVE.contains(&spec.channel) {
                    let ch = ctx
                        .channel_builder(spec.topic)
                        .message_encoding(spec.message_encoding)
                        .schema(spec.schema)
                        .build_raw()?;
                    v[spec.channel as usize] = Some(ch);
                }
            }
            Ok(Channels(v))
        }

        fn get(&self, c: Channel) -> Option<&Arc<RawChannel>> {
            self.0.get(c as usize).and_then(|c| c.as_ref())
        }

        /// Whether a viewer subscribed to any channel `item` becomes.
        fn wanted(&self, item: &Item) -> bool {
            let on = |c| self.get(c).is_some_and(|c| c.has_sinks());
            match item {
                Item::Thermal(_) => on(Channel::Thermal),
                Item::Cloud(_) => on(Channel::LidarPoints),
                Item::Scans { .. } => {
                    on(Channel::ScanFused) || on(Channel::ScanTempered) || on(Channel::Tf)
                }
                Item::Line { .. } => {
                    on(Channel::Tf)
                        || on(Channel::Hazards)
                        || on(Channel::HazardEvents)
                        || on(Channel::Health)
                }
                Item::Map { .. } => on(Channel::Map),
                Item::Raw { .. } | Item::PoseInput { .. } | Item::Readings { .. } => false,
            }
        }
    }

    /// The viewers that subscribed to the hazards or the map and have not
    /// been sent the current state yet.
    #[derive(Default)]
    pub struct LateSubscribers(Mutex<Vec<(SinkId, Channel)>>);

    impl foxglove::websocket::ServerListener for LateSubscribers {
        fn on_subscribe(
            &self,
            client: foxglove::websocket::Client,
            channel: foxglove::websocket::ChannelView,
        ) {
            let which = match channel.topic() {
                "/hazards" => Channel::Hazards,
                "/map" => Channel::Map,
                _ => return,
            };
            if let (Some(sink), Ok(mut g)) = (client.sink_id(), self.0.lock()) {
                g.push((sink, which));
            }
        }
    }

    fn now_ns() -> u64 {
        vlp16::source::now_ns().max(0) as u64
    }

    /// The publishing thread: until the queue closes.
    pub fn publish(
        rx: Receiver<Item>,
        channels: &Channels,
        late: &LateSubscribers,
        hub: &Hub,
        live: &Mutex<VizConfig>,
        stats: &Stats,
    ) {
        let mut buf = Vec::new();
        let mut decimator = Decimator::default();
        let out = |channel: Channel, t: u64, data: &[u8], sink: Option<SinkId>| {
            if let Some(ch) = channels.get(channel) {
                ch.log_with_meta_to_sink(data, PartialMetadata::with_log_time(t), sink);
                stats.written.fetch_add(1, Ordering::Relaxed);
                stats.bytes.fetch_add(data.len() as u64, Ordering::Relaxed);
            }
        };
        loop {
            let item = match rx.recv_timeout(Duration::from_millis(200)) {
                Ok(item) => Some(item),
                Err(RecvTimeoutError::Timeout) => None,
                Err(RecvTimeoutError::Disconnected) => return,
            };
            let pending = late.0.lock().map(|mut g| std::mem::take(&mut *g));
            for (sink, which) in pending.unwrap_or_default() {
                match which {
                    Channel::Hazards => {
                        for (_, line) in hub.snapshot().1 {
                            if let Some(u) = encode::scene_update(now_ns(), line.trim_end())
                                && encode::protobuf(&u, &mut buf)
                            {
                                out(Channel::Hazards, now_ns(), &buf, Some(sink));
                            }
                        }
                    }
                    _ => {
                        let snap = hub.map.borrow().clone();
                        if let Some(s) = snap
                            && encode::protobuf(&encode::grid(now_ns(), &s.stitched), &mut buf)
                        {
                            out(Channel::Map, now_ns(), &buf, Some(sink));
                        }
                    }
                }
            }
            let Some(item) = item else { continue };
            let cfg = live.lock().map(|g| g.clone()).unwrap_or_default();
            if !decimator.admit(&cfg, &item) || !channels.wanted(&item) {
                continue;
            }
            match &item {
                Item::Cloud(r) => {
                    let step = thin_step(r.points(), cfg.max_points);
                    if encode::protobuf(&encode::lidar_points_every(r, step), &mut buf) {
                        out(
                            Channel::LidarPoints,
                            r.stamp.host_ns.max(0) as u64,
                            &buf,
                            None,
                        );
                    }
                }
                other => encode::encode(other, &mut buf, &mut |c, t, d| out(c, t, d, None)),
            }
        }
    }
}
