//! Async serial source: opens the configured device, sends START, decodes
//! frames, and reopens with backoff when the device disappears. Silence and
//! disconnection are events for the caller (health, `sensor_lost`), never
//! errors that end the task.

use std::path::PathBuf;
use std::time::Duration;

use futures_util::{SinkExt, StreamExt};
use tokio_serial::{SerialPortBuilderExt, SerialStream};
use tokio_util::codec::Framed;

use crate::frame::{CodecStats, Frame, FrameType, MprCodec};

/// Serial settings.
#[derive(Debug, Clone, PartialEq)]
pub struct SerialConfig {
    /// Device path (`/dev/serial/by-id/...` on the robot).
    pub path: PathBuf,
    /// Baud rate.
    pub baud: u32,
    /// Largest payload accepted.
    pub max_payload: usize,
    /// First reopen delay; doubles up to `reopen_max`.
    pub reopen_min: Duration,
    /// Ceiling of the reopen delay.
    pub reopen_max: Duration,
}

/// What [`SerialSource::next`] produced.
#[derive(Debug)]
pub enum Event {
    /// The device was (re)opened and START sent.
    Connected,
    /// A frame.
    Frame(Frame),
    /// Nothing within the timeout.
    Timeout,
    /// The device is gone or could not be opened; retrying.
    Disconnected(String),
}

/// The source.
pub struct SerialSource {
    cfg: SerialConfig,
    port: Option<Framed<SerialStream, MprCodec>>,
    backoff: Duration,
    closed_stats: CodecStats,
    /// Successful opens.
    pub connects: u64,
}

impl SerialSource {
    /// A source that opens the device on first use.
    pub fn new(cfg: SerialConfig) -> SerialSource {
        SerialSource {
            backoff: cfg.reopen_min,
            cfg,
            port: None,
            closed_stats: CodecStats::default(),
            connects: 0,
        }
    }

    /// Codec counts over every connection so far.
    pub fn stats(&self) -> CodecStats {
        let mut s = self.closed_stats;
        if let Some(p) = &self.port {
            s.add(&p.codec().stats);
        }
        s
    }

    /// Whether the device is open.
    pub fn is_connected(&self) -> bool {
        self.port.is_some()
    }

    fn close(&mut self) {
        if let Some(p) = self.port.take() {
            self.closed_stats.add(&p.codec().stats);
        }
    }

    async fn open(&mut self) -> Result<(), String> {
        let mut stream = tokio_serial::new(self.cfg.path.to_string_lossy(), self.cfg.baud)
            .timeout(Duration::from_millis(100))
            .open_native_async()
            .map_err(|e| format!("{}: {e}", self.cfg.path.display()))?;
        // Exclusive access would make a second reader (a debugging
        // radar-dump) fail to open; we do not need it.
        let _ = stream.set_exclusive(false);
        let mut framed = Framed::new(stream, MprCodec::new(self.cfg.max_payload));
        framed
            .send((FrameType::Start, &[][..]))
            .await
            .map_err(|e| format!("sending START: {e}"))?;
        self.port = Some(framed);
        Ok(())
    }

    /// Waits up to `timeout` for the next event.
    pub async fn next(&mut self, timeout: Duration) -> Event {
        if self.port.is_none() {
            match self.open().await {
                Ok(()) => {
                    self.backoff = self.cfg.reopen_min;
                    self.connects += 1;
                    return Event::Connected;
                }
                Err(e) => {
                    let wait = self.backoff.min(timeout);
                    self.backoff = (self.backoff * 2).min(self.cfg.reopen_max);
                    tokio::time::sleep(wait).await;
                    return Event::Disconnected(e);
                }
            }
        }
        let Some(port) = self.port.as_mut() else {
            return Event::Disconnected("not open".into());
        };
        match tokio::time::timeout(timeout, port.next()).await {
            Err(_) => Event::Timeout,
            Ok(Some(Ok(f))) => Event::Frame(f),
            Ok(Some(Err(e))) => {
                self.close();
                Event::Disconnected(format!("{}: {e}", self.cfg.path.display()))
            }
            Ok(None) => {
                self.close();
                Event::Disconnected(format!("{}: end of stream", self.cfg.path.display()))
            }
        }
    }
}
