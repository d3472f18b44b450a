//! Pipeline stages per VLP-16 rotation, and Euclidean clustering on 30k
//! and 300k points at a 0.15 m tolerance. The issue quotes PCL's
//! EuclideanClusterExtraction at 2.9 ms and 160 ms; Debian's PCL 1.13 on
//! these same clouds here takes 69–79 ms and 724–730 ms (tests/pcl.rs
//! clusters every cloud below with PCL too, checks the members are the
//! same, and prints PCL's time: `HAZARDD_PCL_REPEATS=5 cargo test
//! --release --test pcl -- --nocapture benchmark`).

use criterion::{Criterion, criterion_group, criterion_main};
use hazardd::pipeline::fusion::{Fusion, FusionConfig, fuse};
use hazardd::pipeline::hotspot::{ClusterConfig, Clusterer};
use hazardd::pipeline::temperature_mapping::{CameraConfig, Projector, Tempered, temper};
use hazardd::pipeline::virtual_scan::{Scan2d, VirtualScanConfig, virtual_scan};
use hazardd::sim::samples;
use hazardd::sim::scenario::Scenario;
use std::hint::black_box;

fn bench(c: &mut Criterion) {
    let mut g = c.benchmark_group("pipeline");
    let workshop =
        Scenario::load(std::path::Path::new("config/scenarios/foggy-workshop.toml")).unwrap();
    let cfg = ClusterConfig {
        tolerance_m: 0.15,
        min_points: 1,
        max_points: usize::MAX,
    };
    let clouds = samples::clustering_benchmark_clouds(&workshop);
    for (name, pts) in &clouds {
        let mut cl = Clusterer::default();
        g.bench_function(format!("euclidean_clusters_{name}"), |b| {
            b.iter(|| {
                let mut k = 0;
                cl.extract(black_box(pts), &cfg, |m| k += m.len());
                black_box(k)
            })
        });
    }
    // One simulated rotation through the stages.
    let s = workshop;
    let rot = samples::rotations(&s, 1, 1).remove(0);
    let scan = samples::radar_scans(&s, 1, 1).unwrap().remove(0);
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
    // Own group: its throughput (pixels) must not carry over.
    let mut d = c.benchmark_group("doors_cluttered");
    // The cluttered frames (door, blobs, lamp; blur and noise) at
    // every resolution; the threshold sits 10.85 K above the 21 °C wall.
    let cluttered_cfg = hazardd::pipeline::doors::DoorConfig {
        threshold_c: 31.85,
        ..dcfg
    };
    for (w, h) in [(320, 240), (640, 480), (1280, 960), (2560, 1920)] {
        let f = hazardd::sim::door_scene::DoorScene::cluttered(w, h).render();
        assert_eq!(
            hazardd::pipeline::doors::detect(&f, &cluttered_cfg).len(),
            1,
            "the door, not the distractors"
        );
        d.throughput(criterion::Throughput::Elements(u64::from(w * h)));
        d.bench_function(format!("{w}x{h}"), |b| {
            b.iter(|| {
                black_box(hazardd::pipeline::doors::detect(
                    black_box(&f),
                    &cluttered_cfg,
                ))
            })
        });
    }
    d.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
