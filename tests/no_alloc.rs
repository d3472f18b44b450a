//! After warm-up, the perception stages allocate nothing per rotation, point
//! or pixel: virtual scan, fusion, temperature mapping and the Euclidean
//! clustering of hotspot detection (counting global allocator; one test in
//! this binary, so that no other test's allocations are counted).

#[path = "support/counting_alloc.rs"]
mod counting_alloc;

use std::path::Path;

use counting_alloc::allocations;
use hazardd::pipeline::fusion::{Fusion, FusionConfig, fuse};
use hazardd::pipeline::hotspot::{ClusterConfig, Clusterer};
use hazardd::pipeline::temperature_mapping::{CameraConfig, Projector, Tempered, temper};
use hazardd::pipeline::virtual_scan::{Scan2d, VirtualScanConfig, virtual_scan};
use hazardd::sim::samples;
use hazardd::sim::scenario::Scenario;

#[test]
fn steady_state_perception_allocates_nothing() {
    let s = Scenario::load(Path::new("config/scenarios/foggy-workshop.toml")).unwrap();
    let rotations = samples::rotations(&s, 4, 6);
    let scan = samples::radar_scans(&s, 4, 1).unwrap().remove(0);
    let cam = s.sensors.thermal.clone();
    let frame = thermal::ThermalFrame::from_centikelvin(
        cam.width,
        cam.height,
        &hazardd::sim::camera::render_thermal(&s, 0.0).centikelvin,
    );
    let (vcfg, fcfg) = (VirtualScanConfig::default(), FusionConfig::default());
    let proj = Projector::new(CameraConfig::default());
    let cluster = ClusterConfig {
        tolerance_m: 0.15,
        min_points: 1,
        max_points: usize::MAX,
    };
    let (mut vs, mut fu, mut tempered) =
        (Scan2d::default(), Fusion::default(), Tempered::default());
    let mut clusterer = Clusterer::default();
    let mut cloud: Vec<[f32; 3]> = Vec::new();
    let mut hot: Vec<[f32; 3]> = Vec::new();
    let mut members = 0usize;
    let mut run = |members: &mut usize| {
        for r in &rotations {
            virtual_scan(r, &vcfg, &mut vs);
            fuse(&vs, &scan, &fcfg, &mut fu);
            temper(&proj, &frame, &fu.obstacle, &mut tempered);
            hot.clear();
            hot.extend(tempered.points.iter().map(|p| [p[0], p[1], p[2]]));
            clusterer.extract(&hot, &cluster, |m| *members += m.len());
            // The whole rotation's points, as `hazardd hotspots` clusters a cloud.
            cloud.clear();
            cloud.extend(r.iter().map(|c| [c.x, c.y, c.z]));
            clusterer.extract(&cloud, &cluster, |m| *members += m.len());
        }
    };
    // Warm-up: every buffer grows to the largest rotation.
    run(&mut members);
    let (before, warm) = (allocations(), members);
    run(&mut members);
    let after = allocations();
    assert!(
        warm > 100_000,
        "the rotations were clustered: {warm} members"
    );
    assert_eq!(members, 2 * warm, "the same clusters both times");
    assert_eq!(after - before, 0, "allocations in steady state");
}
