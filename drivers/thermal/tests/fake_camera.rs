//! The GigE Vision client against Aravis's real fake camera on loopback.
//! Only one fake camera can bind 127.0.0.1, so the tests take a lock.

#[path = "../../../tests/support/real_data.rs"]
mod support;

use std::net::SocketAddr;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use thermal::client::{Camera, GigeError, discover};
use thermal::{PixelUnit, ThermalFrame};

/// Runtime-agnostic, so each test's own runtime can wait on it.
static ONE_CAMERA: tokio::sync::Mutex<()> = tokio::sync::Mutex::const_new(());

const CAM: &str = "127.0.0.1:3956";

struct Fake(Child);

impl Drop for Fake {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

async fn wait_for_camera() {
    let addr: SocketAddr = CAM.parse().unwrap();
    for _ in 0..50 {
        if discover(addr).await.is_ok() {
            return;
        }
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    panic!("the fake camera did not come up");
}

async fn start_fake(extra: &[&str]) -> Option<Fake> {
    if !support::tool("arv-fake-gv-camera-0.8") {
        return None;
    }
    let child = Command::new("arv-fake-gv-camera-0.8")
        .args(["-i", "127.0.0.1"])
        .args(extra)
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let f = Fake(child);
    wait_for_camera().await;
    Some(f)
}

async fn configure(cam: &Camera, w: i64, h: i64) {
    cam.set_int("Width", w).await.unwrap();
    cam.set_int("Height", h).await.unwrap();
    cam.set_enum("PixelFormat", "Mono16").await.unwrap();
    assert_eq!(cam.get_int("Width").await.unwrap(), w);
    assert_eq!(cam.get_enum("PixelFormat").await.unwrap(), "Mono16");
}

async fn lock() -> tokio::sync::MutexGuard<'static, ()> {
    ONE_CAMERA.lock().await
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn discovery_control_mono16_stream_and_the_documented_pattern() {
    let _g = lock().await;
    let Some(_fake) = start_fake(&[]).await else {
        return;
    };
    let addr: SocketAddr = CAM.parse().unwrap();
    let info = discover(addr).await.unwrap();
    assert_eq!(info.ip, std::net::Ipv4Addr::LOCALHOST);
    assert!(info.model.contains("Fake"), "{info:?}");
    let cam = Camera::open(addr).await.unwrap();
    assert!(cam.genapi.has("AcquisitionStart"));
    configure(&cam, 640, 480).await;
    let mut stream = cam.open_stream(1400, 8 << 20, 640 * 480 * 2).await.unwrap();
    cam.execute("AcquisitionStart").await.unwrap();
    let start = Instant::now();
    let (mut frames, mut last_id) = (0, None);
    while start.elapsed() < Duration::from_secs(2) {
        let Some(f) = stream.next_frame(Duration::from_secs(1)).await.unwrap() else {
            continue;
        };
        assert_eq!(
            (f.leader.width, f.leader.height, f.size),
            (640, 480, 640 * 480 * 2)
        );
        assert_eq!(f.leader.pixel_format, thermal::gvsp::MONO16);
        if !f.complete {
            continue;
        }
        frames += 1;
        // Aravis' Mono16 pattern: (256·(x + y + frame)) mod 65535, little-endian.
        let px = |x: usize, y: usize| {
            u16::from_le_bytes([f.data[2 * (y * 640 + x)], f.data[2 * (y * 640 + x) + 1]]) as u32
        };
        let base = px(0, 0);
        for (x, y) in [(1, 0), (0, 1), (17, 3), (639, 479), (300, 200)] {
            assert_eq!(
                px(x, y),
                (base + 256 * (x + y) as u32) % 65535,
                "pixel ({x}, {y})"
            );
        }
        if let Some(prev) = last_id {
            assert!(f.block_id > prev, "frame ids increase");
        }
        last_id = Some(f.block_id);
    }
    cam.execute("AcquisitionStop").await.unwrap();
    let s = stream.stats();
    eprintln!(
        "{frames} frames in 2 s, stats {s:?}, rcvbuf {}",
        stream.granted_rcvbuf
    );
    assert!(frames >= 20, "{frames} complete frames");
    assert!(s.incomplete_frames <= 2, "{s:?}");
    cam.close().await.unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn packet_loss_gives_incomplete_frames_and_the_stream_goes_on() {
    let _g = lock().await;
    let Some(_fake) = start_fake(&["-r", "20"]).await else {
        return;
    };
    let addr: SocketAddr = CAM.parse().unwrap();
    let cam = Camera::open(addr).await.unwrap();
    configure(&cam, 320, 240).await;
    let mut stream = cam.open_stream(1400, 8 << 20, 320 * 240 * 2).await.unwrap();
    cam.execute("AcquisitionStart").await.unwrap();
    let start = Instant::now();
    let mut delivered = 0;
    while start.elapsed() < Duration::from_secs(2) {
        if stream
            .next_frame(Duration::from_millis(500))
            .await
            .unwrap()
            .is_some()
        {
            delivered += 1;
        }
    }
    let s = stream.stats();
    eprintln!("with 2 % loss: {s:?}");
    assert!(s.incomplete_frames > 0, "{s:?}");
    assert!(s.missing_packets > 0);
    assert!(s.frames > 0, "some frames still complete");
    assert!(delivered >= 20, "the stream kept going: {delivered}");
    cam.close().await.unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_second_client_is_refused_until_the_first_goes_silent() {
    let _g = lock().await;
    let Some(_fake) = start_fake(&[]).await else {
        return;
    };
    let addr: SocketAddr = CAM.parse().unwrap();
    let first = Camera::open(addr).await.unwrap();
    let timeout = first.heartbeat_timeout_ms;
    // Held: the heartbeat keeps the privilege alive well past the timeout.
    tokio::time::sleep(Duration::from_millis(timeout as u64 + 500)).await;
    assert!(!first.control_lost());
    assert!(matches!(
        Camera::open(addr).await,
        Err(GigeError::ControlDenied)
    ));
    // The first client dies without releasing: silence.
    drop(first);
    tokio::time::sleep(Duration::from_millis(timeout as u64 + 500)).await;
    let second = Camera::open(addr)
        .await
        .expect("control after the heartbeat timeout");
    // A clean close releases the privilege at once.
    second.close().await.unwrap();
    let third = Camera::open(addr)
        .await
        .expect("control right after a release");
    third.close().await.unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn ir_format_is_resolved_from_the_cameras_own_xml() {
    let _g = lock().await;
    // Take the fake's XML and add the FLIR features on its spare memory, as
    // an A655sc's XML would have them; the fake then serves that XML.
    let xml = {
        let Some(_fake) = start_fake(&[]).await else {
            return;
        };
        let cam = Camera::open(CAM.parse().unwrap()).await.unwrap();
        let x = cam.xml.clone();
        cam.close().await.unwrap();
        x
    };
    assert!(!xml.contains("IRFormat"));
    let extra = r#"
  <Enumeration Name="IRFormat" NameSpace="Custom">
    <EnumEntry Name="Radiometric"><Value>0</Value></EnumEntry>
    <EnumEntry Name="TemperatureLinear100mK"><Value>1</Value></EnumEntry>
    <EnumEntry Name="TemperatureLinear10mK"><Value>2</Value></EnumEntry>
    <pValue>IRFormatReg</pValue>
  </Enumeration>
  <IntReg Name="IRFormatReg" NameSpace="Custom">
    <Address>0x8000</Address><Length>4</Length><AccessMode>RW</AccessMode>
    <pPort>Device</pPort><Sign>Unsigned</Sign><Endianess>BigEndian</Endianess>
  </IntReg>
  <Integer Name="IRFrameRate" NameSpace="Custom"><pValue>IRFrameRateReg</pValue></Integer>
  <IntReg Name="IRFrameRateReg" NameSpace="Custom">
    <Address>0x8004</Address><Length>4</Length><AccessMode>RW</AccessMode>
    <pPort>Device</pPort><Sign>Unsigned</Sign><Endianess>BigEndian</Endianess>
  </IntReg>
</RegisterDescription>"#;
    let custom = xml.replacen("</RegisterDescription>", extra, 1);
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("a655sc-like.xml");
    std::fs::write(&path, custom).unwrap();
    let Some(_fake) = start_fake(&["-g", path.to_str().unwrap()]).await else {
        return;
    };
    let cam = Camera::open(CAM.parse().unwrap()).await.unwrap();
    assert!(cam.genapi.has("IRFormat"));
    cam.set_enum("IRFormat", "TemperatureLinear10mK")
        .await
        .unwrap();
    assert_eq!(
        cam.get_enum("IRFormat").await.unwrap(),
        "TemperatureLinear10mK"
    );
    cam.set_enum("IRFormat", "TemperatureLinear100mK")
        .await
        .unwrap();
    assert_eq!(cam.get_int("IRFormat").await.unwrap(), 1);
    assert!(cam.set_enum("IRFormat", "Celsius").await.is_err());
    for (hz, index) in [(50.0, 0), (25.0, 1), (12.5, 2)] {
        cam.set_frame_rate_hz(hz).await.unwrap();
        assert_eq!(cam.get_int("IRFrameRate").await.unwrap(), index);
    }
    assert!(cam.set_frame_rate_hz(30.0).await.is_err());
    cam.close().await.unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_real_thermal_frame_served_by_the_fake_camera_arrives_bit_identical() {
    let _g = lock().await;
    let Some(pgm) = support::real_file("thermal/sc660_heron_gpl_centikelvin.pgm") else {
        return;
    };
    if !support::tool("python3")
        || !std::path::Path::new("/usr/lib/x86_64-linux-gnu/libaravis-0.8.so.0").exists()
    {
        assert!(!support::required(), "libaravis-0.8.so.0 is missing");
        return;
    }
    let helper = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/fake_fill.py");
    let child = Command::new("python3")
        .arg(helper)
        .arg(&pgm)
        .stdout(Stdio::null())
        .stderr(Stdio::inherit())
        .spawn()
        .unwrap();
    let _fake = Fake(child);
    wait_for_camera().await;
    let expected = ThermalFrame::read(&pgm).unwrap();
    let addr: SocketAddr = CAM.parse().unwrap();
    let cam = Camera::open(addr).await.unwrap();
    configure(&cam, expected.width as i64, expected.height as i64).await;
    let mut stream = cam
        .open_stream(
            1400,
            8 << 20,
            (expected.width * expected.height * 2) as usize,
        )
        .await
        .unwrap();
    cam.execute("AcquisitionStart").await.unwrap();
    let mut got = None;
    for _ in 0..20 {
        if let Some(f) = stream.next_frame(Duration::from_secs(2)).await.unwrap()
            && f.complete
        {
            got = Some(ThermalFrame::from_le_u16(
                f.leader.width,
                f.leader.height,
                &f.data[..f.size],
                PixelUnit::CentiKelvin,
            ));
            break;
        }
    }
    cam.execute("AcquisitionStop").await.unwrap();
    cam.close().await.unwrap();
    let got = got.expect("a complete frame");
    assert_eq!(got.centikelvin(), expected.centikelvin(), "bit-identical");
    let (_, max_c, _) = got.stats_c().unwrap();
    assert!((max_c - 35.25).abs() < 0.006, "maximum {max_c} °C");
}
