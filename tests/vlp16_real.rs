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
                asm.push(&decoder, &p, d.time.as_nanos() as i64, &mut |r| out.push(cloud(r)));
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
    let Some(path) = support::real_file("vlp16/veloview_vlp16_1200rpm_2014/vlp-16-test-90deg-1-50-frames.pcap") else {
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
            assert!((got[k] - want[k]).abs() <= 1e-4, "point {i}: {got:?} vs {want:?}");
        }
        assert_eq!(f.intensity[i], intensity);
    }
}

#[test]
fn mrpt_four_scans_at_a_zero_cut_no_loss() {
    let Some(path) = support::real_file("vlp16/mrpt_vlp16_gps_2016/sample_velodyne_vlp16_gps.pcap") else {
        return;
    };
    let cfg = DecoderConfig {
        min_range_m: 0.0,
        ..Default::default()
    };
    let (scans, last, position) = decode_file(&path, cfg);
    assert_eq!(position, 57);
    let counts: Vec<usize> = scans.iter().map(|c| c.points.len()).collect();
    assert_eq!(counts, vec![14522, 18561, 18554, 18482], "non-zero returns per piece");
    assert_eq!(
        scans.iter().map(|c| c.complete).collect::<Vec<_>>(),
        vec![false, true, true, true]
    );
    assert!(scans.iter().all(|c| c.lost == 0));
    assert_eq!(last.unwrap().points.len(), 3367, "trailing partial rotation");
}
