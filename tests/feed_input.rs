//! The feed's bad input, over real sockets: bytes that are not UTF-8, a
//! client whose socket stops taking writes, since_seq at the end of the
//! range, malformed lines before authentication, and a token guessed in a
//! loop.

mod common;

use std::time::Duration;

use common::{Daemon, Fixtures, wait_for, wait_hazard};
use hazardd::feed::client::FeedClient;
use hazardd::feed::protocol::{ClientMsg, ServerMsg, Topic};
use tokio::io::{AsyncBufReadExt, AsyncReadExt, AsyncWriteExt, BufReader};

const T: Duration = Duration::from_secs(10);

/// Every line until EOF, each parsed (a torn line fails the test).
async fn lines_until_eof(stream: tokio::net::TcpStream) -> Vec<ServerMsg> {
    let mut lines = BufReader::new(stream).lines();
    let mut out = Vec::new();
    while let Some(l) = tokio::time::timeout(T, lines.next_line())
        .await
        .expect("EOF within the deadline")
        .unwrap()
    {
        let m: ServerMsg =
            serde_json::from_str(&l).unwrap_or_else(|e| panic!("not one message: {l:?}: {e}"));
        out.push(m);
    }
    out
}

fn error_code(m: &ServerMsg) -> Option<&str> {
    match m {
        ServerMsg::Error { code, .. } => Some(code),
        _ => None,
    }
}

#[tokio::test]
async fn bytes_that_are_not_utf8_get_an_error_line_then_a_close() {
    let dir = tempfile::tempdir().unwrap();
    let fx = Fixtures::new(dir.path());
    let d = Daemon::start(dir.path(), &fx.config(""));
    for garbage in [
        &b"{\"type\":\"ping\xE2\x82\n"[..],
        &[0xff, 0xfe, 0x80, b'\n'][..],
    ] {
        let mut s = tokio::net::TcpStream::connect(&d.addr).await.unwrap();
        s.write_all(garbage).await.unwrap();
        let msgs = lines_until_eof(s).await;
        assert!(
            matches!(msgs.first(), Some(ServerMsg::Hello { .. })),
            "{msgs:?}"
        );
        let last = msgs.last().unwrap();
        assert_eq!(error_code(last), Some("bad_request"), "{msgs:?}");
        assert!(format!("{last:?}").contains("UTF-8"), "{last:?}");
    }
}

#[tokio::test]
async fn a_client_whose_socket_blocks_reads_slow_consumer_not_a_torn_line() {
    let dir = tempfile::tempdir().unwrap();
    let fx = Fixtures::new(dir.path());
    let cfg = fx.config("").replace(
        "[feed]\n",
        "[feed]\nsend_buffer_bytes = 4096\nwrite_timeout_ms = 300\n",
    );
    let d = Daemon::start(dir.path(), &cfg);
    let mut s = d.slow_socket();
    s.write_all(b"{\"type\":\"subscribe\",\"topics\":[\"health\",\"hazards\"]}\n")
        .await
        .unwrap();
    // Health every 200 ms fills both buffers; then a write blocks 300 ms.
    tokio::time::sleep(Duration::from_secs(3)).await;
    let msgs = lines_until_eof(s).await;
    let last = msgs.last().unwrap();
    assert_eq!(error_code(last), Some("slow_consumer"), "{last:?}");
    assert!(msgs.len() > 5, "{} messages", msgs.len());
    let _ = d.wait_log("slow consumer", T);
}

#[tokio::test]
async fn since_seq_at_the_end_of_the_range_is_not_history_truncated() {
    let dir = tempfile::tempdir().unwrap();
    let fx = Fixtures::new(dir.path());
    let d = Daemon::start(dir.path(), &fx.config(""));
    let mut c = d.subscriber(None).await;
    fx.set_wifi_dbm(-95.0);
    wait_hazard(&mut c, "wifi_dead_spot", "raised", T).await;
    for since in [u64::MAX, u64::MAX - 1, 1 << 40] {
        let mut r = d.client().await;
        r.send(&ClientMsg::Subscribe {
            topics: vec![Topic::Hazards],
            since_seq: Some(since),
        })
        .await
        .unwrap();
        let m = wait_for(&mut r, T, |m| {
            matches!(m, ServerMsg::Subscribed { .. } | ServerMsg::Error { .. })
        })
        .await;
        assert!(
            matches!(m, ServerMsg::Subscribed { replayed: 0, .. }),
            "since_seq {since}: {m:?}"
        );
    }
}

#[tokio::test]
async fn before_authentication_anything_but_auth_is_auth_required_and_a_close() {
    let dir = tempfile::tempdir().unwrap();
    let fx = Fixtures::new(dir.path());
    let cfg = fx.config("").replace(
        "[feed]\n",
        "[feed]\nauth_token = \"s3cret-token\"\nmax_auth_failures_per_minute = 3\n",
    );
    let d = Daemon::start(dir.path(), &cfg);
    for line in ["this is not json\n", "{\"type\":\"nope\"}\n", "{}\n"] {
        let mut s = tokio::net::TcpStream::connect(&d.addr).await.unwrap();
        s.write_all(line.as_bytes()).await.unwrap();
        let msgs = lines_until_eof(s).await;
        assert_eq!(
            msgs.iter().filter_map(error_code).collect::<Vec<_>>(),
            vec!["auth_required"],
            "{line:?}: {msgs:?}"
        );
    }
    // Three wrong tokens, then even the right one is refused for a minute.
    for _ in 0..3 {
        let e = FeedClient::connect(&d.addr, Some("wrong-token!"))
            .await
            .err()
            .unwrap();
        assert!(e.to_string().contains("auth_failed"), "{e}");
    }
    // As a real client does, it sends its auth line before reading: the
    // refusal must still arrive (closing on unread input sends a reset,
    // which discards what the client has not read yet).
    let mut s = tokio::net::TcpStream::connect(&d.addr).await.unwrap();
    s.write_all(b"{\"type\":\"auth\",\"token\":\"s3cret-token\"}\n")
        .await
        .unwrap();
    tokio::time::sleep(Duration::from_millis(100)).await;
    let mut text = String::new();
    tokio::time::timeout(T, s.read_to_string(&mut text))
        .await
        .unwrap()
        .unwrap();
    assert!(text.contains("auth_rate_limited"), "{text}");
    assert!(!text.contains("\"hello\""), "refused before hello: {text}");
    let refused = FeedClient::connect(&d.addr, Some("s3cret-token")).await;
    assert!(
        refused.is_err(),
        "the right token too, from this peer, for now"
    );
    // Another peer (127.0.0.2) is not limited, and health says what happened.
    let sock = tokio::net::TcpSocket::new_v4().unwrap();
    sock.bind("127.0.0.2:0".parse().unwrap()).unwrap();
    let stream = sock.connect(d.addr.parse().unwrap()).await.unwrap();
    let mut c = FeedClient::from_stream(stream, Some("s3cret-token"))
        .await
        .unwrap();
    c.send(&ClientMsg::Subscribe {
        topics: vec![Topic::Health],
        since_seq: None,
    })
    .await
    .unwrap();
    let end = tokio::time::Instant::now() + T;
    loop {
        let feed = common::component_health(&mut c, "feed").await;
        if feed.message.contains("3 failed authentication(s)")
            && feed.message.contains("1 peer(s) rate-limited")
        {
            break;
        }
        assert!(tokio::time::Instant::now() < end, "{}", feed.message);
    }
}
