//! The wire-level simulator: a scenario (config/scenarios/) rendered into
//! exactly what the real sensors put on the wire — VLP-16 UDP packets, MPR
//! serial frames, radiometric thermal frames — plus poses and ground truth,
//! deterministic for a seed. Models: docs/simulator.md.

pub mod camera;
pub mod door_scene;
pub mod extrinsics;
pub mod gas;
pub mod samples;
pub mod scenario;
pub mod scene;
pub mod sensors;
pub mod source;

use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use std::time::Duration;

use bytes::BytesMut;
use serde::Serialize;
use serde_json::json;
use vlp16::pcap::CaptureWriter;

use camera::render_thermal;
use gas::GasField;
use scenario::Scenario;
use sensors::{LidarSim, Odometry, RadarSim, RotationTruth, pose_at, position_packet, wifi_dbm};

/// What `hazardd sim` wrote.
#[derive(Debug, Clone, Serialize)]
pub struct SimSummary {
    /// Scenario name.
    pub scenario: String,
    /// Seed used.
    pub seed: u64,
    /// Simulated seconds.
    pub duration_s: f64,
    /// VLP-16 data packets.
    pub lidar_packets: usize,
    /// VLP-16 position packets.
    pub position_packets: usize,
    /// LiDAR rotations (partial first and last included).
    pub rotations: usize,
    /// MPR sweeps.
    pub radar_sweeps: usize,
    /// Thermal frames.
    pub thermal_frames: usize,
    /// Output files.
    pub files: Vec<PathBuf>,
}

/// Simulates `duration_s` of every sensor into `out`. The thermal frames
/// are rendered and written on a second thread while the LiDAR and the
/// radar run (each is about 40 % of the work; the simulator stays
/// deterministic: every sensor has its own RNG stream).
pub fn run(s: &Scenario, seed: u64, duration_s: f64, out: &Path) -> anyhow::Result<SimSummary> {
    run_with_progress(s, seed, duration_s, out, &|_, _, _| {})
}

/// What [`run_with_progress`] reports: the stage (`lidar`, `thermal`),
/// the units done and the units in all (packets, frames), from either
/// thread.
pub type Progress<'a> = &'a (dyn Fn(&str, usize, usize) + Sync);

/// [`run`], reporting its progress (a 60 s capture is hundreds of
/// megabytes and seconds of work: `hazardd sim` shows it on a terminal).
pub fn run_with_progress(
    s: &Scenario,
    seed: u64,
    duration_s: f64,
    out: &Path,
    progress: Progress,
) -> anyhow::Result<SimSummary> {
    std::fs::create_dir_all(out.join("thermal"))?;
    std::thread::scope(|scope| {
        let thermal = scope.spawn(|| thermal_frames(s, duration_s, out, progress));
        run_lidar_radar_truth(s, seed, duration_s, out, progress, || {
            thermal
                .join()
                .map_err(|_| anyhow::anyhow!("the thermal renderer panicked"))?
        })
    })
}

/// The thermal frames as PGM files, with their ground truth entries.
fn thermal_frames(
    s: &Scenario,
    duration_s: f64,
    out: &Path,
    progress: Progress,
) -> anyhow::Result<(Vec<serde_json::Value>, Vec<PathBuf>)> {
    let th = &s.sensors.thermal;
    let n_frames = (duration_s * th.rate_hz).floor() as usize;
    let (mut frames, mut files) = (Vec::new(), Vec::new());
    for k in 0..n_frames {
        let t = k as f64 / th.rate_hz;
        let r = render_thermal(s, t);
        let f = thermal::ThermalFrame::from_centikelvin(th.width, th.height, &r.centikelvin);
        let p = out.join("thermal").join(format!("frame_{k:05}.pgm"));
        f.write_pgm(&p)?;
        frames.push(json!({
            "file": p.file_name().map(|n| n.to_string_lossy().to_string()),
            "t_s": t,
            "doors": r.doors.iter().map(|(n, c)| json!({"name": n, "corners": c})).collect::<Vec<_>>(),
        }));
        files.push(p);
        progress("thermal", k + 1, n_frames);
    }
    Ok((frames, files))
}

/// Everything but the thermal frames, which `thermal` hands over for the
/// ground truth when they are done.
fn run_lidar_radar_truth(
    s: &Scenario,
    seed: u64,
    duration_s: f64,
    out: &Path,
    progress: Progress,
    thermal: impl FnOnce() -> anyhow::Result<(Vec<serde_json::Value>, Vec<PathBuf>)>,
) -> anyhow::Result<SimSummary> {
    let mut files = Vec::new();
    // VLP-16: data packets every 1327.104 µs, position packets every 100 ms.
    let pcap_path = out.join("lidar.pcap");
    let mut pcap = CaptureWriter::create(&pcap_path, 1 << 40)?;
    let sensor: SocketAddr = "192.168.1.201:2368".parse()?;
    let epoch = Duration::from_secs(1_800_000_000);
    let mut lidar = LidarSim::new(s, seed);
    let n_packets = (duration_s * 1e6 / sensors::PACKET_US) as usize;
    let mut pos = [0u8; 512];
    let mut next_pos = 0.0;
    let mut position_packets = 0;
    for k in 0..n_packets {
        if k % 4096 == 0 {
            progress("lidar", k, n_packets);
        }
        let (t, bytes) = lidar.next_packet();
        pcap.write(epoch + Duration::from_secs_f64(t), sensor, 2368, bytes)?;
        if t >= next_pos {
            position_packet(t, &mut pos);
            pcap.write(
                epoch + Duration::from_secs_f64(t),
                SocketAddr::new(sensor.ip(), 8308),
                8308,
                &pos,
            )?;
            position_packets += 1;
            next_pos += 0.1;
        }
    }
    pcap.close()?;
    progress("lidar", n_packets, n_packets);
    files.push(pcap_path);
    // MPR: the byte stream of the serial line.
    let mut radar = RadarSim::new(s, seed);
    let sweeps = (duration_s * s.sensors.radar.sweep_rate_hz).floor() as usize;
    let mut wire = BytesMut::new();
    for k in 0..sweeps {
        radar.sweep(k, &mut wire);
    }
    let radar_path = out.join("radar.bin");
    std::fs::write(&radar_path, &wire)?;
    files.push(radar_path);
    // Thermal frames and their door rectangles, from the other thread.
    let (frames, frame_files) = thermal()?;
    let n_frames = frames.len();
    files.extend(frame_files);
    // Poses (10 Hz) with the odometry estimate, the Wi-Fi level and the gas
    // concentrations along the path.
    let mut odom = Odometry::new(s, seed);
    let mut gas = GasField::new(s);
    let poses: Vec<_> = (0..=(duration_s * 10.0) as usize)
        .map(|i| {
            let t = i as f64 * 0.1;
            let p = pose_at(s, t);
            let o = odom.update(&p);
            gas.advance_to(t);
            let ppm: serde_json::Map<String, serde_json::Value> = gas
                .species
                .iter()
                .map(|sp| (sp.clone(), json!(gas.ppm(sp, p.x, p.y))))
                .collect();
            json!({
                "t_s": t, "x": p.x, "y": p.y, "yaw": p.yaw,
                "odometry": {"x": o.x, "y": o.y, "yaw": o.yaw},
                "wifi_dbm": wifi_dbm(s, p.x, p.y),
                "gas_ppm": ppm,
            })
        })
        .collect();
    let poses_path = out.join("poses.json");
    std::fs::write(&poses_path, serde_json::to_string_pretty(&poses)?)?;
    files.push(poses_path);
    let rotations: &[RotationTruth] = &lidar.rotations;
    // Serialized from the structs, not through a `Value` tree: the Type I
    // returns alone are tens of thousands of triples per simulated second
    // (the tree was a fifth of the command's time).
    #[derive(serde::Serialize)]
    struct Truth<'a> {
        #[serde(flatten)]
        scene: serde_json::Value,
        rotations: &'a [RotationTruth],
        thermal_frames: Vec<serde_json::Value>,
    }
    let scene = json!({
        "scenario": s.name,
        "seed": seed,
        "hot_targets": s.heat_sources.iter().map(|h| json!({
            "name": h.name, "position": h.centroid(), "temperature_c": h.temperature_c
        })).collect::<Vec<_>>(),
        "doors": s.doors.iter().map(|d| json!({
            "name": d.name, "from": d.from, "to": d.to, "height_m": d.height_m, "top_c": d.top_c, "bottom_c": d.bottom_c
        })).collect::<Vec<_>>(),
        "fog": s.fog,
        "gas": {
            "t_s": gas.t_s, "origin": gas.origin, "cell_m": gas.cell_m, "nx": gas.nx, "ny": gas.ny,
            "ppm": gas.species.iter().zip(&gas.c).map(|(sp, c)| (sp.clone(), json!(c)))
                .collect::<serde_json::Map<String, serde_json::Value>>(),
        },
    });
    let truth = Truth {
        scene,
        rotations,
        thermal_frames: frames,
    };
    let truth_path = out.join("ground_truth.json");
    // Compact, for the same reason.
    let mut w = std::io::BufWriter::new(std::fs::File::create(&truth_path)?);
    serde_json::to_writer(&mut w, &truth)?;
    std::io::Write::flush(&mut w)?;
    files.push(truth_path);
    Ok(SimSummary {
        scenario: s.name.clone(),
        seed,
        duration_s,
        lidar_packets: n_packets,
        position_packets,
        rotations: rotations.len(),
        radar_sweeps: sweeps,
        thermal_frames: n_frames,
        files,
    })
}
