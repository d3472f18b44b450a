//! The live UDP source on loopback, fed by a real capture, gives the same
//! rotations as decoding the file; and the decode / replay-udp commands.

#[path = "support/output.rs"]
mod output;
#[path = "support/real_data.rs"]
mod support;

use std::net::{IpAddr, Ipv4Addr};
use std::time::Duration;

use vlp16::rotation::{Assembler, AssemblerConfig};
use vlp16::source::{Received, UdpConfig, UdpSource};
use vlp16::{DataPacket, Decoder, DecoderConfig};

const MRPT: &str = "vlp16/mrpt_vlp16_gps_2016/sample_velodyne_vlp16_gps.pcap";

type Rot = Vec<[f32; 3]>;

fn file_rotations(path: &std::path::Path) -> Vec<Rot> {
    let out = hazardd::offline::decode::decode(
        path,
        &hazardd::offline::decode::Options {
            decoder: DecoderConfig::default(),
            assembler: AssemblerConfig::default(),
            format: hazardd::offline::decode::Format::None,
            out: None,
        },
    )
    .unwrap();
    assert_eq!(out.rotations, 5);
    // Decode again keeping the points.
    let decoder = Decoder::new(DecoderConfig::default());
    let mut asm = Assembler::new(AssemblerConfig::default());
    let mut r = vlp16::pcap::CaptureReader::open(path).unwrap();
    let mut buf = vec![];
    let mut rots = vec![];
    while let Some(d) = r.next_datagram(&mut buf) {
        if d.unwrap().dst_port == 2368 {
            let p = DataPacket::parse(&buf).unwrap();
            asm.push(&decoder, &p, 0, &mut |r| {
                rots.push(r.iter().map(|c| [c.x, c.y, c.z]).collect())
            });
        }
    }
    rots
}

#[tokio::test]
async fn loopback_replay_into_the_live_source_matches_the_file_decode() {
    let Some(path) = support::real_file(MRPT) else {
        return;
    };
    let expected = file_rotations(&path);
    let mut src = UdpSource::bind(UdpConfig {
        bind: IpAddr::V4(Ipv4Addr::LOCALHOST),
        data_port: 0,
        position_port: Some(0),
        ..Default::default()
    })
    .unwrap();
    eprintln!("SO_RCVBUF granted: {} bytes", src.granted_rcvbuf);
    assert!(src.granted_rcvbuf > 0);
    let data_to = src.data_addr().unwrap();
    let pos_to = src.position_addr().unwrap();
    let p2 = path.clone();
    let sender =
        tokio::spawn(async move { vlp16::source::replay(&p2, data_to, pos_to, 1.0).await });
    let decoder = Decoder::new(DecoderConfig::default());
    let mut asm = Assembler::new(AssemblerConfig::default());
    let mut live: Vec<Rot> = vec![];
    let (mut data, mut position, mut timeouts) = (0, 0, 0);
    loop {
        match src.recv(Duration::from_millis(300)).await.unwrap() {
            Received::Data {
                payload, host_ns, ..
            } => {
                data += 1;
                let p = DataPacket::parse(payload).unwrap();
                asm.push(&decoder, &p, host_ns, &mut |r| {
                    assert!(r.stamp.host_ns > 0);
                    live.push(r.iter().map(|c| [c.x, c.y, c.z]).collect())
                });
            }
            Received::Position { payload, .. } => {
                position += 1;
                assert_eq!(payload.len(), 512);
            }
            Received::Timeout => {
                timeouts += 1;
                if data > 0 {
                    break;
                }
                assert!(timeouts < 20, "nothing arrived");
            }
            Received::Filtered(from) => panic!("unexpected filter of {from}"),
        }
    }
    let stats = sender.await.unwrap().unwrap();
    assert_eq!((stats.data, stats.position), (293, 57));
    assert_eq!((data, position), (293, 57), "no loss on loopback");
    assert_eq!(asm.stats().lost_packets, 0);
    assert_eq!(live.len(), expected.len());
    assert_eq!(live, expected, "bit-identical rotations");
}

#[tokio::test]
async fn source_filter_drops_other_senders_and_silence_is_a_timeout() {
    let mut src = UdpSource::bind(UdpConfig {
        bind: IpAddr::V4(Ipv4Addr::LOCALHOST),
        data_port: 0,
        position_port: None,
        source_filter: Some(IpAddr::V4(Ipv4Addr::new(192, 0, 2, 1))),
        ..Default::default()
    })
    .unwrap();
    assert!(matches!(
        src.recv(Duration::from_millis(50)).await.unwrap(),
        Received::Timeout
    ));
    let s = tokio::net::UdpSocket::bind("127.0.0.1:0").await.unwrap();
    s.send_to(&[0u8; 1206], src.data_addr().unwrap())
        .await
        .unwrap();
    assert!(matches!(
        src.recv(Duration::from_secs(2)).await.unwrap(),
        Received::Filtered(_)
    ));
}

#[test]
fn decode_command_writes_pcd_and_csv_and_prints_the_summary() {
    let Some(path) = support::real_file(MRPT) else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    for format in ["pcd", "csv"] {
        let out = std::process::Command::new(env!("CARGO_BIN_EXE_hazardd"))
            .arg("decode")
            .arg(&path)
            .args(["--format", format, "--out"])
            .arg(dir.path().join(format))
            .output()
            .unwrap();
        let v = output::json(&out);
        for k in [
            "packets",
            "position_packets",
            "rotations",
            "points_per_rotation",
            "complete",
            "return_mode",
            "product_id",
            "lost_packets",
            "decode_ms",
        ] {
            assert!(v.get(k).is_some(), "missing key {k}");
        }
        assert_eq!(v["packets"], 293);
        assert_eq!(v["position_packets"], 57);
        assert_eq!(v["rotations"], 5);
        assert_eq!(v["return_mode"], "strongest");
        assert_eq!(v["product_id"], 0x22);
        assert_eq!(v["lost_packets"], 0);
        assert_eq!(
            v["complete"],
            serde_json::json!([false, true, true, true, false])
        );
        let counts: Vec<u64> = v["points_per_rotation"]
            .as_array()
            .unwrap()
            .iter()
            .map(|x| x.as_u64().unwrap())
            .collect();
        assert_eq!(counts, vec![14522, 18561, 18554, 18482, 3367]);
        for (i, n) in counts.iter().enumerate() {
            let f = dir
                .path()
                .join(format)
                .join(format!("rotation_{i:05}.{format}"));
            if format == "pcd" {
                let c = hazardd::pcd::PointCloud::parse(&std::fs::read(&f).unwrap()).unwrap();
                assert_eq!(c.len() as u64, *n);
                assert_eq!(
                    c.fields,
                    ["x", "y", "z", "intensity", "ring", "time", "return_type"]
                );
                let t = c.field("time").unwrap();
                assert!(
                    t.iter().all(|&t| (0.0..0.2).contains(&t)),
                    "time offsets within a rotation"
                );
                assert!(c.field("ring").unwrap().iter().all(|&r| r < 16.0));
            } else {
                let text = std::fs::read_to_string(&f).unwrap();
                assert_eq!(
                    text.lines().next().unwrap(),
                    "x,y,z,intensity,ring,time,return_type"
                );
                assert_eq!(text.lines().count() as u64, n + 1);
            }
        }
    }
    // Garbage in: a clear error, not a panic.
    let bad = dir.path().join("bad.pcap");
    std::fs::write(&bad, b"not a capture").unwrap();
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_hazardd"))
        .arg("decode")
        .arg(&bad)
        .output()
        .unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("bad.pcap"));
}

#[tokio::test]
async fn replay_udp_command_sends_at_recorded_pacing() {
    let Some(path) = support::real_file(MRPT) else {
        return;
    };
    let rx = tokio::net::UdpSocket::bind("127.0.0.1:0").await.unwrap();
    let prx = tokio::net::UdpSocket::bind("127.0.0.1:0").await.unwrap();
    let t0 = std::time::Instant::now();
    let child = tokio::task::spawn_blocking({
        let to = rx.local_addr().unwrap().to_string();
        let pto = prx.local_addr().unwrap().to_string();
        move || {
            std::process::Command::new(env!("CARGO_BIN_EXE_hazardd"))
                .arg("replay-udp")
                .arg(&path)
                .args(["--to", &to, "--position-to", &pto, "--rate", "1.0"])
                .output()
                .unwrap()
        }
    });
    let mut buf = [0u8; 2048];
    let mut n = 0;
    while let Ok(Ok(_)) =
        tokio::time::timeout(Duration::from_millis(500), rx.recv_from(&mut buf)).await
    {
        n += 1;
    }
    let out = child.await.unwrap();
    let v = output::json(&out);
    assert_eq!(v["data"], 293);
    assert_eq!(v["position"], 57);
    assert_eq!(n, 293);
    // 0.388 s of recording at rate 1.0 (plus start-up): paced, not a burst.
    assert!(
        t0.elapsed() >= Duration::from_millis(380),
        "{:?}",
        t0.elapsed()
    );
}

#[tokio::test]
async fn multicast_join_receives_group_traffic_on_loopback() {
    let group = Ipv4Addr::new(239, 255, 76, 67);
    let mut src = UdpSource::bind(UdpConfig {
        bind: IpAddr::V4(Ipv4Addr::UNSPECIFIED),
        data_port: 0,
        position_port: None,
        multicast_group: Some(group),
        multicast_interface: Ipv4Addr::LOCALHOST,
        ..Default::default()
    })
    .unwrap();
    let port = src.data_addr().unwrap().port();
    // The sender keeps the traffic on loopback.
    let tx = socket2::Socket::new(socket2::Domain::IPV4, socket2::Type::DGRAM, None).unwrap();
    tx.set_multicast_if_v4(&Ipv4Addr::LOCALHOST).unwrap();
    tx.set_multicast_loop_v4(true).unwrap();
    let pkt = vlp16::PacketEncoder::default();
    tx.send_to(
        pkt.bytes(),
        &std::net::SocketAddr::from((group, port)).into(),
    )
    .unwrap();
    match src.recv(Duration::from_secs(2)).await.unwrap() {
        Received::Data { payload, .. } => assert_eq!(payload, pkt.bytes()),
        other => panic!("{other:?}"),
    }
}
