//! The 2D laser logs of the SLAM benchmark (Kümmerle et al. 2009), parsed
//! into scans with their odometry: CARMEN (`FLASER`, `ODOM`) and g2o files
//! with `ROBOTLASER1` scans (their sequential `EDGE_SE2` as odometry).
//!
//! What the SLAM must not see is never parsed: a FLASER line's first pose
//! triple (the logger's or GMapping's estimate), a g2o file's `VERTEX_SE2`
//! poses and a ROBOTLASER1 line's laser and robot poses (the optimized
//! reference trajectory). With `--no-odometry` a FLASER line's second pose
//! triple is not parsed either.

use crate::pose::Pose;

/// One laser scan of a log.
#[derive(Debug, Clone, PartialEq)]
pub struct LogScan {
    /// The scan's timestamp as written (ipc_timestamp), seconds.
    pub t_s: f64,
    /// Ranges, metres, beam k at `angle_min + k·angle_step`.
    pub ranges: Vec<f32>,
    /// First beam's angle, radians (robot frame, counter-clockwise).
    pub angle_min: f64,
    /// Angle between beams, radians.
    pub angle_step: f64,
    /// Readings at or beyond this are "no return", metres.
    pub max_range: f32,
    /// The odometry pose at the scan, when the log has odometry and it is
    /// wanted.
    pub odometry: Option<Pose>,
}

/// A parse failure: the line and what was wrong.
#[derive(Debug, thiserror::Error)]
#[error("line {line}: {what}")]
pub struct ParseError {
    /// 1-based line number.
    pub line: usize,
    /// What was wrong.
    pub what: String,
}

fn num<T: std::str::FromStr>(tok: Option<&str>, line: usize, what: &str) -> Result<T, ParseError> {
    tok.and_then(|t| t.parse().ok()).ok_or_else(|| ParseError {
        line,
        what: format!("expected a number for {what}"),
    })
}

/// A reading count (1..=10 000) and that many ranges.
fn read_ranges<'a>(
    tok: &mut impl Iterator<Item = &'a str>,
    line: usize,
) -> Result<Vec<f32>, ParseError> {
    let n: usize = num(tok.next(), line, "the number of readings")?;
    if n == 0 || n > 10_000 {
        return Err(ParseError {
            line,
            what: format!("{n} readings"),
        });
    }
    (0..n)
        .map(|_| num::<f32>(tok.next(), line, "a range"))
        .collect()
}

/// The SICK "no return" codes (81.83, 81.91) and anything beyond the
/// scanner's range: not obstacles.
const CARMEN_MAX_RANGE: f32 = 80.0;

/// Parses a CARMEN log's FLASER lines (old format: 180 beams span 1°,
/// 360 beams 0.5°, the first at −90°). With `odometry`, a scan's
/// odometry is its line's second pose triple.
pub fn parse_carmen(text: &str, odometry: bool) -> Result<Vec<LogScan>, ParseError> {
    let mut out = Vec::new();
    for (i, raw) in text.lines().enumerate() {
        let line = i + 1;
        let mut tok = raw.split_ascii_whitespace();
        if tok.next() != Some("FLASER") {
            continue;
        }
        let ranges = read_ranges(&mut tok, line)?;
        let n = ranges.len();
        // The first pose triple is an estimate: skipped unread.
        for _ in 0..3 {
            tok.next().ok_or_else(|| ParseError {
                line,
                what: "the line ends before its poses".into(),
            })?;
        }
        let odom = if odometry {
            let x = num(tok.next(), line, "odom_x")?;
            let y = num(tok.next(), line, "odom_y")?;
            let yaw = num(tok.next(), line, "odom_theta")?;
            Some(Pose::new(x, y, yaw))
        } else {
            for _ in 0..3 {
                tok.next();
            }
            None
        };
        let t_s = num(tok.next(), line, "ipc_timestamp")?;
        let step = std::f64::consts::PI / n as f64;
        out.push(LogScan {
            t_s,
            ranges,
            angle_min: -std::f64::consts::FRAC_PI_2,
            angle_step: step,
            max_range: CARMEN_MAX_RANGE,
            odometry: odom,
        });
    }
    Ok(out)
}

/// Parses a g2o file's ROBOTLASER1 scans; with `odometry`, the sequential
/// `EDGE_SE2 i i+1` constraints chained from the first vertex are the
/// odometry (scan k belongs to the k-th vertex).
pub fn parse_g2o(text: &str, odometry: bool) -> Result<Vec<LogScan>, ParseError> {
    let mut out = Vec::new();
    let mut seq: Vec<Option<Pose>> = Vec::new();
    for (i, raw) in text.lines().enumerate() {
        let line = i + 1;
        let mut tok = raw.split_ascii_whitespace();
        match tok.next() {
            Some("ROBOTLASER1") => {
                let _type = tok.next();
                let angle_min: f64 = num(tok.next(), line, "start_angle")?;
                let _fov: f64 = num(tok.next(), line, "fov")?;
                let angle_step: f64 = num(tok.next(), line, "resolution")?;
                let max_range: f32 = num(tok.next(), line, "max_range")?;
                let _accuracy = tok.next();
                let _remission_mode = tok.next();
                let ranges = read_ranges(&mut tok, line)?;
                let m: usize = num(tok.next(), line, "the number of remissions")?;
                // Remissions, then the laser pose, the robot pose (the
                // reference: skipped unread), tv, rv, forward and side
                // safety, turn axis.
                for _ in 0..m + 6 + 5 {
                    tok.next().ok_or_else(|| ParseError {
                        line,
                        what: "the line ends before its timestamp".into(),
                    })?;
                }
                let t_s = num(tok.next(), line, "ipc_timestamp")?;
                out.push(LogScan {
                    t_s,
                    ranges,
                    angle_min,
                    angle_step,
                    max_range,
                    odometry: None,
                });
            }
            Some("EDGE_SE2") if odometry => {
                let a: usize = num(tok.next(), line, "the edge's first vertex")?;
                let b: usize = num(tok.next(), line, "the edge's second vertex")?;
                if b != a + 1 {
                    continue;
                }
                let x = num(tok.next(), line, "the edge's x")?;
                let y = num(tok.next(), line, "the edge's y")?;
                let yaw = num(tok.next(), line, "the edge's theta")?;
                if seq.len() <= a {
                    seq.resize(a + 1, None);
                }
                seq[a] = Some(Pose::new(x, y, yaw));
            }
            _ => {}
        }
    }
    if odometry {
        let mut p = Pose::default();
        for (k, scan) in out.iter_mut().enumerate() {
            scan.odometry = Some(p);
            match seq.get(k).copied().flatten() {
                Some(step) => p = p.compose(&step),
                None if k + 1 < seq.len().max(1) => {
                    return Err(ParseError {
                        line: 0,
                        what: format!("no sequential EDGE_SE2 {k} {}", k + 1),
                    });
                }
                None => {}
            }
        }
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_flaser_line_reads_ranges_odometry_and_time_not_the_estimate() {
        let text = "# c\nODOM 0 0 0 0 0 0 1 h 1\nFLASER 3 1.0 2.0 81.83 9 9 9 0.5 0.25 0.1 12.5 host 12.6\n";
        let s = parse_carmen(text, true).expect("parses");
        assert_eq!(s.len(), 1);
        assert_eq!(s[0].ranges, vec![1.0, 2.0, 81.83]);
        assert_eq!(s[0].odometry, Some(Pose::new(0.5, 0.25, 0.1)));
        assert_eq!(s[0].t_s, 12.5);
        assert!((s[0].angle_step - std::f64::consts::PI / 3.0).abs() < 1e-12);
        let s = parse_carmen(text, false).expect("parses");
        assert_eq!(s[0].odometry, None);
    }

    #[test]
    fn a_truncated_line_names_its_number() {
        let e = parse_carmen("FLASER 3 1.0 2.0\n", true).expect_err("truncated");
        assert_eq!(e.line, 1);
    }

    #[test]
    fn g2o_odometry_chains_the_sequential_edges() {
        let text = "VERTEX_SE2 0 5 5 1\n\
            ROBOTLASER1 0 -1.5 3.1 0.5 50 0.1 0 2 1.0 2.0 0 9 9 9 9 9 9 0 0 0 0 0 100.0 h 1\n\
            VERTEX_SE2 1 6 6 1\n\
            ROBOTLASER1 0 -1.5 3.1 0.5 50 0.1 0 2 1.5 2.5 0 9 9 9 9 9 9 0 0 0 0 0 101.0 h 2\n\
            EDGE_SE2 0 1 1.0 0.0 0.5 500 0 0 500 0 5000\n\
            EDGE_SE2 0 1 7.0 7.0 0.5 500 0 0 500 0 5000\n";
        // The second 0→1 edge overrides (a file has one); a loop edge i→j,
        // j ≠ i+1, would be skipped.
        let s = parse_g2o(text, true).expect("parses");
        assert_eq!(s.len(), 2);
        assert_eq!(s[0].odometry, Some(Pose::default()));
        assert_eq!(s[1].odometry, Some(Pose::new(7.0, 7.0, 0.5)));
        assert_eq!(s[1].t_s, 101.0);
        assert_eq!(s[1].ranges, vec![1.5, 2.5]);
    }
}
