//! Pure parsers for the kernel files the monitors read. Kept apart from the
//! tasks so that fixtures test them byte for byte.

/// One interface's line of `/proc/net/wireless`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WirelessLine {
    /// Link quality (driver-defined scale, often out of 70).
    pub link_quality: f64,
    /// Signal level in dBm.
    pub signal_dbm: f64,
    /// Noise level in dBm (often -256 = unknown).
    pub noise_dbm: f64,
}

/// Finds `iface` in `/proc/net/wireless`:
///
/// ```text
/// Inter-| sta-|   Quality        |   Discarded packets               | Missed | WE
///  face | tus | link level noise |  nwid  crypt   frag  retry   misc | beacon | 22
///  wlan0: 0000   54.  -56.  -256        0      0      0      0      0        0
/// ```
///
/// Values may carry a trailing `.` (updated since last read). Some drivers
/// report the level as an unsigned byte (e.g. 200 for -56 dBm); values above
/// 0 are converted back from that encoding.
pub fn parse_wireless(text: &str, iface: &str) -> Option<WirelessLine> {
    for line in text.lines().skip(2) {
        let Some((name, rest)) = line.split_once(':') else {
            continue;
        };
        if name.trim() != iface {
            continue;
        }
        let mut f = rest
            .split_whitespace()
            .skip(1)
            .map(|t| t.trim_end_matches('.').parse::<f64>());
        let link_quality = f.next()?.ok()?;
        let level = f.next()?.ok()?;
        let noise = f.next()?.ok()?;
        let dbm = |v: f64| if v > 0.0 { v - 256.0 } else { v };
        return Some(WirelessLine {
            link_quality,
            signal_dbm: dbm(level),
            noise_dbm: dbm(noise),
        });
    }
    None
}

/// The 1-minute load average from `/proc/loadavg`.
pub fn parse_loadavg(text: &str) -> Option<f64> {
    text.split_whitespace().next()?.parse().ok()
}

/// `MemAvailable` from `/proc/meminfo`, in MiB.
pub fn parse_mem_available_mib(text: &str) -> Option<f64> {
    let line = text.lines().find(|l| l.starts_with("MemAvailable:"))?;
    let kib: f64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kib / 1024.0)
}

/// A sysfs temperature file: one integer, scaled to °C.
pub fn parse_scaled(text: &str, scale: f64) -> Option<f64> {
    let v: f64 = text.trim().parse().ok()?;
    let c = v * scale;
    c.is_finite().then_some(c)
}

#[cfg(test)]
mod tests {
    use super::*;

    const WIRELESS: &str = "Inter-| sta-|   Quality        |   Discarded packets               | Missed | WE\n face | tus | link level noise |  nwid  crypt   frag  retry   misc | beacon | 22\n wlan0: 0000   54.  -56.  -256        0      0      0      0      0        0\n  wlp3s0: 0000   40   200   0        0      0      0      0      0        0\n";

    #[test]
    fn wireless_lines() {
        let w = parse_wireless(WIRELESS, "wlan0").unwrap();
        assert_eq!(
            (w.link_quality, w.signal_dbm, w.noise_dbm),
            (54.0, -56.0, -256.0)
        );
        let u = parse_wireless(WIRELESS, "wlp3s0").unwrap();
        assert_eq!(u.signal_dbm, -56.0, "unsigned-byte encoding");
        assert!(parse_wireless(WIRELESS, "wlan1").is_none());
        assert!(parse_wireless("garbage", "wlan0").is_none());
        assert!(parse_wireless("a\nb\n wlan0: 0000 x y z\n", "wlan0").is_none());
    }

    #[test]
    fn proc_files() {
        assert_eq!(parse_loadavg("0.24 0.12 0.04 1/115 2218\n"), Some(0.24));
        assert_eq!(
            parse_mem_available_mib("MemTotal: 100 kB\nMemAvailable:    2048 kB\n"),
            Some(2.0)
        );
        assert_eq!(parse_scaled("45500\n", 0.001), Some(45.5));
        assert_eq!(parse_scaled("", 0.001), None);
    }
}
