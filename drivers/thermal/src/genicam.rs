//! A GenApi subset: enough of GenICam's device description to find, by
//! name and from the camera's own XML, the registers behind the features
//! hazardd uses (Width, Height, PixelFormat, AcquisitionStart/Stop,
//! IRFormat, IRFrameRate, object parameters). Pure: it maps names to
//! register accesses; the GVCP client performs them.
//!
//! Supported node types: Integer, IntReg, MaskedIntReg, Float, FloatReg,
//! Enumeration (with EnumEntry), Command, Boolean, StringReg, and
//! `pValue` chains between them (also through Integer/Float nodes with a
//! constant `Value`). Not supported (reported by name): SwissKnife,
//! IntSwissKnife, Converter, IntConverter, `pAddress`/`pIndex` registers,
//! selectors. We judged cameleon-genapi 0.1.14 (MPL-2.0), a complete
//! interpreter: its register I/O goes through its own device and cache
//! traits, which would have to wrap our async GVCP client, and hazardd needs
//! only a dozen direct registers, so this ~300-line subset is simpler to
//! audit and to test.

use std::collections::HashMap;

/// Why a feature could not be resolved.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum GenApiError {
    /// The XML did not parse.
    #[error("GenICam XML: {0}")]
    Xml(String),
    /// No node of that name.
    #[error("feature `{0}` is not in the camera's XML")]
    Missing(String),
    /// The node exists but uses something outside the subset.
    #[error("feature `{name}`: node type `{kind}` is not supported by hazardd's GenApi subset")]
    Unsupported {
        /// The feature.
        name: String,
        /// Its node type.
        kind: String,
    },
    /// A node lacks a field it needs.
    #[error("feature `{name}`: {what}")]
    Malformed {
        /// The feature.
        name: String,
        /// What is wrong.
        what: String,
    },
    /// Enumeration entry not found.
    #[error("feature `{name}` has no entry `{entry}` (entries: {entries:?})")]
    NoEntry {
        /// The feature.
        name: String,
        /// Requested entry.
        entry: String,
        /// What exists.
        entries: Vec<String>,
    },
}

/// The longest register [`GenApi`] accepts from a camera's XML.
pub const MAX_REGISTER_LEN: u32 = 64 << 10;

/// How to reach a value in device memory.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct RegAccess {
    /// Address.
    pub addr: u64,
    /// Length in bytes.
    pub len: u32,
    /// Byte order.
    pub big_endian: bool,
    /// Signed integer.
    pub signed: bool,
    /// Bit field (shift from bit 0 = LSB of the value, width) for MaskedIntReg.
    pub mask: Option<(u32, u32)>,
    /// IEEE float register.
    pub float: bool,
}

impl RegAccess {
    /// Decodes a raw register value read as `len` bytes.
    pub fn decode_int(&self, bytes: &[u8]) -> i64 {
        let mut v: u64 = 0;
        let n = bytes.len().min(8);
        if self.big_endian {
            for b in &bytes[..n] {
                v = (v << 8) | *b as u64;
            }
        } else {
            for b in bytes[..n].iter().rev() {
                v = (v << 8) | *b as u64;
            }
        }
        let bits = (n * 8) as u32;
        if let Some((shift, width)) = self.mask {
            v = (v >> shift) & mask_bits(width);
            if self.signed && width < 64 && v >> (width - 1) & 1 == 1 {
                return (v | !mask_bits(width)) as i64;
            }
            return v as i64;
        }
        if self.signed && bits < 64 && bits > 0 && v >> (bits - 1) & 1 == 1 {
            return (v | !mask_bits(bits)) as i64;
        }
        v as i64
    }

    /// Encodes `value` into `len` bytes; for a bit field, `old` is the
    /// register's current content (read-modify-write).
    pub fn encode_int(&self, value: i64, old: &[u8]) -> Vec<u8> {
        let n = self.len as usize;
        let mut v = value as u64;
        if let Some((shift, width)) = self.mask {
            let mut raw = RegAccess {
                mask: None,
                signed: false,
                ..*self
            }
            .decode_int(old) as u64;
            raw &= !(mask_bits(width) << shift);
            raw |= (v & mask_bits(width)) << shift;
            v = raw;
        }
        let mut out = vec![0u8; n];
        for i in 0..n.min(8) {
            let byte = (v >> (8 * i)) as u8;
            if self.big_endian {
                out[n - 1 - i] = byte;
            } else {
                out[i] = byte;
            }
        }
        out
    }

    /// Decodes a float register (4 or 8 bytes).
    pub fn decode_float(&self, bytes: &[u8]) -> f64 {
        let mut b = bytes.to_vec();
        if self.big_endian {
            b.reverse();
        }
        match b.len() {
            4 => f32::from_le_bytes([b[0], b[1], b[2], b[3]]) as f64,
            8 => f64::from_le_bytes([b[0], b[1], b[2], b[3], b[4], b[5], b[6], b[7]]),
            _ => f64::NAN,
        }
    }

    /// Encodes a float register.
    pub fn encode_float(&self, value: f64) -> Vec<u8> {
        let mut b = if self.len == 8 {
            value.to_le_bytes().to_vec()
        } else {
            (value as f32).to_le_bytes().to_vec()
        };
        if self.big_endian {
            b.reverse();
        }
        b
    }
}

fn mask_bits(width: u32) -> u64 {
    if width >= 64 {
        u64::MAX
    } else {
        (1u64 << width) - 1
    }
}

/// What a feature resolves to.
#[derive(Debug, Clone, PartialEq)]
pub enum Feature {
    /// An integer in a register.
    Int(RegAccess),
    /// A float in a register (FloatReg, or an integer register scaled 1:1).
    Float(RegAccess),
    /// A constant (Integer/Float with `Value`).
    Const(f64),
    /// An enumeration: its register and its entries.
    Enum(RegAccess, Vec<(String, i64)>),
    /// A command: write `value` to the register.
    Command(RegAccess, i64),
    /// A boolean: register, on and off values.
    Bool(RegAccess, i64, i64),
    /// A string register.
    Str(RegAccess),
}

#[derive(Debug, Clone)]
struct Node {
    kind: String,
    fields: HashMap<String, String>,
    entries: Vec<(String, i64)>,
}

/// The parsed description.
#[derive(Debug, Clone)]
pub struct GenApi {
    nodes: HashMap<String, Node>,
}

fn parse_int(s: &str) -> Option<i64> {
    let s = s.trim();
    if let Some(h) = s.strip_prefix("0x").or_else(|| s.strip_prefix("0X")) {
        i64::from_str_radix(h, 16).ok()
    } else {
        s.parse().ok()
    }
}

impl GenApi {
    /// Parses GenICam XML.
    pub fn parse(xml: &str) -> Result<GenApi, GenApiError> {
        let doc = roxmltree::Document::parse(xml).map_err(|e| GenApiError::Xml(e.to_string()))?;
        let mut nodes = HashMap::new();
        for n in doc.descendants().filter(|n| n.is_element()) {
            let Some(name) = n.attribute("Name") else {
                continue;
            };
            let kind = n.tag_name().name().to_string();
            if kind == "EnumEntry" || kind == "pVariable" {
                continue;
            }
            let mut fields = HashMap::new();
            let mut entries = Vec::new();
            for c in n.children().filter(|c| c.is_element()) {
                let tag = c.tag_name().name();
                if tag == "EnumEntry" {
                    let v = c
                        .children()
                        .find(|x| x.tag_name().name() == "Value")
                        .and_then(|x| x.text())
                        .and_then(parse_int);
                    if let (Some(en), Some(v)) = (c.attribute("Name"), v) {
                        entries.push((en.to_string(), v));
                    }
                } else if let Some(t) = c.text() {
                    fields.insert(tag.to_string(), t.trim().to_string());
                }
            }
            nodes.insert(
                name.to_string(),
                Node {
                    kind,
                    fields,
                    entries,
                },
            );
        }
        Ok(GenApi { nodes })
    }

    /// Whether the XML has a node of this name.
    pub fn has(&self, name: &str) -> bool {
        self.nodes.contains_key(name)
    }

    fn node(&self, name: &str) -> Result<&Node, GenApiError> {
        self.nodes
            .get(name)
            .ok_or_else(|| GenApiError::Missing(name.to_string()))
    }

    fn field<'a>(&self, name: &str, n: &'a Node, f: &str) -> Result<&'a str, GenApiError> {
        n.fields
            .get(f)
            .map(String::as_str)
            .ok_or_else(|| GenApiError::Malformed {
                name: name.into(),
                what: format!("no <{f}>"),
            })
    }

    fn register(&self, name: &str) -> Result<RegAccess, GenApiError> {
        let n = self.node(name)?;
        let unsupported = || GenApiError::Unsupported {
            name: name.into(),
            kind: n.kind.clone(),
        };
        if n.fields.contains_key("pAddress") || n.fields.contains_key("pIndex") {
            return Err(GenApiError::Unsupported {
                name: name.into(),
                kind: format!("{} with pAddress/pIndex", n.kind),
            });
        }
        let int = |f: &str| -> Result<i64, GenApiError> {
            parse_int(self.field(name, n, f)?).ok_or_else(|| GenApiError::Malformed {
                name: name.into(),
                what: format!("<{f}> is not a number"),
            })
        };
        let big_endian = n
            .fields
            .get("Endianess")
            .is_none_or(|e| e != "LittleEndian");
        let signed = n.fields.get("Sign").is_some_and(|s| s == "Signed");
        // A length from the camera's XML sizes reads and writes: numbers
        // (at most 8 bytes) and strings (a few hundred) are far below 64 KB.
        let len = u32::try_from(int("Length")?)
            .ok()
            .filter(|l| (1..=MAX_REGISTER_LEN).contains(l))
            .ok_or_else(|| GenApiError::Malformed {
                name: name.into(),
                what: format!("<Length> is not within 1..={MAX_REGISTER_LEN}"),
            })?;
        let mut r = RegAccess {
            addr: int("Address")? as u64,
            len,
            big_endian,
            signed,
            mask: None,
            float: false,
        };
        match n.kind.as_str() {
            "IntReg" | "StringReg" => {}
            "FloatReg" => r.float = true,
            "MaskedIntReg" => {
                let bits = len * 8;
                let (lsb, msb) = match (
                    n.fields.get("LSB"),
                    n.fields.get("MSB"),
                    n.fields.get("Bit"),
                ) {
                    (_, _, Some(b)) => {
                        let b = parse_int(b).unwrap_or(0) as u32;
                        (b, b)
                    }
                    (Some(l), Some(m), _) => (
                        parse_int(l).unwrap_or(0) as u32,
                        parse_int(m).unwrap_or(0) as u32,
                    ),
                    _ => {
                        return Err(GenApiError::Malformed {
                            name: name.into(),
                            what: "no LSB/MSB or Bit".into(),
                        });
                    }
                };
                // Big-endian registers number bits from the MSB (bit 0 is
                // the most significant), little-endian ones from the LSB.
                r.mask = Some(if big_endian {
                    (bits - 1 - lsb, lsb.abs_diff(msb) + 1)
                } else {
                    (lsb, msb.abs_diff(lsb) + 1)
                });
            }
            _ => return Err(unsupported()),
        }
        Ok(r)
    }

    /// Follows `pValue` to the register (or constant) behind a value node.
    fn value_target(&self, name: &str, depth: u32) -> Result<Feature, GenApiError> {
        if depth > 8 {
            return Err(GenApiError::Malformed {
                name: name.into(),
                what: "pValue chain too deep".into(),
            });
        }
        let n = self.node(name)?;
        match n.kind.as_str() {
            "IntReg" | "MaskedIntReg" => Ok(Feature::Int(self.register(name)?)),
            "FloatReg" => Ok(Feature::Float(self.register(name)?)),
            "StringReg" => Ok(Feature::Str(self.register(name)?)),
            "Integer" | "Float" => match (n.fields.get("pValue"), n.fields.get("Value")) {
                (Some(p), _) => {
                    let t = self.value_target(p, depth + 1)?;
                    Ok(match (n.kind.as_str(), t) {
                        ("Float", Feature::Int(r)) => {
                            Feature::Float(RegAccess { float: false, ..r })
                        }
                        (_, t) => t,
                    })
                }
                (None, Some(v)) => v
                    .parse::<f64>()
                    .ok()
                    .or_else(|| parse_int(v).map(|i| i as f64))
                    .map(Feature::Const)
                    .ok_or_else(|| GenApiError::Malformed {
                        name: name.into(),
                        what: "bad <Value>".into(),
                    }),
                _ => Err(GenApiError::Malformed {
                    name: name.into(),
                    what: "no pValue or Value".into(),
                }),
            },
            other => Err(GenApiError::Unsupported {
                name: name.into(),
                kind: other.into(),
            }),
        }
    }

    /// Resolves a feature by name.
    pub fn feature(&self, name: &str) -> Result<Feature, GenApiError> {
        let n = self.node(name)?;
        let target = |n: &Node| -> Result<RegAccess, GenApiError> {
            let p = self.field(name, n, "pValue")?;
            match self.value_target(p, 0)? {
                Feature::Int(r) | Feature::Float(r) => Ok(r),
                _ => Err(GenApiError::Malformed {
                    name: name.into(),
                    what: "pValue is not a register".into(),
                }),
            }
        };
        match n.kind.as_str() {
            "Enumeration" => Ok(Feature::Enum(target(n)?, n.entries.clone())),
            "Command" => {
                let v = n
                    .fields
                    .get("CommandValue")
                    .and_then(|v| parse_int(v))
                    .unwrap_or(1);
                Ok(Feature::Command(target(n)?, v))
            }
            "Boolean" => {
                let on = n
                    .fields
                    .get("OnValue")
                    .and_then(|v| parse_int(v))
                    .unwrap_or(1);
                let off = n
                    .fields
                    .get("OffValue")
                    .and_then(|v| parse_int(v))
                    .unwrap_or(0);
                Ok(Feature::Bool(target(n)?, on, off))
            }
            _ => self.value_target(name, 0),
        }
    }

    /// The value of an enumeration entry.
    pub fn enum_entry(&self, name: &str, entry: &str) -> Result<(RegAccess, i64), GenApiError> {
        match self.feature(name)? {
            Feature::Enum(r, entries) => entries
                .iter()
                .find(|(e, _)| e == entry)
                .map(|(_, v)| (r, *v))
                .ok_or_else(|| GenApiError::NoEntry {
                    name: name.into(),
                    entry: entry.into(),
                    entries: entries.iter().map(|e| e.0.clone()).collect(),
                }),
            _ => Err(GenApiError::Malformed {
                name: name.into(),
                what: "is not an Enumeration".into(),
            }),
        }
    }
}

/// The largest unzipped GenICam XML accepted: real ones are a few MB at
/// most, and a camera's archive must not unpack into all of memory.
pub const MAX_XML_LEN: u64 = 64 << 20;

/// Extracts the first `.xml` of a zip archive (FLIR cameras zip theirs),
/// up to [`MAX_XML_LEN`] bytes.
pub fn unzip_xml(bytes: &[u8]) -> Result<String, GenApiError> {
    unzip_xml_within(bytes, MAX_XML_LEN)
}

fn unzip_xml_within(bytes: &[u8], limit: u64) -> Result<String, GenApiError> {
    let zip_err = |e: &dyn std::fmt::Display| GenApiError::Xml(format!("zip: {e}"));
    let mut z = zip::ZipArchive::new(std::io::Cursor::new(bytes)).map_err(|e| zip_err(&e))?;
    for i in 0..z.len() {
        let f = z.by_index(i).map_err(|e| zip_err(&e))?;
        if f.name().to_ascii_lowercase().ends_with(".xml") {
            let mut s = String::new();
            std::io::Read::read_to_string(&mut std::io::Read::take(f, limit + 1), &mut s)
                .map_err(|e| zip_err(&e))?;
            if s.len() as u64 > limit {
                return Err(GenApiError::Xml(format!(
                    "zip: the XML unpacks to more than {limit} bytes"
                )));
            }
            return Ok(s);
        }
    }
    Err(GenApiError::Xml("zip archive holds no .xml".into()))
}

#[cfg(test)]
mod tests {
    use super::*;

    const XML: &str = r#"<?xml version="1.0"?>
<RegisterDescription xmlns="http://www.genicam.org/GenApi/Version_1_0">
  <Integer Name="Width"><pValue>WidthReg</pValue></Integer>
  <IntReg Name="WidthReg"><Address>0x100</Address><Length>4</Length><Endianess>BigEndian</Endianess><pPort>Device</pPort></IntReg>
  <Enumeration Name="IRFormat">
    <EnumEntry Name="Radiometric"><Value>0</Value></EnumEntry>
    <EnumEntry Name="TemperatureLinear100mK"><Value>1</Value></EnumEntry>
    <EnumEntry Name="TemperatureLinear10mK"><Value>2</Value></EnumEntry>
    <pValue>IRFormatReg</pValue>
  </Enumeration>
  <MaskedIntReg Name="IRFormatReg"><Address>0x8000</Address><Length>4</Length><LSB>31</LSB><MSB>28</MSB><Endianess>BigEndian</Endianess></MaskedIntReg>
  <Float Name="ObjectEmissivity"><pValue>EmissivityReg</pValue></Float>
  <FloatReg Name="EmissivityReg"><Address>0x8004</Address><Length>4</Length><Endianess>LittleEndian</Endianess></FloatReg>
  <Command Name="AcquisitionStart"><pValue>AcqReg</pValue><CommandValue>1</CommandValue></Command>
  <IntReg Name="AcqReg"><Address>0x124</Address><Length>4</Length></IntReg>
  <IntSwissKnife Name="PayloadSize"><Formula>1</Formula></IntSwissKnife>
  <Integer Name="Fixed"><Value>483</Value></Integer>
</RegisterDescription>"#;

    #[test]
    fn features_resolve_from_the_xml() {
        let g = GenApi::parse(XML).unwrap();
        let Feature::Int(w) = g.feature("Width").unwrap() else {
            panic!()
        };
        assert_eq!((w.addr, w.len, w.big_endian), (0x100, 4, true));
        assert_eq!(w.decode_int(&[0, 0, 2, 0x80]), 640);
        assert_eq!(w.encode_int(480, &[]), vec![0, 0, 1, 0xE0]);
        let (r, v) = g.enum_entry("IRFormat", "TemperatureLinear10mK").unwrap();
        assert_eq!((r.addr, v), (0x8000, 2));
        // Big-endian bits 28..=31 (from the MSB) are the low nibble.
        assert_eq!(r.mask, Some((0, 4)));
        assert_eq!(
            r.encode_int(2, &[0xAB, 0xCD, 0xEF, 0x10]),
            vec![0xAB, 0xCD, 0xEF, 0x12]
        );
        assert_eq!(r.decode_int(&[0xAB, 0xCD, 0xEF, 0x12]), 2);
        let Feature::Float(e) = g.feature("ObjectEmissivity").unwrap() else {
            panic!()
        };
        assert!(e.float && !e.big_endian);
        assert!((e.decode_float(&e.encode_float(0.95)) - 0.95).abs() < 1e-6);
        assert!(
            matches!(g.feature("AcquisitionStart").unwrap(), Feature::Command(r, 1) if r.addr == 0x124)
        );
        assert_eq!(g.feature("Fixed").unwrap(), Feature::Const(483.0));
        assert!(matches!(
            g.feature("PayloadSize"),
            Err(GenApiError::Unsupported { .. })
        ));
        assert!(matches!(g.feature("Nope"), Err(GenApiError::Missing(_))));
        assert!(matches!(
            g.enum_entry("IRFormat", "Celsius"),
            Err(GenApiError::NoEntry { .. })
        ));
        assert!(GenApi::parse("<not xml").is_err());
    }

    #[test]
    fn zipped_xml() {
        use std::io::Write;
        let mut buf = std::io::Cursor::new(Vec::new());
        {
            let mut z = zip::ZipWriter::new(&mut buf);
            z.start_file("FLIR_A655sc.xml", zip::write::SimpleFileOptions::default())
                .unwrap();
            z.write_all(XML.as_bytes()).unwrap();
            z.finish().unwrap();
        }
        let xml = unzip_xml(buf.get_ref()).unwrap();
        assert!(GenApi::parse(&xml).unwrap().has("IRFormat"));
        assert!(unzip_xml(b"not a zip").is_err());
        // An archive that unpacks past the limit is refused, not read whole.
        let limit = XML.len() as u64;
        assert!(unzip_xml_within(buf.get_ref(), limit).is_ok());
        assert!(matches!(
            unzip_xml_within(buf.get_ref(), limit - 1),
            Err(GenApiError::Xml(m)) if m.contains("more than")
        ));
    }

    /// A register length from the XML sizes reads and writes: zero,
    /// negative, or past [`MAX_REGISTER_LEN`] is a malformed description.
    #[test]
    fn register_lengths_out_of_range_are_malformed() {
        for len in ["0", "-4", "0x10001", "0x100000000", "4294967300"] {
            let xml = XML.replace(
                "<Address>0x100</Address><Length>4</Length>",
                &format!("<Address>0x100</Address><Length>{len}</Length>"),
            );
            let r = GenApi::parse(&xml).and_then(|g| g.feature("Width"));
            assert!(
                matches!(&r, Err(GenApiError::Malformed { what, .. }) if what.contains("Length")),
                "{len}: {r:?}"
            );
        }
        let xml = XML.replace(
            "<Length>4</Length><Endianess>BigEndian</Endianess><pPort>",
            "<Length>65536</Length><Endianess>BigEndian</Endianess><pPort>",
        );
        assert!(GenApi::parse(&xml).unwrap().feature("Width").is_ok());
    }
}
