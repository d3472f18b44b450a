//! Pipeline stages per VLP-16 rotation, and Euclidean clustering on 30k
//! and 300k points at a 0.15 m tolerance. The issue quotes PCL's
//! EuclideanClusterExtraction at 2.9 ms and 160 ms; Debian's PCL 1.13 on
//! these same clouds here (tests/pcl/euclidean.cpp, kd-tree build
//! included) takes 79 ms and 728 ms.

use criterion::{Criterion, criterion_group, criterion_main};
use hazardd::pipeline::fusion::{Fusion, FusionConfig, fuse};
use hazardd::pipeline::hotspot::{ClusterConfig, Clusterer};
use hazardd::pipeline::temperature_mapping::{CameraConfig, Projector, Tempered, temper};
use hazardd::pipeline::virtual_scan::{Scan2d, VirtualScanConfig, virtual_scan};
use hazardd::sim::scenario::Scenario;
use std::hint::black_box;

/// Points on the walls, floor and objects of a room, like a LiDAR sees it.
fn room_cloud(n: usize, seed: u64) -> Vec<[f32; 3]> {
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

/// Points of simulated VLP-16 rotations (the real workload: ~29k per
/// rotation), `n` of them, from successive rotations of the workshop.
fn rotation_cloud(n: usize) -> Vec<[f32; 3]> {
    let s = Scenario::load(std::path::Path::new("config/scenarios/foggy-workshop.toml")).unwrap();
    let mut lidar = hazardd::sim::sensors::LidarSim::new(&s, 2);
    let dec = vlp16::Decoder::new(vlp16::DecoderConfig::default());
    let mut asm = vlp16::Assembler::new(vlp16::AssemblerConfig::default());
    let mut out = Vec::with_capacity(n);
    let mut k = 0.0f32;
    while out.len() < n {
        let (_, b) = lidar.next_packet();
        let p = vlp16::DataPacket::parse(b).unwrap();
        asm.push(&dec, &p, 0, &mut |r| {
            // Offset successive rotations so that 300k points are a larger scene.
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

fn bench(c: &mut Criterion) {
    let mut g = c.benchmark_group("pipeline");
    for n in [30_000usize, 300_000] {
        let pts = rotation_cloud(n);
        let cfg = ClusterConfig {
            tolerance_m: 0.15,
            min_points: 1,
            max_points: usize::MAX,
        };
        let mut cl = Clusterer::default();
        g.bench_function(format!("euclidean_clusters_{n}"), |b| {
            b.iter(|| {
                let mut k = 0;
                cl.extract(black_box(&pts), &cfg, |m| k += m.len());
                black_box(k)
            })
        });
    }
    let dense = room_cloud(30_000, 1);
    let cfg = ClusterConfig {
        tolerance_m: 0.15,
        min_points: 1,
        max_points: usize::MAX,
    };
    let mut cl = Clusterer::default();
    g.bench_function("euclidean_clusters_30000_dense_planes", |b| {
        b.iter(|| {
            let mut k = 0;
            cl.extract(black_box(&dense), &cfg, |m| k += m.len());
            black_box(k)
        })
    });
    // One simulated rotation through the stages.
    let s = Scenario::load(std::path::Path::new("config/scenarios/foggy-workshop.toml")).unwrap();
    let mut lidar = hazardd::sim::sensors::LidarSim::new(&s, 1);
    let dec = vlp16::Decoder::new(vlp16::DecoderConfig::default());
    let mut asm = vlp16::Assembler::new(vlp16::AssemblerConfig::default());
    let mut rot = None;
    for _ in 0..200 {
        let (_, b) = lidar.next_packet();
        let p = vlp16::DataPacket::parse(b).unwrap();
        asm.push(&dec, &p, 0, &mut |r| {
            if r.complete && rot.is_none() {
                rot = Some(r.clone());
            }
        });
    }
    let rot = rot.unwrap();
    let mut radar = hazardd::sim::sensors::RadarSim::new(&s, 1);
    let mut wire = bytes::BytesMut::new();
    radar.sweep(0, &mut wire);
    let f = <mpr::MprCodec as tokio_util::codec::Decoder>::decode(
        &mut mpr::MprCodec::default(),
        &mut wire,
    )
    .unwrap()
    .unwrap();
    let mut scan = mpr::RadarScan::default();
    scan.from_sweep(
        &mpr::SweepView::parse(&f.payload).unwrap(),
        &mpr::ScanConfig::default(),
        0,
    );
    let frame = thermal::ThermalFrame::from_centikelvin(
        640,
        480,
        &hazardd::sim::camera::render_thermal(&s, 0.0).centikelvin,
    );
    let (vcfg, fcfg) = (VirtualScanConfig::default(), FusionConfig::default());
    let proj = Projector::new(CameraConfig::default());
    let (mut vs, mut fu, mut tempered) =
        (Scan2d::default(), Fusion::default(), Tempered::default());
    g.bench_function("rotation_virtual_scan", |b| {
        b.iter(|| virtual_scan(black_box(&rot), &vcfg, &mut vs))
    });
    virtual_scan(&rot, &vcfg, &mut vs);
    g.bench_function("rotation_fusion", |b| {
        b.iter(|| fuse(black_box(&vs), &scan, &fcfg, &mut fu))
    });
    fuse(&vs, &scan, &fcfg, &mut fu);
    g.bench_function("rotation_temperature_mapping", |b| {
        b.iter(|| temper(&proj, &frame, black_box(&fu.obstacle), &mut tempered))
    });
    g.bench_function("rotation_whole_chain", |b| {
        let (mut cl, mut hot, mut idx) = (Clusterer::default(), Vec::new(), Vec::new());
        b.iter(|| {
            virtual_scan(black_box(&rot), &vcfg, &mut vs);
            fuse(&vs, &scan, &fcfg, &mut fu);
            temper(&proj, &frame, &fu.obstacle, &mut tempered);
            black_box(hazardd::pipeline::hotspot::detect(
                &mut cl,
                &tempered.points,
                333.15,
                &ClusterConfig::default(),
                &mut hot,
                &mut idx,
            ))
        })
    });
    // Flashover: rectangle detection + gradient on a 640×480 frame (OpenCV's
    // threshold → findContours → approxPolyDP takes about 0.4 ms here), and
    // SQME per rotation.
    let pre = Scenario::load(std::path::Path::new("config/scenarios/pre-flashover.toml")).unwrap();
    let door_frame = thermal::ThermalFrame::from_centikelvin(
        640,
        480,
        &hazardd::sim::camera::render_thermal(&pre, 0.0).centikelvin,
    );
    let dcfg = hazardd::pipeline::doors::DoorConfig::default();
    g.bench_function("doors_640x480", |b| {
        b.iter(|| {
            black_box(hazardd::pipeline::doors::detect(
                black_box(&door_frame),
                &dcfg,
            ))
        })
    });
    let b3 = hazardd::pipeline::sqme::Box3 {
        lo: [4.0, -1.0, -0.6],
        hi: [7.0, 1.0, 1.5],
    };
    g.bench_function("sqme_rotation", |b| {
        b.iter(|| black_box(hazardd::pipeline::sqme::sqme(&rot, black_box(&rot), &b3)))
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
