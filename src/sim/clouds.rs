//! Point clouds for the clustering benchmarks and the PCL comparison, one
//! definition for both (`benches/pipeline.rs`, `tests/pcl.rs`): simulated
//! VLP-16 rotations, walls and floors, and uniform boxes.

use super::scenario::Scenario;
use super::sensors::LidarSim;

/// `n` points of successive simulated VLP-16 rotations of `s` (the real
/// workload: about 29k points per rotation), each rotation shifted on a
/// 25 m grid so that many rotations make a larger scene.
pub fn rotations(s: &Scenario, seed: u64, n: usize) -> Vec<[f32; 3]> {
    let mut lidar = LidarSim::new(s, seed);
    let dec = vlp16::Decoder::new(vlp16::DecoderConfig::default());
    let mut asm = vlp16::Assembler::new(vlp16::AssemblerConfig::default());
    let mut out = Vec::with_capacity(n);
    let mut k = 0.0f32;
    while out.len() < n {
        let (_, b) = lidar.next_packet();
        // The simulator's packets always parse; a failure would end the
        // cloud early rather than loop.
        let Ok(p) = vlp16::DataPacket::parse(b) else {
            break;
        };
        asm.push(&dec, &p, 0, &mut |r| {
            k += 1.0;
            out.extend(
                r.iter()
                    .map(|c| [c.x + 25.0 * (k % 4.0), c.y + 25.0 * (k / 4.0).floor(), c.z]),
            );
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
