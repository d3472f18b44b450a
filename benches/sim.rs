//! The simulator's speed: one simulated second of every sensor of the
//! foggy workshop (VLP-16 packets with position packets, MPR sweeps,
//! 640×480 thermal frames at the scenario's rate), in memory. The target
//! is under 0.1 s per simulated second on one core.

use bytes::BytesMut;
use criterion::{Criterion, criterion_group, criterion_main};
use hazardd::sim::camera::render_thermal;
use hazardd::sim::scenario::Scenario;
use hazardd::sim::sensors::{LidarSim, PACKET_US, RadarSim, position_packet};
use std::hint::black_box;

fn lidar_second(s: &Scenario) {
    let mut lidar = LidarSim::new(s, 1);
    let mut pos = [0u8; 512];
    for k in 0..(1e6 / PACKET_US) as usize {
        let (t, bytes) = lidar.next_packet();
        black_box(bytes);
        if k % 75 == 0 {
            position_packet(t, &mut pos);
        }
    }
}

fn radar_second(s: &Scenario, wire: &mut BytesMut) {
    let mut radar = RadarSim::new(s, 1);
    wire.clear();
    for k in 0..s.sensors.radar.sweep_rate_hz.ceil() as usize {
        radar.sweep(k, wire);
    }
}

fn thermal_second(s: &Scenario) {
    let th = &s.sensors.thermal;
    for k in 0..th.rate_hz.ceil() as usize {
        black_box(render_thermal(s, 3.0 + k as f64 / th.rate_hz));
    }
}

fn bench(c: &mut Criterion) {
    let s = Scenario::load(std::path::Path::new("config/scenarios/foggy-workshop.toml")).unwrap();
    let mut g = c.benchmark_group("sim");
    g.sample_size(10);
    let mut wire = BytesMut::new();
    g.bench_function("lidar_one_second", |b| b.iter(|| lidar_second(&s)));
    g.bench_function("radar_one_second", |b| {
        b.iter(|| radar_second(&s, &mut wire))
    });
    g.bench_function("thermal_one_second", |b| b.iter(|| thermal_second(&s)));
    g.bench_function("all_sensors_one_second", |b| {
        b.iter(|| {
            lidar_second(&s);
            radar_second(&s, &mut wire);
            thermal_second(&s);
        })
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
