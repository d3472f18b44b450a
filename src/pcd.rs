//! PCL's PCD point-cloud files: read ASCII and binary (fields of any type,
//! COUNT 1), write binary. Used by `hazardd decode --format pcd`, by
//! `hazardd hotspots`, and to compare with reference clouds.
//!
//! `binary_compressed` (LZF) is not supported and is reported as such.

use std::io::Write;

/// One field's storage type.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FieldType {
    /// Signed integer of this many bytes.
    I(u8),
    /// Unsigned integer of this many bytes.
    U(u8),
    /// IEEE float of 4 or 8 bytes.
    F(u8),
}

impl FieldType {
    fn size(self) -> usize {
        match self {
            FieldType::I(s) | FieldType::U(s) | FieldType::F(s) => s as usize,
        }
    }
}

/// A cloud held column-wise as f64 (exact for every PCD type up to 32-bit
/// integers, which is all PCL writes in practice).
#[derive(Debug, Clone, PartialEq)]
pub struct PointCloud {
    /// Field names in file order.
    pub fields: Vec<String>,
    /// One column per field.
    pub columns: Vec<Vec<f64>>,
}

/// Why a PCD file could not be read.
#[derive(Debug, thiserror::Error)]
pub enum PcdError {
    /// A header line is missing or malformed.
    #[error("PCD header: {0}")]
    Header(String),
    /// The data section is shorter than the header says.
    #[error("PCD data: {0}")]
    Data(String),
}

impl PointCloud {
    /// Number of points.
    pub fn len(&self) -> usize {
        self.columns.first().map_or(0, Vec::len)
    }

    /// Whether the cloud has no points.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// The column of a field.
    pub fn field(&self, name: &str) -> Option<&[f64]> {
        let i = self.fields.iter().position(|f| f == name)?;
        Some(&self.columns[i])
    }

    /// Parses a PCD file's bytes.
    pub fn parse(bytes: &[u8]) -> Result<PointCloud, PcdError> {
        let mut pos = 0;
        let mut fields: Vec<String> = Vec::new();
        let mut sizes: Vec<usize> = Vec::new();
        let mut types: Vec<char> = Vec::new();
        let mut counts: Vec<usize> = Vec::new();
        let mut points: Option<usize> = None;
        let mut width = 0usize;
        let mut height = 1usize;
        let data_kind = loop {
            let end = bytes[pos..]
                .iter()
                .position(|&b| b == b'\n')
                .ok_or_else(|| PcdError::Header("no DATA line".into()))?;
            let line = std::str::from_utf8(&bytes[pos..pos + end])
                .map_err(|_| PcdError::Header("not UTF-8".into()))?
                .trim();
            pos += end + 1;
            if line.starts_with('#') || line.is_empty() {
                continue;
            }
            let mut it = line.split_whitespace();
            let key = it.next().unwrap_or_default().to_ascii_uppercase();
            let rest: Vec<&str> = it.collect();
            let nums = |what: &str| -> Result<Vec<usize>, PcdError> {
                rest.iter()
                    .map(|s| {
                        s.parse()
                            .map_err(|_| PcdError::Header(format!("bad {what} `{s}`")))
                    })
                    .collect()
            };
            match key.as_str() {
                "FIELDS" => fields = rest.iter().map(|s| s.to_string()).collect(),
                "SIZE" => sizes = nums("SIZE")?,
                "TYPE" => {
                    types = rest
                        .iter()
                        .map(|s| s.chars().next().unwrap_or('?'))
                        .collect()
                }
                "COUNT" => counts = nums("COUNT")?,
                "WIDTH" => width = nums("WIDTH")?.first().copied().unwrap_or(0),
                "HEIGHT" => height = nums("HEIGHT")?.first().copied().unwrap_or(1),
                "POINTS" => points = nums("POINTS")?.first().copied(),
                "DATA" => {
                    break rest
                        .first()
                        .map(|s| s.to_ascii_lowercase())
                        .unwrap_or_default();
                }
                _ => {}
            }
        };
        let n = match points {
            Some(n) => n,
            None => width.checked_mul(height).ok_or_else(|| {
                PcdError::Header(format!("WIDTH {width} × HEIGHT {height} overflows"))
            })?,
        };
        if fields.is_empty() || sizes.len() != fields.len() || types.len() != fields.len() {
            return Err(PcdError::Header(
                "FIELDS, SIZE and TYPE differ in length".into(),
            ));
        }
        if counts.is_empty() {
            counts = vec![1; fields.len()];
        }
        if counts.iter().any(|&c| c != 1) {
            return Err(PcdError::Header("only COUNT 1 fields are supported".into()));
        }
        let ftypes: Vec<FieldType> = types
            .iter()
            .zip(&sizes)
            .map(|(t, &s)| match (t, s) {
                // The sizes matched fit a u8.
                ('I', 1 | 2 | 4 | 8) => Ok(FieldType::I(s as u8)),
                ('U', 1 | 2 | 4 | 8) => Ok(FieldType::U(s as u8)),
                ('F', 4 | 8) => Ok(FieldType::F(s as u8)),
                _ => Err(PcdError::Header(format!("unsupported TYPE {t} SIZE {s}"))),
            })
            .collect::<Result<_, _>>()?;
        // A point takes at least a byte of the file: the header's count
        // alone must not size an allocation (POINTS 10^15 would abort).
        let room = n.min(bytes.len() - pos);
        let mut columns: Vec<Vec<f64>> = vec![Vec::with_capacity(room); fields.len()];
        match data_kind.as_str() {
            "ascii" => {
                let text = std::str::from_utf8(&bytes[pos..])
                    .map_err(|_| PcdError::Data("ASCII data is not UTF-8".into()))?;
                for (row, line) in text
                    .lines()
                    .filter(|l| !l.trim().is_empty())
                    .take(n)
                    .enumerate()
                {
                    let vals: Vec<&str> = line.split_whitespace().collect();
                    if vals.len() < fields.len() {
                        return Err(PcdError::Data(format!(
                            "row {row} has {} values",
                            vals.len()
                        )));
                    }
                    for (col, v) in columns.iter_mut().zip(vals) {
                        let x: f64 = if v.eq_ignore_ascii_case("nan") {
                            f64::NAN
                        } else {
                            v.parse()
                                .map_err(|_| PcdError::Data(format!("row {row}: `{v}`")))?
                        };
                        col.push(x);
                    }
                }
                if columns[0].len() != n {
                    return Err(PcdError::Data(format!("{} of {n} rows", columns[0].len())));
                }
            }
            "binary" => {
                let stride: usize = ftypes.iter().map(|t| t.size()).sum();
                let data = &bytes[pos..];
                if stride.checked_mul(n).is_none_or(|need| data.len() < need) {
                    return Err(PcdError::Data(format!(
                        "{} bytes for {n} points of {stride} bytes",
                        data.len()
                    )));
                }
                for row in data.chunks_exact(stride).take(n) {
                    let mut off = 0;
                    for (col, t) in columns.iter_mut().zip(&ftypes) {
                        let b = &row[off..off + t.size()];
                        off += t.size();
                        col.push(read_le(*t, b));
                    }
                }
            }
            other => {
                return Err(PcdError::Header(format!(
                    "DATA {other} is not supported (ascii or binary)"
                )));
            }
        }
        Ok(PointCloud { fields, columns })
    }
}

fn read_le(t: FieldType, b: &[u8]) -> f64 {
    let mut a = [0u8; 8];
    a[..b.len()].copy_from_slice(b);
    match t {
        FieldType::F(4) => f32::from_le_bytes([a[0], a[1], a[2], a[3]]) as f64,
        FieldType::F(_) => f64::from_le_bytes(a),
        FieldType::U(_) => u64::from_le_bytes(a) as f64,
        FieldType::I(s) => {
            let shift = 64 - 8 * s as u32;
            ((i64::from_le_bytes(a) << shift) >> shift) as f64
        }
    }
}

/// A binary PCD writer for fixed layouts (f32 and small unsigned fields).
pub struct PcdWriter<'a> {
    /// (name, type) in order.
    pub fields: &'a [(&'a str, FieldType)],
}

impl PcdWriter<'_> {
    /// Writes the header for `n` points (unorganized).
    pub fn header(&self, n: usize, out: &mut impl Write) -> std::io::Result<()> {
        let names: Vec<&str> = self.fields.iter().map(|f| f.0).collect();
        let sizes: Vec<String> = self.fields.iter().map(|f| f.1.size().to_string()).collect();
        let types: Vec<&str> = self
            .fields
            .iter()
            .map(|f| match f.1 {
                FieldType::I(_) => "I",
                FieldType::U(_) => "U",
                FieldType::F(_) => "F",
            })
            .collect();
        let ones = vec!["1"; self.fields.len()];
        write!(
            out,
            "# .PCD v0.7 - Point Cloud Data file format\nVERSION 0.7\nFIELDS {}\nSIZE {}\nTYPE {}\nCOUNT {}\nWIDTH {n}\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS {n}\nDATA binary\n",
            names.join(" "),
            sizes.join(" "),
            types.join(" "),
            ones.join(" ")
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn ascii_and_binary_round_trip() {
        let ascii = b"VERSION 0.7\nFIELDS x y t\nSIZE 4 4 2\nTYPE F F I\nCOUNT 1 1 1\nWIDTH 2\nHEIGHT 1\nPOINTS 2\nDATA ascii\n1.5 2 -3\n4 5 6\n";
        let c = PointCloud::parse(ascii).unwrap();
        assert_eq!(c.field("t").unwrap(), &[-3.0, 6.0]);
        let w = PcdWriter {
            fields: &[
                ("x", FieldType::F(4)),
                ("y", FieldType::F(4)),
                ("t", FieldType::I(2)),
            ],
        };
        let mut out = Vec::new();
        w.header(2, &mut out).unwrap();
        for (x, y, t) in [(1.5f32, 2f32, -3i16), (4.0, 5.0, 6)] {
            out.extend(x.to_le_bytes());
            out.extend(y.to_le_bytes());
            out.extend(t.to_le_bytes());
        }
        assert_eq!(PointCloud::parse(&out).unwrap(), c);
        assert!(PointCloud::parse(&out[..out.len() - 1]).is_err());
        assert!(PointCloud::parse(b"garbage").is_err());
    }

    /// Headers whose counts are absurd are errors, not an allocation that
    /// aborts the process or an overflow that panics.
    #[test]
    fn absurd_header_counts_are_errors() {
        for (header, data) in [
            ("POINTS 1000000000000000\nDATA ascii", &b"1\n"[..]),
            ("POINTS 1000000000000000\nDATA binary", b"1234"),
            ("POINTS 4611686018427387904\nDATA binary", b"1234"),
            (
                "WIDTH 100000000000\nHEIGHT 1000000000000\nDATA binary",
                b"1234",
            ),
            ("POINTS 18446744073709551615\nDATA binary", b"1234"),
        ] {
            let mut file = format!("FIELDS x\nSIZE 4\nTYPE F\n{header}\n").into_bytes();
            file.extend_from_slice(data);
            assert!(PointCloud::parse(&file).is_err(), "{header}");
        }
        // SIZE 260 is not SIZE 4 (it once wrapped to it), and the error
        // says 260.
        let file = b"FIELDS x\nSIZE 260\nTYPE F\nPOINTS 1\nDATA binary\n1234";
        let err = PointCloud::parse(file).unwrap_err().to_string();
        assert!(err.contains("unsupported TYPE F SIZE 260"), "{err}");
    }

    /// A count as a header might give it: small, at a boundary, or huge.
    fn count() -> impl Strategy<Value = String> {
        prop_oneof![
            6 => (0u64..8).prop_map(|v| v.to_string()),
            2 => prop::sample::select(vec![
                "4294967296",
                "4611686018427387904",
                "18446744073709551615",
                "-1",
                "x",
            ])
            .prop_map(str::to_string),
            2 => any::<u64>().prop_map(|v| v.to_string()),
        ]
    }

    proptest! {
        /// Headers with PCD's keys, fields of any type and size, any
        /// counts (or none), then data as text or as bytes: an error or a
        /// cloud with a value per point in every field, never a panic or
        /// an abort.
        #[test]
        fn arbitrary_headers_and_data_never_panic(
            fields in prop::collection::vec(
                prop_oneof![
                    9 => (prop::sample::select(vec!["F", "I", "U"]),
                          prop::sample::select(vec!["1", "2", "4", "8"])),
                    1 => (prop::sample::select(vec!["F", "X"]),
                          prop::sample::select(vec!["3", "260", "0"])),
                ],
                1..4,
            ),
            drop_type in prop::bool::weighted(0.1),
            counts in prop::collection::vec(prop::option::of(count()), 3),
            kind in prop::sample::select(vec!["ascii", "binary", "binary_compressed", ""]),
            text in "([0-9.eE+-]{1,6}[ \n]){0,40}",
            bytes in prop::collection::vec(any::<u8>(), 0..300),
        ) {
            let names: Vec<String> = (0..fields.len()).map(|i| format!("f{i}")).collect();
            let mut file = format!("# .PCD v0.7\nVERSION 0.7\nFIELDS {}\n", names.join(" "));
            let sizes: Vec<&str> = fields.iter().map(|f| f.1).collect();
            file += &format!("SIZE {}\n", sizes.join(" "));
            if !drop_type {
                let types: Vec<&str> = fields.iter().map(|f| f.0).collect();
                file += &format!("TYPE {}\n", types.join(" "));
            }
            for (key, value) in ["WIDTH", "HEIGHT", "POINTS"].iter().zip(&counts) {
                if let Some(v) = value {
                    file += &format!("{key} {v}\n");
                }
            }
            file += &format!("DATA {kind}\n");
            let mut data = file.into_bytes();
            if kind == "ascii" {
                data.extend_from_slice(text.as_bytes());
            } else {
                data.extend_from_slice(&bytes);
            }
            if let Ok(cloud) = PointCloud::parse(&data) {
                let n = cloud.len();
                for f in &cloud.fields {
                    prop_assert_eq!(cloud.field(f).map(<[f64]>::len), Some(n));
                }
            }
        }
    }
}
