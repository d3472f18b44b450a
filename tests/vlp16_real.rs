//! The VLP-16 decoder on real captures, against the reference outputs in
//! ../shared/data/real/vlp16/ (see its PROVENANCE.md).

#[path = "support/real_data.rs"]
mod support;

use vlp16::pcap::CaptureReader;
use vlp16::rotation::{Assembler, AssemblerConfig, Rotation};
use vlp16::{DataPacket, Decoder, DecoderConfig, Frame, Interpolation};

/// A rotation's valid points in firing order, copied out.
#[derive(Debug, Clone)]
struct Cloud {
    points: Vec<[f32; 3]>,
    intensity: Vec<u8>,
    complete: bool,
    lost: u32,
}

fn cloud(r: &Rotation) -> Cloud {
    Cloud {
        points: r.iter_firing_order().map(|c| [c.x, c.y, c.z]).collect(),
        intensity: r.iter_firing_order().map(|c| c.intensity).collect(),
        complete: r.complete,
        lost: r.lost_packets,
    }
}

/// Decodes every data packet of a capture; returns the rotations emitted
/// while streaming and the trailing partial one.
fn decode_file(path: &std::path::Path, dcfg: DecoderConfig) -> (Vec<Cloud>, Option<Cloud>, u64) {
    let decoder = Decoder::new(dcfg);
    let mut asm = Assembler::new(AssemblerConfig::default());
    let mut reader = CaptureReader::open(path).unwrap();
    let mut buf = Vec::new();
    let mut out = Vec::new();
    let mut position = 0;
    while let Some(d) = reader.next_datagram(&mut buf) {
        let d = d.unwrap();
        match d.dst_port {
            2368 => {
                let p = DataPacket::parse(&buf).expect("real packets are valid");
                asm.push(&decoder, &p, d.time.as_nanos() as i64, &mut |r| {
                    out.push(cloud(r))
                });
            }
            8308 => position += 1,
            _ => {}
        }
    }
    let mut last = None;
    asm.flush(&mut |r| last = Some(cloud(r)));
    (out, last, position)
}

#[test]
fn veloview_frames_points_and_exact_coordinates() {
    let Some(path) =
        support::real_file("vlp16/veloview_vlp16_1200rpm_2014/vlp-16-test-90deg-1-50-frames.pcap")
    else {
        return;
    };
    // VeloView's rules: Velodyne frame, no vertical offset, every non-zero
    // distance, its interpolation; byte 1205 says HDL-32E (0x21) but the
    // configured model wins.
    let cfg = DecoderConfig {
        frame: Frame::Velodyne,
        vertical_offset: false,
        min_range_m: 0.0,
        max_range_m: 1000.0,
        interpolation: Interpolation::VeloView,
        ..Default::default()
    };
    let (frames, last, position) = decode_file(&path, cfg);
    let mut frames = frames;
    frames.extend(last);
    assert_eq!(position, 367);
    assert_eq!(frames.len(), 52, "frame_count");
    for (i, n) in [(0, 5736), (2, 13898), (16, 13860), (51, 274)] {
        assert_eq!(frames[i].points.len(), n, "frame {i}");
    }
    assert!(!frames[0].complete && !frames[51].complete && frames[16].complete);
    let f = &frames[16];
    for (i, want, intensity) in [
        (0, [0.0801272, 6.04037, -1.61865], 4),
        (13859, [-0.0094354, 4.91462, 1.31687], 29),
    ] {
        let got = f.points[i];
        for k in 0..3 {
            assert!(
                (got[k] - want[k]).abs() <= 1e-4,
                "point {i}: {got:?} vs {want:?}"
            );
        }
        assert_eq!(f.intensity[i], intensity);
    }
}

#[test]
fn mrpt_four_scans_at_a_zero_cut_no_loss() {
    let Some(path) = support::real_file("vlp16/mrpt_vlp16_gps_2016/sample_velodyne_vlp16_gps.pcap")
    else {
        return;
    };
    let cfg = DecoderConfig {
        min_range_m: 0.0,
        ..Default::default()
    };
    let (scans, last, position) = decode_file(&path, cfg);
    assert_eq!(position, 57);
    let counts: Vec<usize> = scans.iter().map(|c| c.points.len()).collect();
    assert_eq!(
        counts,
        vec![14522, 18561, 18554, 18482],
        "non-zero returns per piece"
    );
    assert_eq!(
        scans.iter().map(|c| c.complete).collect::<Vec<_>>(),
        vec![false, true, true, true]
    );
    assert!(scans.iter().all(|c| c.lost == 0));
    assert_eq!(
        last.unwrap().points.len(),
        3367,
        "trailing partial rotation"
    );
}

#[test]
fn mrpt_position_packets_give_gps_time_and_pps_lock() {
    use vlp16::position::{PositionPacket, PpsStatus, parse_nmea};
    let Some(path) = support::real_file("vlp16/mrpt_vlp16_gps_2016/sample_velodyne_vlp16_gps.pcap")
    else {
        return;
    };
    let mut reader = CaptureReader::open(&path).unwrap();
    let mut buf = Vec::new();
    let mut n = 0;
    while let Some(d) = reader.next_datagram(&mut buf) {
        let d = d.unwrap();
        if d.dst_port != 8308 {
            continue;
        }
        n += 1;
        let p = PositionPacket::parse(&buf).unwrap();
        assert_eq!(p.pps(), PpsStatus::Locked);
        let t = parse_nmea(p.nmea().unwrap()).unwrap();
        assert!(t.valid);
        assert_eq!(t.date, Some((2016, 1, 21)));
        // 2016-01-21T08:18:02Z
        assert_eq!(t.unix_s().unwrap().floor(), 1_453_364_282.0);
        // PPS-locked device clock: µs past the hour agrees with the NMEA
        // minutes and seconds (18:02.x).
        let past_hour_s = p.timestamp_us() as f64 / 1e6;
        assert!(
            (past_hour_s - (18.0 * 60.0 + 2.0)).abs() < 1.0,
            "{past_hour_s}"
        );
        let abs = vlp16::time::resolve(p.timestamp_us(), (t.unix_s().unwrap() * 1e9) as i64);
        assert!((abs as f64 / 1e9 - 1_453_364_282.3).abs() < 0.5);
    }
    assert_eq!(n, 57);
}

#[test]
fn einride_packet0_field_by_field_and_1000_packets_without_loss() {
    let (Some(bin), Some(golden), Some(rec)) = (
        support::real_file("vlp16/einride_vlp16_2019/packet.bin"),
        support::real_file("vlp16/einride_vlp16_2019/packet0_expected.json"),
        support::real_file("vlp16/einride_vlp16_2019/recording.bin"),
    ) else {
        return;
    };
    let bytes = std::fs::read(bin).unwrap();
    let g: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(golden).unwrap()).unwrap();
    let p = DataPacket::parse(&bytes).unwrap();
    assert_eq!(
        p.timestamp_us() as u64,
        g["timestamp_us_past_hour"].as_u64().unwrap()
    );
    assert_eq!(
        p.return_mode().to_byte() as u64,
        g["return_mode"].as_u64().unwrap()
    );
    assert_eq!(p.product_id() as u64, g["product_id"].as_u64().unwrap());
    let blocks = g["blocks"].as_array().unwrap();
    assert_eq!(blocks.len(), 12);
    for (b, blk) in blocks.iter().enumerate() {
        assert_eq!(p.azimuth(b) as u64, blk["azimuth"].as_u64().unwrap());
        let ch = blk["channels"].as_array().unwrap();
        assert_eq!(ch.len(), 32);
        for (c, v) in ch.iter().enumerate() {
            assert_eq!(
                p.distance(b, c) as u64,
                v["distance"].as_u64().unwrap(),
                "b{b} c{c}"
            );
            assert_eq!(
                p.reflectivity(b, c) as u64,
                v["reflectivity"].as_u64().unwrap()
            );
        }
    }
    assert_eq!(p.azimuth(0), 0x2866);
    let rec = std::fs::read(rec).unwrap();
    assert_eq!(rec.len(), 1000 * 1206);
    let decoder = Decoder::new(DecoderConfig::default());
    let mut asm = Assembler::new(AssemblerConfig::default());
    let mut rotations = 0;
    for chunk in rec.chunks(1206) {
        let p = DataPacket::parse(chunk).unwrap();
        assert_eq!(p.return_mode(), vlp16::ReturnMode::Strongest);
        assert_eq!(p.product_id(), 0x22);
        assert!(p.timestamp_us() < 3_600_000_000);
        asm.push(&decoder, &p, 0, &mut |_| rotations += 1);
    }
    assert_eq!(asm.stats().lost_packets, 0);
    assert_eq!(asm.stats().packets, 1000);
    assert!(rotations >= 13, "{rotations} rotations in 1.3 s at 600 rpm");
}

#[test]
fn nebula_dual_return_matches_ground_truth_cloud() {
    use std::collections::HashMap;
    let (Some(pcap), Some(pcd)) = (
        support::real_file("vlp16/nebula_vlp16_dual_2023/nebula_vlp16_dual.derived.pcap"),
        support::real_file("vlp16/nebula_vlp16_dual_2023/1673400472138016708.pcd"),
    ) else {
        return;
    };
    let gt = hazardd::pcd::PointCloud::parse(&std::fs::read(pcd).unwrap()).unwrap();
    assert_eq!(gt.len(), 14831);
    // Nebula's settings (VLP16.yaml, velodyne_ros_decoder_test_vlp16.cpp):
    // ROS frame, no vertical offset, 0.3..300 m, cut at 0° per point, and
    // its azimuth interpolation (see Interpolation::Nebula).
    let base = DecoderConfig {
        frame: Frame::Ros,
        vertical_offset: false,
        min_range_m: 0.3,
        max_range_m: 300.0,
        interpolation: Interpolation::Nebula,
        ..Default::default()
    };
    let rotations = |cfg: DecoderConfig| {
        let decoder = Decoder::new(cfg);
        let mut asm = Assembler::new(AssemblerConfig {
            granularity: vlp16::CutGranularity::Point,
            ..Default::default()
        });
        let mut reader = CaptureReader::open(&pcap).unwrap();
        let mut buf = Vec::new();
        let mut out: Vec<Vec<vlp16::Cell>> = Vec::new();
        while let Some(d) = reader.next_datagram(&mut buf) {
            d.unwrap();
            let p = DataPacket::parse(&buf).unwrap();
            assert!(p.return_mode().is_dual());
            asm.push(&decoder, &p, 0, &mut |r| {
                out.push(r.iter().copied().collect())
            });
        }
        out
    };
    let ours = rotations(base);
    assert_eq!(ours.len(), 4, "four full cuts in 603 packets");
    let last = &ours[3];
    // Index our points by (ring, raw distance).
    let mut index: HashMap<(u8, i64), Vec<usize>> = HashMap::new();
    for (i, c) in last.iter().enumerate() {
        let r = (c.x * c.x + c.y * c.y + c.z * c.z).sqrt();
        index
            .entry((c.ring, (r / 0.002).round() as i64))
            .or_default()
            .push(i);
    }
    let mut used = vec![false; last.len()];
    let mut errs = Vec::new();
    let (x, y, ring, dist) = (
        gt.field("x").unwrap(),
        gt.field("y").unwrap(),
        gt.field("channel").unwrap(),
        gt.field("distance").unwrap(),
    );
    for i in 0..gt.len() {
        let key = (ring[i] as u8, (dist[i] / 0.002).round() as i64);
        let best = index
            .get(&key)
            .into_iter()
            .flatten()
            .map(|&j| {
                let e =
                    ((last[j].x as f64 - x[i]).powi(2) + (last[j].y as f64 - y[i]).powi(2)).sqrt();
                (e, j)
            })
            // Nebula does not interpolate the last block, so its two firing
            // sequences can land on identical coordinates: prefer a point
            // not matched yet among equally near ones.
            .min_by(|a, b| {
                let key = |(e, j): &(f64, usize)| ((e * 1e9).round() as i64, used[*j]);
                key(a).cmp(&key(b))
            })
            .unwrap_or_else(|| panic!("ground-truth point {i} has no counterpart"));
        errs.push(best.0);
        used[best.1] = true;
    }
    errs.sort_by(f64::total_cmp);
    let median = errs[errs.len() / 2];
    let max = errs[errs.len() - 1];
    eprintln!("xy error vs Nebula: median {median:.2e} m, max {max:.2e} m");
    assert!(
        median < 1e-6 && max < 1e-5,
        "x and y to the micrometre: median {median}, max {max}"
    );
    // The count: Nebula starts a new scan with the whole packet in which the
    // azimuth wraps, so the returns of that packet that precede 0° belong to
    // its next scan. Those are exactly the points we have in addition.
    let extra: Vec<&vlp16::Cell> = last
        .iter()
        .zip(&used)
        .filter(|(_, u)| !**u)
        .map(|(c, _)| c)
        .collect();
    assert_eq!(last.len(), gt.len() + extra.len());
    assert_eq!(extra.len(), 40);
    for c in &extra {
        let az = (-c.y).atan2(c.x).to_degrees().rem_euclid(360.0);
        assert!(
            az > 359.0,
            "extra point at {az}° is not in the wrapping packet"
        );
    }
    // z: equal without the vertical offset; with it, off by exactly the
    // manual's per-laser term.
    let with_offset = rotations(DecoderConfig {
        vertical_offset: true,
        ..base
    });
    let offsets = vlp16::Model::Vlp16.vertical_offsets_mm();
    let rings = vlp16::Model::Vlp16.rings();
    for (a, b) in last.iter().zip(&with_offset[3]) {
        let laser = rings.iter().position(|&r| r == a.ring).unwrap();
        assert!((b.z - a.z - (offsets[laser] / 1000.0) as f32).abs() < 1e-6);
        assert_eq!((a.x, a.y), (b.x, b.y));
    }
    let z = gt.field("z").unwrap();
    let mut zerr: f64 = 0.0;
    for i in 0..gt.len() {
        let key = (ring[i] as u8, (dist[i] / 0.002).round() as i64);
        let j = index[&key]
            .iter()
            .copied()
            .min_by(|&a, &b| {
                let ea = (last[a].x as f64 - x[i]).abs() + (last[a].y as f64 - y[i]).abs();
                let eb = (last[b].x as f64 - x[i]).abs() + (last[b].y as f64 - y[i]).abs();
                ea.total_cmp(&eb)
            })
            .unwrap();
        zerr = zerr.max((last[j].z as f64 - z[i]).abs());
    }
    assert!(zerr < 1e-5, "z without offset: {zerr}");
}

#[test]
fn virtual_scans_of_the_static_real_captures_are_stable() {
    use hazardd::pipeline::virtual_scan::{Scan2d, VirtualScanConfig, virtual_scan};
    for rel in [
        "vlp16/mrpt_vlp16_gps_2016/sample_velodyne_vlp16_gps.pcap",
        "vlp16/einride_vlp16_2019/recording.derived.pcap",
    ] {
        let Some(path) = support::real_file(rel) else {
            continue;
        };
        let decoder = Decoder::new(DecoderConfig::default());
        let mut asm = Assembler::new(AssemblerConfig::default());
        let cfg = VirtualScanConfig {
            z_min_m: -0.3,
            z_max_m: 0.3,
            ..Default::default()
        };
        let mut reader = CaptureReader::open(&path).unwrap();
        let mut buf = Vec::new();
        let mut scans: Vec<Scan2d> = Vec::new();
        let mut complete = 0;
        while let Some(d) = reader.next_datagram(&mut buf) {
            if d.unwrap().dst_port != 2368 {
                continue;
            }
            let p = DataPacket::parse(&buf).unwrap();
            asm.push(&decoder, &p, 0, &mut |r| {
                if r.complete {
                    complete += 1;
                    let mut s = Scan2d::default();
                    virtual_scan(r, &cfg, &mut s);
                    scans.push(s);
                }
            });
        }
        assert!(complete >= 3, "{rel}: {complete} complete rotations");
        assert_eq!(scans.len(), complete, "a scan for every full rotation");
        for w in scans.windows(2) {
            let (a, b) = (&w[0], &w[1]);
            let both: Vec<f32> = (0..a.len())
                .filter(|&i| !a.no_return[i] && !b.no_return[i])
                .map(|i| (a.range[i] - b.range[i]).abs())
                .collect();
            let valid = (0..a.len()).filter(|&i| !a.no_return[i]).count();
            assert!(
                both.len() as f64 >= 0.9 * valid as f64,
                "{rel}: bins flicker ({} of {valid})",
                both.len()
            );
            let mut d = both.clone();
            d.sort_by(f32::total_cmp);
            let median = d[d.len() / 2];
            assert!(
                median < 0.02,
                "{rel}: consecutive scans differ by a median {median} m"
            );
        }
    }
}
