use super::*;
use crate::packet::PacketEncoder;
use crate::{DecoderConfig, ReturnMode};

/// Single-return packets at 600 rpm starting at `az0` and `ts0`.
fn stream(n: usize, az0: u32, ts0: u64, skip: &[usize]) -> Vec<[u8; 1206]> {
    (0..n)
        .filter(|i| !skip.contains(i))
        .map(|i| {
            let mut e = PacketEncoder::new(ReturnMode::Strongest, 0x22);
            for b in 0..12 {
                e.set_azimuth(b, ((az0 + i as u32 * 480 + b as u32 * 40) % 36000) as u16);
                for c in 0..32 {
                    e.set_channel(b, c, 2500, 1);
                }
            }
            e.set_timestamp(((ts0 + i as u64 * 1327) % 3_600_000_000) as u32);
            *e.bytes()
        })
        .collect()
}

/// Every rotation of `pkts`, cells and all, through the fast path or
/// the general one.
fn rotations(pkts: &[[u8; 1206]], general: bool, cfg: DecoderConfig) -> Vec<Rotation> {
    let d = Decoder::new(cfg);
    let mut a = Assembler::new(AssemblerConfig {
        max_columns: 1900,
        ..Default::default()
    });
    a.general_only = general;
    let mut out = vec![];
    for (i, p) in pkts.iter().enumerate() {
        let p = DataPacket::parse(p).unwrap();
        a.push(&d, &p, i as i64 * 1_327_104, &mut |r| out.push(r.clone()));
    }
    a.flush(&mut |r| out.push(r.clone()));
    out
}

proptest::proptest! {
    #![proptest_config(proptest::prelude::ProptestConfig::with_cases(24))]
    /// Random distances (some out of range, some zero), azimuth steps
    /// that jitter, wrap and stall, lost packets, both single-return
    /// modes, both frames, a column limit that overflows: the block
    /// fast path stores exactly what the general path stores.
    #[test]
    fn fast_path_matches_the_general_path(
        seed in 0u64..u64::MAX,
        last in proptest::bool::ANY,
        velodyne in proptest::bool::ANY,
        step in 20u32..60,
    ) {
        let mut x = seed | 1;
        let mut rnd = move |n: u32| {
            x ^= x << 13;
            x ^= x >> 7;
            x ^= x << 17;
            (x % n as u64) as u32
        };
        let mode = if last { ReturnMode::Last } else { ReturnMode::Strongest };
        let (mut az, mut ts) = (rnd(36000), rnd(3_600_000_000) as u64);
        let mut pkts = Vec::new();
        for _ in 0..200 {
            let mut e = PacketEncoder::new(mode, 0x22);
            for b in 0..12 {
                e.set_azimuth(b, (az % 36000) as u16);
                az += step + rnd(3);
                for c in 0..32 {
                    let raw = match rnd(10) {
                        0 => 0,
                        1 => 60_000,
                        _ => rnd(20_000) as u16 + 1,
                    };
                    e.set_channel(b, c, raw, rnd(256) as u8);
                }
            }
            e.set_timestamp((ts % 3_600_000_000) as u32);
            ts += 1327 * (1 + u64::from(rnd(20) == 0));
            pkts.push(*e.bytes());
        }
        let cfg = DecoderConfig {
            frame: if velodyne { crate::Frame::Velodyne } else { crate::Frame::Ros },
            ..Default::default()
        };
        let (fast, general) = (rotations(&pkts, false, cfg), rotations(&pkts, true, cfg));
        proptest::prop_assert_eq!(fast.len(), general.len());
        for (f, g) in fast.iter().zip(&general) {
            proptest::prop_assert_eq!(
                (f.points(), f.columns(), f.complete, f.lost_packets, f.overflow_points, f.stamp),
                (g.points(), g.columns(), g.complete, g.lost_packets, g.overflow_points, g.stamp)
            );
            proptest::prop_assert_eq!(&f.column_azimuth[..f.columns()], &g.column_azimuth[..g.columns()]);
            let n = f.columns() * LASERS * SLOTS;
            let diff = (0..n).find(|&i| f.cells[i] != g.cells[i]);
            proptest::prop_assert!(
                diff.is_none(),
                "cell {:?} of {n}: fast {:?} general {:?}",
                diff,
                diff.map(|i| f.cells[i]),
                diff.map(|i| g.cells[i])
            );
        }
    }
}

/// (points, complete, lost packets, stamp, columns) of a rotation.
type Summary = (usize, bool, u32, RotationStamp, usize);

fn run(pkts: &[[u8; 1206]], host_ns: i64) -> (Vec<Summary>, AssemblyStats) {
    let d = Decoder::new(DecoderConfig::default());
    let mut a = Assembler::new(AssemblerConfig::default());
    let mut out = vec![];
    for p in pkts {
        let p = DataPacket::parse(p).unwrap();
        a.push(&d, &p, host_ns, &mut |r| {
            out.push((r.points(), r.complete, r.lost_packets, r.stamp, r.columns()))
        });
    }
    (out, a.stats())
}

#[test]
fn rotations_cut_at_zero_with_organized_columns() {
    let (rots, stats) = run(&stream(76 * 3, 18000, 0, &[]), 0);
    assert_eq!(stats.lost_packets, 0);
    assert_eq!(rots.len(), 3, "partial first + 2 full cuts at 0°");
    assert!(!rots[0].1 && rots[1].1 && rots[2].1);
    // A full rotation at 600 rpm: 36000 / 20 per sequence = 1800 columns.
    assert_eq!(rots[1].4, 1800);
    assert_eq!(rots[1].0, 1800 * 16);
}

#[test]
fn a_snapshot_holds_every_cell_of_the_rotation_and_no_more() {
    let d = Decoder::new(DecoderConfig::default());
    let mut a = Assembler::new(AssemblerConfig::default());
    let mut checked = 0;
    for p in &stream(76 * 3, 18000, 0, &[]) {
        let p = DataPacket::parse(p).unwrap();
        a.push(&d, &p, 0, &mut |r| {
            let s = r.snapshot();
            assert_eq!(s.columns(), r.columns());
            assert_eq!(s.points(), r.points());
            assert_eq!((s.seq, s.complete, s.stamp), (r.seq, r.complete, r.stamp));
            assert!(s.iter().eq(r.iter()));
            for col in [0, r.columns() / 2, r.columns().saturating_sub(1)] {
                assert_eq!(s.column_azimuth(col), r.column_azimuth(col));
                assert_eq!(s.cell(3, col, 0), r.cell(3, col, 0));
            }
            assert_eq!(s.cell(0, r.columns(), 0), None);
            assert!(s.cells.len() < r.cells.len());
            checked += 1;
        });
    }
    assert_eq!(checked, 3);
}

#[test]
fn loss_is_counted_and_marks_the_rotation_incomplete() {
    let (rots, stats) = run(&stream(760 * 3, 18000, 0, &[1000, 1001, 1002]), 0);
    assert_eq!(stats.lost_packets, 3);
    let lossy: Vec<_> = rots.iter().filter(|r| r.2 > 0).collect();
    assert_eq!(lossy.len(), 1);
    assert_eq!(lossy[0].2, 3);
    assert!(!lossy[0].1, "incomplete");
    assert_eq!(
        lossy[0].4, 1800,
        "columns keep their azimuth across the gap"
    );
    assert_eq!(lossy[0].0, (1800 - 3 * 24) * 16);
}

#[test]
fn hour_rollover_is_not_loss_and_device_time_is_continuous() {
    // Start 1 s before the top of the hour; host clock at 10:59:59.
    let hour = 3_600_000_000_000i64;
    let host = 10 * hour + hour - 1_000_000_000;
    let (rots, stats) = run(&stream(760 * 3, 18000, 3_599_000_000, &[]), host);
    assert_eq!(stats.lost_packets, 0);
    let t: Vec<i64> = rots.iter().map(|r| r.3.device_ns).collect();
    assert!(t.windows(2).all(|w| w[1] > w[0]), "{t:?}");
    assert!(
        rots.iter().any(|r| r.3.device_ns >= 11 * hour),
        "crossed into the next hour"
    );
    for w in t.windows(2).skip(1) {
        assert!(
            (w[1] - w[0] - 100_000_000).abs() < 1_000_000,
            "100 ms per rotation: {}",
            w[1] - w[0]
        );
    }
}

#[test]
fn lost_between_handles_periods_and_rollover() {
    assert_eq!(lost_between(0, 1327, false), 0);
    assert_eq!(lost_between(0, 1328 * 4, false), 3);
    assert_eq!(lost_between(0, 664, true), 0);
    assert_eq!(lost_between(0, 664 * 3, true), 2);
    assert_eq!(lost_between(3_599_999_000, 327, false), 0);
}

/// Found by the fuzzer (fuzz/corpus/vlp16_data/crash-mixed-return-modes):
/// a stream whose return mode changes mid-rotation made the column index
/// underflow (a panic with debug assertions, a wrapped index without).
#[test]
fn a_return_mode_change_ends_the_rotation_instead_of_underflowing() {
    let dec = Decoder::new(DecoderConfig::default());
    let mut asm = Assembler::new(AssemblerConfig::default());
    let mut emitted = Vec::new();
    // The azimuth wraps (a cut) at block 10 of the single-return packet,
    // so the rotation starts at firing sequence 20; the dual packet after
    // it begins at sequence 12 (dual packets hold 12): before the start.
    let single = stream(1, 35_600, 0, &[]);
    let dual: Vec<[u8; 1206]> = stream(40, 440, 664, &[])
        .into_iter()
        .map(|mut b| {
            b[1204] = 0x39;
            b
        })
        .collect();
    for (i, b) in single
        .iter()
        .chain(&dual)
        .chain(&stream(40, 0, 0, &[]))
        .enumerate()
    {
        let p = DataPacket::parse(b).unwrap();
        asm.push(&dec, &p, i as i64, &mut |r| {
            emitted.push((r.points(), r.complete, r.overflow_points))
        });
    }
    // Each change of mode ends the rotation in progress, incomplete.
    assert!(emitted.len() >= 2, "{emitted:?}");
    assert!(emitted.iter().all(|e| !e.1 && e.2 == 0), "{emitted:?}");
}
