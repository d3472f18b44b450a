//! A feed client: used by `hazardctl` and by the end-to-end tests.

use futures_util::StreamExt;
use tokio::io::AsyncWriteExt;
use tokio::net::TcpStream;
use tokio::net::tcp::{OwnedReadHalf, OwnedWriteHalf};
use tokio_util::codec::{FramedRead, LinesCodec};

use crate::feed::protocol::{ClientMsg, ServerMsg};

/// Longest server line we accept (a hazard with large details).
const MAX_SERVER_LINE: usize = 4 << 20;

/// A connected, authenticated client.
pub struct FeedClient {
    lines: FramedRead<OwnedReadHalf, LinesCodec>,
    wr: OwnedWriteHalf,
    /// The server's `hello`.
    pub hello: ServerMsg,
}

impl FeedClient {
    /// Connects, reads `hello`, and authenticates when the server asks.
    pub async fn connect(addr: &str, token: Option<&str>) -> anyhow::Result<FeedClient> {
        let stream = TcpStream::connect(addr)
            .await
            .map_err(|e| connect_error(addr, &e))?;
        Self::from_stream(stream, token).await
    }

    /// Like [`FeedClient::connect`] over an existing stream (tests tune
    /// the socket first).
    pub async fn from_stream(stream: TcpStream, token: Option<&str>) -> anyhow::Result<FeedClient> {
        stream.set_nodelay(true)?;
        let (rd, wr) = stream.into_split();
        let mut c = FeedClient {
            lines: FramedRead::new(rd, LinesCodec::new_with_max_length(MAX_SERVER_LINE)),
            wr,
            hello: ServerMsg::Authenticated,
        };
        let (_, hello) = c
            .next()
            .await?
            .ok_or_else(|| anyhow::anyhow!("server closed before hello"))?;
        let auth_required = match &hello {
            ServerMsg::Hello { auth_required, .. } => *auth_required,
            ServerMsg::Error { code, message } => {
                anyhow::bail!("server refused: {code}: {message}")
            }
            other => anyhow::bail!("expected hello, got {other:?}"),
        };
        c.hello = hello;
        if auth_required {
            let token =
                token.ok_or_else(|| anyhow::anyhow!("the server requires a token (--token)"))?;
            c.send(&ClientMsg::Auth {
                token: token.into(),
            })
            .await?;
            match c.next().await? {
                Some((_, ServerMsg::Authenticated)) => {}
                Some((_, ServerMsg::Error { code, message })) => anyhow::bail!("{code}: {message}"),
                other => anyhow::bail!("unexpected answer to auth: {other:?}"),
            }
        }
        Ok(c)
    }

    /// Reads `hello` but does not authenticate, even when asked (tests of
    /// the auth gate).
    pub async fn from_stream_unauthenticated(stream: TcpStream) -> anyhow::Result<FeedClient> {
        let (rd, wr) = stream.into_split();
        let mut c = FeedClient {
            lines: FramedRead::new(rd, LinesCodec::new_with_max_length(MAX_SERVER_LINE)),
            wr,
            hello: ServerMsg::Authenticated,
        };
        c.hello = c
            .next()
            .await?
            .map(|m| m.1)
            .ok_or_else(|| anyhow::anyhow!("server closed before hello"))?;
        Ok(c)
    }

    /// Sends one message.
    pub async fn send(&mut self, msg: &ClientMsg) -> anyhow::Result<()> {
        let mut line = serde_json::to_string(msg)?;
        line.push('\n');
        self.send_raw(&line).await
    }

    /// Sends raw bytes (tests send malformed lines).
    pub async fn send_raw(&mut self, line: &str) -> anyhow::Result<()> {
        self.wr.write_all(line.as_bytes()).await?;
        Ok(())
    }

    /// The next message with its raw line; `None` when the server closed.
    pub async fn next(&mut self) -> anyhow::Result<Option<(String, ServerMsg)>> {
        match self.lines.next().await {
            None => Ok(None),
            Some(Err(e)) => Err(e.into()),
            Some(Ok(line)) => {
                let msg = serde_json::from_str(&line)
                    .map_err(|e| anyhow::anyhow!("bad server line {line:?}: {e}"))?;
                Ok(Some((line, msg)))
            }
        }
    }
}

/// What an operator needs to hear when the feed cannot be reached: which
/// address, the form it must take, and the likely cause.
pub fn connect_error(addr: &str, e: &std::io::Error) -> anyhow::Error {
    use std::io::ErrorKind;
    let malformed = !addr.contains(':')
        || addr
            .rsplit(':')
            .next()
            .is_none_or(|p| p.parse::<u16>().is_err());
    match e.kind() {
        _ if malformed => anyhow::anyhow!(
            "{addr:?} is not an address of the form HOST:PORT (e.g. 127.0.0.1:7700): {e}"
        ),
        ErrorKind::ConnectionRefused => anyhow::anyhow!(
            "nothing listens on {addr} (is hazardd running, and is its [feed] bind this address?)"
        ),
        _ => anyhow::anyhow!("cannot reach the hazard feed at {addr}: {e}"),
    }
}
