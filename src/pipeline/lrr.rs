//! Laser-radar ratio (LRR, SmokeBot D1.7, used by the paper and the
//! deliverable's smoke layer): per bin the LiDAR range over the radar range,
//! clipped to [0, 1] — 1 in clear air, lower as aerosol echoes shorten the
//! LiDAR, 0 where the LiDAR gets no echo at all — and per scan the mean
//! over bins where the radar sees something. `1 − LRR` is the smoke level
//! the remote-low-visibility hazard and the smoke map layer use.

use super::virtual_scan::Scan2d;

/// Per-bin LRR into `out` (NaN where the radar has no return); returns the
/// scan's mean LRR, or `None` when the radar saw nothing.
pub fn laser_radar_ratio(lidar: &Scan2d, radar: &Scan2d, out: &mut Vec<f32>) -> Option<f32> {
    out.clear();
    let (mut sum, mut n) = (0.0f64, 0usize);
    for b in 0..lidar.len().min(radar.len()) {
        let v = if radar.no_return[b] {
            f32::NAN
        } else if lidar.no_return[b] {
            0.0
        } else {
            (lidar.range[b] / radar.range[b].max(1e-3)).clamp(0.0, 1.0)
        };
        if v.is_finite() {
            sum += v as f64;
            n += 1;
        }
        out.push(v);
    }
    (n > 0).then(|| (sum / n as f64) as f32)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ratio_per_bin_and_scan() {
        let mut l = Scan2d::default();
        let mut r = Scan2d::default();
        l.reset(4);
        r.reset(4);
        for (b, (lr, rr)) in [
            (Some(4.0), Some(4.0)),
            (Some(1.0), Some(4.0)),
            (None, Some(2.0)),
            (Some(3.0), None),
        ]
        .into_iter()
        .enumerate()
        {
            if let Some(x) = lr {
                l.range[b] = x;
                l.no_return[b] = false;
            }
            if let Some(x) = rr {
                r.range[b] = x;
                r.no_return[b] = false;
            }
        }
        let mut v = vec![];
        let mean = laser_radar_ratio(&l, &r, &mut v).unwrap();
        assert_eq!(&v[..3], &[1.0, 0.25, 0.0]);
        assert!(v[3].is_nan());
        assert!((mean - 1.25 / 3.0).abs() < 1e-6);
    }
}
