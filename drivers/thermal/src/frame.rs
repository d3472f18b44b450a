//! Radiometric frames: a temperature in kelvin per pixel, with the camera's
//! identity and device and host timestamps; 16-bit PGM / PNG in
//! centi-kelvin (the format of `../shared/data/real/thermal/`).

use std::path::Path;

/// How raw 16-bit pixel values map to temperature.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum PixelUnit {
    /// v × 0.01 K (FLIR TemperatureLinear10mK, Lepton TLinear high resolution).
    CentiKelvin,
    /// v × 0.1 K (FLIR TemperatureLinear100mK).
    DeciKelvin,
    /// Not radiometric (e.g. Boson Y16 counts): values are not temperatures,
    /// and flashover logic must never trust them.
    RawCounts,
}

impl PixelUnit {
    /// Kelvin per count (1 for raw counts, which are kept as they are).
    pub fn scale(self) -> f32 {
        match self {
            PixelUnit::CentiKelvin => 0.01,
            PixelUnit::DeciKelvin => 0.1,
            PixelUnit::RawCounts => 1.0,
        }
    }
}

/// One thermal image.
#[derive(Debug, Clone, PartialEq)]
pub struct ThermalFrame {
    /// Pixels per row.
    pub width: u32,
    /// Rows.
    pub height: u32,
    /// Kelvin per pixel, row-major (raw counts when not radiometric).
    pub kelvin: Vec<f32>,
    /// Whether `kelvin` holds temperatures.
    pub radiometric: bool,
    /// Device timestamp (camera ticks), if any.
    pub device_ts: u64,
    /// Host receive time, ns since the Unix epoch.
    pub host_ns: i64,
    /// Which camera.
    pub camera_id: String,
    /// Frame counter of the source.
    pub frame_id: u64,
}

/// Errors reading or writing frames.
#[derive(Debug, thiserror::Error)]
pub enum FrameError {
    /// I/O.
    #[error("{path}: {error}")]
    Io {
        /// File.
        path: String,
        /// Error (in the message, not a source: printed once).
        error: std::io::Error,
    },
    /// Not a 16-bit PGM / PNG.
    #[error("{path}: {what}")]
    Format {
        /// File.
        path: String,
        /// What is wrong.
        what: String,
    },
}

impl ThermalFrame {
    /// From little-endian 16-bit pixels (the GigE Vision wire order). Dead
    /// pixels read 0 and stay 0 K; consumers treat 0 as "no value".
    pub fn from_le_u16(width: u32, height: u32, bytes: &[u8], unit: PixelUnit) -> ThermalFrame {
        let s = unit.scale();
        let n = (width * height) as usize;
        // Over pairs the compiler knows the size of, so the conversion
        // vectorises (a replay converts every recorded frame: with
        // `chunks_exact` it was 4 % of the replay).
        let kelvin = bytes
            .as_chunks::<2>()
            .0
            .iter()
            .take(n)
            .map(|b| u16::from_le_bytes(*b) as f32 * s)
            .collect();
        ThermalFrame {
            width,
            height,
            kelvin,
            radiometric: unit != PixelUnit::RawCounts,
            device_ts: 0,
            host_ns: 0,
            camera_id: String::new(),
            frame_id: 0,
        }
    }

    /// Temperature at (x, y) in °C, `None` outside or for a dead pixel.
    pub fn celsius(&self, x: u32, y: u32) -> Option<f32> {
        if x >= self.width || y >= self.height {
            return None;
        }
        let k = self.kelvin[(y * self.width + x) as usize];
        (k > 0.0).then_some(k - 273.15)
    }

    /// (min, max, mean) in °C over live pixels.
    pub fn stats_c(&self) -> Option<(f32, f32, f32)> {
        let mut n = 0usize;
        let (mut lo, mut hi, mut sum) = (f32::MAX, f32::MIN, 0f64);
        for &k in self.kelvin.iter().filter(|k| **k > 0.0) {
            lo = lo.min(k);
            hi = hi.max(k);
            sum += k as f64;
            n += 1;
        }
        (n > 0).then(|| (lo - 273.15, hi - 273.15, (sum / n as f64) as f32 - 273.15))
    }

    /// Centi-kelvin values, rounded and clamped to u16.
    pub fn centikelvin(&self) -> Vec<u16> {
        self.kelvin
            .iter()
            .map(|k| (k * 100.0).round().clamp(0.0, 65535.0) as u16)
            .collect()
    }

    /// From centi-kelvin values.
    pub fn from_centikelvin(width: u32, height: u32, ck: &[u16]) -> ThermalFrame {
        let s = PixelUnit::CentiKelvin.scale();
        let n = (width * height) as usize;
        // Straight from the values (a replay converts every recorded
        // frame), over a slice so that the conversion vectorises.
        let kelvin = ck[..n.min(ck.len())]
            .iter()
            .map(|&v| v as f32 * s)
            .collect();
        ThermalFrame {
            kelvin,
            ..ThermalFrame::from_le_u16(width, height, &[], PixelUnit::CentiKelvin)
        }
    }

    /// Reads a 16-bit PGM (P5, maxval > 255, big-endian) or a 16-bit
    /// grey PNG holding centi-kelvin.
    pub fn read(path: &Path) -> Result<ThermalFrame, FrameError> {
        let p = path.display().to_string();
        let bytes = std::fs::read(path).map_err(|error| FrameError::Io {
            path: p.clone(),
            error,
        })?;
        ThermalFrame::parse(&bytes, &p)
    }

    /// [`ThermalFrame::read`] on bytes in memory; `name` is for messages.
    pub fn parse(bytes: &[u8], name: &str) -> Result<ThermalFrame, FrameError> {
        let p = name.to_string();
        if bytes.starts_with(b"P5") {
            let (w, h, ck) =
                parse_pgm16(bytes).map_err(|what| FrameError::Format { path: p, what })?;
            return Ok(ThermalFrame::from_centikelvin(w, h, &ck));
        }
        if !bytes.starts_with(b"\x89PNG") {
            let what = match bytes.get(..2) {
                Some([b'P', d]) if d.is_ascii_digit() => format!(
                    "netpbm P{} is not read: 16-bit binary PGM (P5) or 16-bit grey PNG only",
                    *d as char
                ),
                _ => "neither a 16-bit PGM (P5) nor a 16-bit grey PNG".to_string(),
            };
            return Err(FrameError::Format { path: p, what });
        }
        let img =
            image::load_from_memory_with_format(bytes, image::ImageFormat::Png).map_err(|e| {
                FrameError::Format {
                    path: p.clone(),
                    what: e.to_string(),
                }
            })?;
        let g = match img {
            image::DynamicImage::ImageLuma16(g) => g,
            other => {
                return Err(FrameError::Format {
                    path: p,
                    what: format!("expected 16-bit grey, got {:?}", other.color()),
                });
            }
        };
        Ok(ThermalFrame::from_centikelvin(
            g.width(),
            g.height(),
            g.as_raw(),
        ))
    }

    /// Writes a 16-bit PGM in centi-kelvin.
    pub fn write_pgm(&self, path: &Path) -> Result<(), FrameError> {
        let mut out = format!("P5\n{} {}\n65535\n", self.width, self.height).into_bytes();
        for v in self.centikelvin() {
            out.extend_from_slice(&v.to_be_bytes());
        }
        std::fs::write(path, out).map_err(|error| FrameError::Io {
            path: path.display().to_string(),
            error,
        })
    }

    /// Writes a 16-bit grey PNG in centi-kelvin.
    pub fn write_png(&self, path: &Path) -> Result<(), FrameError> {
        let img = image::ImageBuffer::<image::Luma<u16>, Vec<u16>>::from_raw(
            self.width,
            self.height,
            self.centikelvin(),
        )
        .ok_or_else(|| FrameError::Format {
            path: path.display().to_string(),
            what: "size mismatch".into(),
        })?;
        img.save_with_format(path, image::ImageFormat::Png)
            .map_err(|e| FrameError::Format {
                path: path.display().to_string(),
                what: e.to_string(),
            })
    }
}

/// Parses a binary 16-bit PGM: (width, height, values).
pub fn parse_pgm16(b: &[u8]) -> Result<(u32, u32, Vec<u16>), String> {
    // Header: magic, width, height, maxval, separated by whitespace and
    // comments, then one whitespace byte before the raster.
    let mut fields = Vec::new();
    let mut i = 0;
    while fields.len() < 4 {
        while i < b.len() && b[i].is_ascii_whitespace() {
            i += 1;
        }
        if i < b.len() && b[i] == b'#' {
            while i < b.len() && b[i] != b'\n' {
                i += 1;
            }
            continue;
        }
        let start = i;
        while i < b.len() && !b[i].is_ascii_whitespace() {
            i += 1;
        }
        if start == i {
            return Err("truncated PGM header".into());
        }
        fields.push(String::from_utf8_lossy(&b[start..i]).to_string());
    }
    i += 1;
    if fields[0] != "P5" {
        return Err(format!("not a binary PGM ({})", fields[0]));
    }
    let num = |s: &str| {
        s.parse::<u32>()
            .map_err(|_| format!("bad number `{s}` in PGM header"))
    };
    let (w, h, max) = (num(&fields[1])?, num(&fields[2])?, num(&fields[3])?);
    if max < 256 {
        return Err(format!("maxval {max}: an 8-bit PGM holds no centi-kelvin"));
    }
    // The header's dimensions are the file's word: their product may
    // overflow, which is as short a raster as any.
    let end = (w as usize)
        .checked_mul(h as usize)
        .and_then(|n| n.checked_mul(2))
        .and_then(|len| len.checked_add(i));
    let raster = end
        .and_then(|e| b.get(i..e))
        .ok_or_else(|| format!("raster shorter than {w}×{h}×2 bytes"))?;
    Ok((
        w,
        h,
        raster
            .chunks_exact(2)
            .map(|c| u16::from_be_bytes([c[0], c[1]]))
            .collect(),
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pgm_and_png_round_trip_in_centikelvin() {
        let dir = tempfile::tempdir().unwrap();
        let ck: Vec<u16> = (0..12).map(|i| 27315 + i * 100).collect();
        let f = ThermalFrame::from_centikelvin(4, 3, &ck);
        assert!((f.celsius(1, 0).unwrap() - 1.0).abs() < 1e-3);
        f.write_pgm(&dir.path().join("a.pgm")).unwrap();
        f.write_png(&dir.path().join("a.png")).unwrap();
        for n in ["a.pgm", "a.png"] {
            let g = ThermalFrame::read(&dir.path().join(n)).unwrap();
            assert_eq!(g.centikelvin(), ck, "{n}");
        }
        let (lo, hi, _) = f.stats_c().unwrap();
        assert!((lo - 0.0).abs() < 1e-3 && (hi - 11.0).abs() < 1e-3);
        std::fs::write(dir.path().join("b.pgm"), b"P5\n4 3\n255\n").unwrap();
        assert!(ThermalFrame::read(&dir.path().join("b.pgm")).is_err());
        std::fs::write(dir.path().join("c.pgm"), b"P5\n# comment\n4 3\n65535\n\x00").unwrap();
        assert!(
            ThermalFrame::read(&dir.path().join("c.pgm")).is_err(),
            "short raster"
        );
        // Other files say what they are not, rather than PNG's complaint.
        for (name, bytes, says) in [
            (
                "d.pgm",
                &b"P2\n4 3\n65535\n1 2 3"[..],
                "netpbm P2 is not read",
            ),
            (
                "e.jpg",
                b"\xff\xd8\xff\xe0",
                "neither a 16-bit PGM (P5) nor",
            ),
            ("f", b"", "neither"),
        ] {
            std::fs::write(dir.path().join(name), bytes).unwrap();
            let err = ThermalFrame::read(&dir.path().join(name))
                .unwrap_err()
                .to_string();
            assert!(err.contains(says), "{name}: {err}");
        }
    }

    #[test]
    fn pgm_dimensions_whose_raster_size_overflows_are_an_error() {
        let header = format!("P5\n{} {}\n65535\n", u32::MAX, u32::MAX);
        let mut b = header.into_bytes();
        b.extend_from_slice(&[0; 8]);
        let err = parse_pgm16(&b).unwrap_err();
        assert!(err.contains("raster shorter"), "{err}");
    }

    #[test]
    fn units_and_dead_pixels() {
        let bytes = [0u8, 0, 0x2B, 0x0B]; // 0 (dead) and 2859 dK = 285.9 K
        let f = ThermalFrame::from_le_u16(2, 1, &bytes, PixelUnit::DeciKelvin);
        assert_eq!(f.celsius(0, 0), None);
        assert!((f.celsius(1, 0).unwrap() - 12.75).abs() < 1e-3);
        assert!(!ThermalFrame::from_le_u16(2, 1, &bytes, PixelUnit::RawCounts).radiometric);
    }
}
