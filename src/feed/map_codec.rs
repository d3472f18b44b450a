//! The map topic's layer encoding (docs/protocol.md): the cells as
//! little-endian f32 (NaN where unobserved), row 0 at the lowest y,
//! zlib-compressed, base64 (standard alphabet, padded). Unobserved and
//! uniform areas compress well; a JSON line stays text.
//!
//! Pure: no I/O. [`MapAssembler`] is the client's side.

use std::io::{Read, Write};

use base64::Engine;
use base64::engine::general_purpose::STANDARD;

use crate::pipeline::map::info::MapJson;
use crate::pipeline::map::stitch::{Stitched, StitchedLayer};

/// The `encoding` of every `map_layer` chunk.
pub const ENCODING: &str = "f32le+zlib+base64";

/// Cells per `map_layer` chunk at most: 1 MB of f32 before compression,
/// so that no line grows with the map.
pub const CHUNK_CELLS: usize = 1 << 18;

/// Why a chunk cannot be read.
#[derive(Debug, thiserror::Error)]
pub enum MapCodecError {
    /// Not `f32le+zlib+base64`.
    #[error("unknown map encoding {0:?} (this client reads {ENCODING})")]
    Encoding(String),
    /// Not base64.
    #[error("map data is not base64: {0}")]
    Base64(#[from] base64::DecodeError),
    /// Not zlib, or cut short.
    #[error("map data is not zlib: {0}")]
    Zlib(#[from] std::io::Error),
    /// More or fewer cells than the chunk says.
    #[error("map chunk holds {got} bytes, expected {expected}")]
    Size {
        /// Bytes after decompression (at most one more than expected).
        got: usize,
        /// Rows × width × 4.
        expected: usize,
    },
}

/// Encodes `cells`.
pub fn encode(cells: &[f32]) -> String {
    let mut z = flate2::write::ZlibEncoder::new(
        Vec::with_capacity(cells.len()),
        flate2::Compression::fast(),
    );
    for v in cells {
        // Writes into a Vec cannot fail.
        let _ = z.write_all(&v.to_le_bytes());
    }
    STANDARD.encode(z.finish().unwrap_or_default())
}

/// Decodes a chunk of `cells` cells; a chunk that inflates to more than
/// that is refused without inflating it all.
pub fn decode(encoding: &str, data: &str, cells: usize) -> Result<Vec<f32>, MapCodecError> {
    if encoding != ENCODING {
        return Err(MapCodecError::Encoding(encoding.to_string()));
    }
    let z = STANDARD.decode(data)?;
    let expected = cells * 4;
    let mut raw = Vec::with_capacity(expected);
    flate2::read::ZlibDecoder::new(z.as_slice())
        .take(expected as u64 + 1)
        .read_to_end(&mut raw)?;
    if raw.len() != expected {
        return Err(MapCodecError::Size {
            got: raw.len(),
            expected,
        });
    }
    Ok(raw
        .chunks_exact(4)
        .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
        .collect())
}

/// Puts a map back together from a `map_info` and its `map_layer` chunks
/// (what `hazardctl map` receives).
#[derive(Debug)]
pub struct MapAssembler {
    version: u64,
    st: Stitched,
    /// Rows received per layer.
    rows: Vec<usize>,
}

/// Why a chunk does not fit the map being assembled.
#[derive(Debug, thiserror::Error)]
pub enum AssembleError {
    /// Unreadable data.
    #[error(transparent)]
    Codec(#[from] MapCodecError),
    /// Another version, layer or grid than the `map_info`'s.
    #[error("map chunk does not fit: {0}")]
    Mismatch(String),
}

impl MapAssembler {
    /// An empty map of `info`'s grid and layers, version `version`.
    pub fn new(info: &MapJson, version: u64) -> MapAssembler {
        let n = info.width * info.height;
        MapAssembler {
            version,
            rows: vec![0; info.layers.len()],
            st: Stitched {
                cell_m: info.cell_m,
                origin: info.origin,
                width: info.width,
                height: info.height,
                observations: false,
                layers: info
                    .layers
                    .iter()
                    .map(|l| StitchedLayer {
                        name: l.name.clone(),
                        unit: l.unit.clone(),
                        value: vec![f32::NAN; n],
                        count: Vec::new(),
                        last_s: Vec::new(),
                    })
                    .collect(),
            },
        }
    }

    /// Adds one chunk (the fields of a `map_layer`).
    #[allow(clippy::too_many_arguments)]
    pub fn add(
        &mut self,
        version: u64,
        name: &str,
        width: usize,
        height: usize,
        row0: usize,
        rows: usize,
        encoding: &str,
        data: &str,
    ) -> Result<(), AssembleError> {
        let st = &mut self.st;
        if version != self.version || width != st.width || height != st.height {
            return Err(AssembleError::Mismatch(format!(
                "version {version} {width}×{height}, map_info version {} {}×{}",
                self.version, st.width, st.height
            )));
        }
        let Some(k) = st.layers.iter().position(|l| l.name == name) else {
            return Err(AssembleError::Mismatch(format!("no layer {name:?}")));
        };
        if row0.checked_add(rows).is_none_or(|end| end > height) {
            return Err(AssembleError::Mismatch(format!(
                "rows {row0}+{rows} of {height}"
            )));
        }
        let cells = decode(encoding, data, rows * width)?;
        st.layers[k].value[row0 * width..(row0 + rows) * width].copy_from_slice(&cells);
        self.rows[k] += rows;
        Ok(())
    }

    /// Adds `msg` if it is a `map_layer` chunk; says whether it was one.
    pub fn add_message(
        &mut self,
        msg: &crate::feed::protocol::ServerMsg,
    ) -> Result<bool, AssembleError> {
        let crate::feed::protocol::ServerMsg::MapLayer {
            version,
            name,
            width,
            height,
            row0,
            rows,
            encoding,
            data,
            ..
        } = msg
        else {
            return Ok(false);
        };
        self.add(
            *version, name, *width, *height, *row0, *rows, encoding, data,
        )?;
        Ok(true)
    }

    /// Whether every layer has all its rows.
    pub fn complete(&self) -> bool {
        self.rows.iter().all(|r| *r >= self.st.height)
    }

    /// Whether layer `name` has all its rows.
    pub fn has(&self, name: &str) -> bool {
        self.st
            .layers
            .iter()
            .position(|l| l.name == name)
            .is_some_and(|k| self.rows[k] >= self.st.height)
    }

    /// The map; layers not received are NaN.
    pub fn finish(self) -> Stitched {
        self.st
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_map_is_put_back_together_from_its_chunks() {
        let info = MapJson {
            cell_m: 0.1,
            origin: [-1.0, 2.0],
            width: 3,
            height: 4,
            layers: vec![crate::pipeline::map::info::LayerEntry {
                name: "temperature".into(),
                unit: "°C".into(),
            }],
            submaps: Vec::new(),
        };
        let mut a = MapAssembler::new(&info, 7);
        let rows: Vec<f32> = (0..12).map(|i| i as f32).collect();
        let add = |a: &mut MapAssembler, v, row0: usize, rows_n: usize| {
            let data = encode(&rows[row0 * 3..(row0 + rows_n) * 3]);
            a.add(v, "temperature", 3, 4, row0, rows_n, ENCODING, &data)
        };
        add(&mut a, 7, 0, 3).unwrap();
        assert!(!a.has("temperature"));
        assert!(add(&mut a, 8, 3, 1).is_err(), "another version");
        let two_rows = encode(&[0.0; 6]);
        assert!(
            matches!(
                a.add(7, "temperature", 3, 4, 3, 2, ENCODING, &two_rows),
                Err(AssembleError::Mismatch(_))
            ),
            "past the last row"
        );
        add(&mut a, 7, 3, 1).unwrap();
        assert!(a.has("temperature"));
        assert_eq!(a.finish().layers[0].value, rows);
    }

    #[test]
    fn cells_round_trip_with_nan_and_extremes() {
        let cells: Vec<f32> = (0..1000)
            .map(|i| match i % 5 {
                0 => f32::NAN,
                1 => -40.5,
                2 => f32::MAX,
                3 => i as f32 * 0.25,
                _ => 0.0,
            })
            .collect();
        let back = decode(ENCODING, &encode(&cells), cells.len()).unwrap();
        assert_eq!(back.len(), cells.len());
        for (a, b) in cells.iter().zip(&back) {
            assert!(a.to_bits() == b.to_bits(), "{a} {b}");
        }
    }

    #[test]
    fn a_wrong_size_encoding_or_text_is_an_error() {
        let data = encode(&[1.0; 10]);
        assert!(matches!(
            decode(ENCODING, &data, 9),
            Err(MapCodecError::Size {
                got: 37,
                expected: 36
            })
        ));
        assert!(matches!(
            decode(ENCODING, &data, 11),
            Err(MapCodecError::Size { got: 40, .. })
        ));
        assert!(matches!(
            decode("f16", &data, 10),
            Err(MapCodecError::Encoding(_))
        ));
        assert!(matches!(
            decode(ENCODING, "not base64!", 10),
            Err(MapCodecError::Base64(_))
        ));
        assert!(matches!(
            decode(ENCODING, &STANDARD.encode(b"plain"), 10),
            Err(MapCodecError::Zlib(_))
        ));
    }

    #[test]
    fn an_unobserved_map_compresses_well() {
        // Under 1 % of the raw 1 MB.
        let data = encode(&vec![f32::NAN; CHUNK_CELLS]);
        assert!(data.len() < CHUNK_CELLS * 4 / 100, "{}", data.len());
    }
}
