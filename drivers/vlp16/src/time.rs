//! Device time: the VLP-16 counts µs past the top of the hour. Absolute
//! time is the hour nearest to a reference (the host clock, or the NMEA
//! time when PPS is locked), within ±30 min (velodyne_decoder
//! `resolveHourAmbiguity`, ros-drivers `time_conversion.hpp`).

/// µs in an hour.
pub const HOUR_US: i64 = 3_600_000_000;

/// Resolves µs-past-hour to ns since the Unix epoch, choosing the hour that
/// puts it nearest to `reference_ns`.
pub fn resolve(us_past_hour: u32, reference_ns: i64) -> i64 {
    let hour_ns = HOUR_US * 1000;
    let base = reference_ns.div_euclid(hour_ns) * hour_ns;
    let t = us_past_hour as i64 * 1000;
    [base - hour_ns, base, base + hour_ns]
        .into_iter()
        .map(|h| h + t)
        .min_by_key(|c| (c - reference_ns).abs())
        .unwrap_or(base + t)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nearest_hour_across_rollover() {
        let hour = HOUR_US * 1000;
        let host = 10 * hour + 59 * 60 * 1_000_000_000; // 10:59 past some epoch hour
        // Device says 00:30 past the hour: host is at :59, so it is the next hour.
        assert_eq!(resolve(30_000_000, host), 11 * hour + 30_000_000_000);
        // Device says :58 while host says :59: same hour.
        assert_eq!(
            resolve(58 * 60_000_000, host),
            10 * hour + 58 * 60 * 1_000_000_000
        );
        // Device :59 while host is at :00:10 of the next hour: previous hour.
        assert_eq!(
            resolve(59 * 60_000_000, 11 * hour + 10_000_000_000),
            10 * hour + 59 * 60 * 1_000_000_000
        );
    }
}
