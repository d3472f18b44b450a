//! Sensor samples for evaluation, benchmarks and tests, one definition for
//! all: simulated VLP-16 rotations and MPR scans decoded through the real
//! codecs, and the point clouds the clustering benchmarks and the PCL
//! comparison share (rotations, walls and floors, uniform boxes).

use bytes::BytesMut;
use tokio_util::codec::Decoder as _;

use super::scenario::Scenario;
use super::sensors::{LidarSim, RadarSim};

/// Plays the scenario's simulated LiDAR packets through the real decoder
/// (in the simulator's geometry) and assembler, handing `f` every
/// assembled rotation, the first partial one included, until `f` says
/// enough.
fn play_lidar(s: &Scenario, seed: u64, mut f: impl FnMut(&vlp16::Rotation) -> bool) {
    let mut lidar = LidarSim::new(s, seed);
    let dec = vlp16::Decoder::new(super::extrinsics::sim_decoder());
    let mut asm = vlp16::Assembler::new(vlp16::AssemblerConfig::default());
    let mut more = true;
    while more {
        let (_, b) = lidar.next_packet();
        // The simulator's packets always parse; a failure ends the replay
        // rather than loop.
        let Ok(p) = vlp16::DataPacket::parse(b) else {
            return;
        };
        asm.push(&dec, &p, 0, &mut |r| more = more && f(r));
    }
}

/// The first `n` complete rotations of the scenario's simulated LiDAR.
pub fn rotations(s: &Scenario, seed: u64, n: usize) -> Vec<vlp16::Rotation> {
    let mut out = Vec::with_capacity(n);
    if n > 0 {
        play_lidar(s, seed, |r| {
            if r.complete {
                out.push(r.clone());
            }
            out.len() < n
        });
    }
    out
}

/// The scans of the scenario's first `sweeps` simulated radar sweeps (the
/// serial stream through the real codec).
pub fn radar_scans(s: &Scenario, seed: u64, sweeps: usize) -> anyhow::Result<Vec<mpr::RadarScan>> {
    let mut radar = RadarSim::new(s, seed);
    let mut wire = BytesMut::new();
    for k in 0..sweeps {
        radar.sweep(k, &mut wire);
    }
    let mut codec = mpr::MprCodec::default();
    let mut scans = Vec::new();
    while let Some(f) = codec.decode(&mut wire)? {
        if let Ok(sw) = mpr::SweepView::parse(&f.payload) {
            let mut sc = mpr::RadarScan::default();
            sc.from_sweep(&sw, &mpr::ScanConfig::default(), 0);
            scans.push(sc);
        }
    }
    Ok(scans)
}

/// `n` points of successive simulated VLP-16 rotations of `s` (the real
/// workload: about 29k points per rotation), each rotation shifted on a
/// 25 m grid so that many rotations make a larger scene.
pub fn rotation_cloud(s: &Scenario, seed: u64, n: usize) -> Vec<[f32; 3]> {
    let mut out = Vec::with_capacity(n);
    let mut k = 0.0f32;
    if n > 0 {
        play_lidar(s, seed, |r| {
            k += 1.0;
            out.extend(
                r.iter()
                    .map(|c| [c.x + 25.0 * (k % 4.0), c.y + 25.0 * (k / 4.0).floor(), c.z]),
            );
            out.len() < n
        });
    }
    out.truncate(n);
    out
}

/// `n` points on the walls, floor and one box of a 20 × 16 m room: dense
/// planes, 2 cm thick.
pub fn room(n: usize, seed: u64) -> Vec<[f32; 3]> {
    let mut r = fastrand::Rng::with_seed(seed);
    (0..n)
        .map(|i| match i % 4 {
            0 => [r.f32() * 20.0 - 10.0, 8.0 + r.f32() * 0.02, r.f32() * 3.0],
            1 => [-10.0 + r.f32() * 0.02, r.f32() * 16.0 - 8.0, r.f32() * 3.0],
            2 => [
                r.f32() * 20.0 - 10.0,
                r.f32() * 16.0 - 8.0,
                -0.6 + r.f32() * 0.02,
            ],
            _ => [2.0 + r.f32() * 0.6, 1.0 + r.f32() * 0.6, r.f32() * 1.5],
        })
        .collect()
}

/// `n` points uniformly in a box of `size` metres from the origin.
pub fn uniform(n: usize, size: [f32; 3], seed: u64) -> Vec<[f32; 3]> {
    let mut r = fastrand::Rng::with_seed(seed);
    (0..n)
        .map(|_| [r.f32() * size[0], r.f32() * size[1], r.f32() * size[2]])
        .collect()
}

/// The clouds `cargo bench --bench pipeline -- euclidean` clusters (at a
/// 0.15 m tolerance), by benchmark name; `tests/pcl.rs` clusters the same
/// with PCL.
pub fn clustering_benchmark_clouds(workshop: &Scenario) -> Vec<(&'static str, Vec<[f32; 3]>)> {
    vec![
        ("30000", rotation_cloud(workshop, 2, 30_000)),
        ("300000", rotation_cloud(workshop, 2, 300_000)),
        ("30000_dense_planes", room(30_000, 1)),
        ("30000_uniform_20m", uniform(30_000, [20.0, 20.0, 3.0], 1)),
        ("300000_uniform_20m", uniform(300_000, [20.0, 20.0, 3.0], 1)),
    ]
}
