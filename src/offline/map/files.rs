//! The map's file formats, as bytes: ROS map_server's PGM + YAML, NumPy's
//! NPY (v1.0), and a colour-mapped PNG with a legend and a scale bar.
//! Pure: the caller writes them.

use crate::pipeline::map::stitch::{Stitched, StitchedLayer};

/// map_server's defaults: a cell at or above this probability is
/// occupied, at or below `FREE_THRESH` free (`negate: 0`).
pub const OCCUPIED_THRESH: f64 = 0.65;
/// See [`OCCUPIED_THRESH`].
pub const FREE_THRESH: f64 = 0.196;

/// The occupancy layer as a binary PGM (P5), drawn top-down (the first
/// row is the highest y): p = round(255 (1 − P(occupied))), so occupied is
/// dark and free light as map_server reads it with `negate: 0`; unknown
/// cells are 205 (its "unknown" grey, between the two thresholds).
pub fn occupancy_pgm(st: &Stitched, occ: &StitchedLayer) -> Vec<u8> {
    let mut out = format!("P5\n{} {}\n255\n", st.width, st.height).into_bytes();
    out.reserve(st.width * st.height);
    for r in (0..st.height).rev() {
        for &v in &occ.value[r * st.width..(r + 1) * st.width] {
            out.push(if v.is_nan() {
                205
            } else {
                (255.0 * (1.0 - v.clamp(0.0, 1.0))).round() as u8
            });
        }
    }
    out
}

/// map_server's YAML for `image` (the PGM beside it): the origin is the
/// map-frame pose of the image's lower-left pixel.
pub fn occupancy_yaml(st: &Stitched, image: &str) -> String {
    format!(
        "image: {image}\nresolution: {}\norigin: [{}, {}, 0.0]\nnegate: 0\noccupied_thresh: {OCCUPIED_THRESH}\nfree_thresh: {FREE_THRESH}\nmode: trinary\n",
        st.cell_m, st.origin[0], st.origin[1]
    )
}

/// A layer as NPY v1.0: float32, little-endian, C order, shape (height,
/// width); row r, column c is the cell whose lower-left corner is origin
/// + (c, r) × cell (row 0 at the lowest y); NaN where unobserved.
pub fn npy(st: &Stitched, layer: &StitchedLayer) -> Vec<u8> {
    let dict = format!(
        "{{'descr': '<f4', 'fortran_order': False, 'shape': ({}, {}), }}",
        st.height, st.width
    );
    // Magic (6) + version (2) + header length (2) + dict + padding + \n,
    // a multiple of 64 so the data is aligned.
    let unpadded = 10 + dict.len() + 1;
    let pad = (64 - unpadded % 64) % 64;
    let header_len = dict.len() + pad + 1;
    let mut out = Vec::with_capacity(10 + header_len + 4 * layer.value.len());
    out.extend_from_slice(b"\x93NUMPY\x01\x00");
    out.extend_from_slice(&(header_len as u16).to_le_bytes());
    out.extend_from_slice(dict.as_bytes());
    out.extend(std::iter::repeat_n(b' ', pad));
    out.push(b'\n');
    for v in &layer.value {
        out.extend_from_slice(&v.to_le_bytes());
    }
    out
}

/// A perceptual ramp (dark blue → teal → yellow, after viridis) at
/// t ∈ [0, 1].
fn ramp(t: f32) -> [u8; 3] {
    const STOPS: [[f32; 3]; 5] = [
        [68.0, 1.0, 84.0],
        [59.0, 82.0, 139.0],
        [33.0, 145.0, 140.0],
        [94.0, 201.0, 98.0],
        [253.0, 231.0, 37.0],
    ];
    let x = t.clamp(0.0, 1.0) * (STOPS.len() - 1) as f32;
    let i = (x as usize).min(STOPS.len() - 2);
    let f = x - i as f32;
    std::array::from_fn(|k| (STOPS[i][k] + (STOPS[i + 1][k] - STOPS[i][k]) * f).round() as u8)
}

/// 3×5 glyphs of the characters a legend needs.
fn glyph(ch: char) -> [u8; 5] {
    match ch {
        '0' => [7, 5, 5, 5, 7],
        '1' => [2, 6, 2, 2, 7],
        '2' => [7, 1, 7, 4, 7],
        '3' => [7, 1, 7, 1, 7],
        '4' => [5, 5, 7, 1, 1],
        '5' => [7, 4, 7, 1, 7],
        '6' => [7, 4, 7, 5, 7],
        '7' => [7, 1, 1, 1, 1],
        '8' => [7, 5, 7, 5, 7],
        '9' => [7, 5, 7, 1, 7],
        '.' => [0, 0, 0, 0, 2],
        '-' => [0, 0, 7, 0, 0],
        'm' => [0, 0, 7, 7, 5],
        _ => [0; 5],
    }
}

/// An RGB canvas.
struct Canvas {
    w: usize,
    h: usize,
    px: Vec<u8>,
}

impl Canvas {
    fn set(&mut self, x: usize, y: usize, c: [u8; 3]) {
        if x < self.w && y < self.h {
            let i = 3 * (y * self.w + x);
            self.px[i..i + 3].copy_from_slice(&c);
        }
    }

    fn rect(&mut self, x: usize, y: usize, w: usize, h: usize, c: [u8; 3]) {
        for yy in y..y + h {
            for xx in x..x + w {
                self.set(xx, yy, c);
            }
        }
    }

    /// Text at scale 2 (6×10 pixels a glyph, 2 apart).
    fn text(&mut self, x: usize, y: usize, s: &str, c: [u8; 3]) {
        for (k, ch) in s.chars().enumerate() {
            for (row, bits) in glyph(ch).iter().enumerate() {
                for col in 0..3 {
                    if bits & (4 >> col) != 0 {
                        self.rect(x + k * 8 + col * 2, y + row * 2, 2, 2, c);
                    }
                }
            }
        }
    }
}

/// A short label for a legend value.
fn label(v: f32) -> String {
    if v.abs() >= 100.0 {
        format!("{v:.0}")
    } else if v.abs() >= 10.0 {
        format!("{v:.1}")
    } else {
        format!("{v:.2}")
    }
}

/// A layer as an RGB PNG for people: each cell a `scale`-pixel square,
/// drawn top-down, unobserved cells grey, the values colour-mapped over
/// their observed range; below it a colour bar labelled with that range
/// and a scale bar of 1 m (or 5 m on a map over 40 m wide).
pub fn layer_png(st: &Stitched, layer: &StitchedLayer) -> anyhow::Result<Vec<u8>> {
    let scale = (800 / st.width.max(st.height).max(1)).clamp(1, 8);
    let (mw, mh) = (st.width * scale, st.height * scale);
    let w = mw.max(260);
    let h = mh + 50;
    let mut cv = Canvas {
        w,
        h,
        px: vec![255; 3 * w * h],
    };
    let (lo, hi) = layer
        .value
        .iter()
        .filter(|v| v.is_finite())
        .fold((f32::INFINITY, f32::NEG_INFINITY), |(a, b), &v| {
            (a.min(v), b.max(v))
        });
    let (lo, hi) = if lo.is_finite() { (lo, hi) } else { (0.0, 1.0) };
    let span = (hi - lo).max(1e-6);
    for r in 0..st.height {
        let y = (st.height - 1 - r) * scale;
        for c in 0..st.width {
            let v = layer.value[r * st.width + c];
            let col = if v.is_nan() {
                [160, 160, 160]
            } else {
                ramp((v - lo) / span)
            };
            cv.rect(c * scale, y, scale, scale, col);
        }
    }
    // The colour bar and its range.
    let y0 = mh + 8;
    for x in 0..160 {
        let col = ramp(x as f32 / 159.0);
        cv.rect(4 + x, y0, 1, 12, col);
    }
    let black = [0, 0, 0];
    cv.text(4, y0 + 16, &label(lo), black);
    cv.text(4 + 160 - 8 * label(hi).len(), y0 + 16, &label(hi), black);
    // The scale bar.
    let metres = if st.width as f64 * st.cell_m > 40.0 {
        5
    } else {
        1
    };
    let len = ((metres as f64 / st.cell_m) as usize * scale).max(1);
    let x0 = w.saturating_sub(len + 8);
    cv.rect(x0, y0 + 4, len, 4, black);
    cv.text(x0, y0 + 16, &format!("{metres}m"), black);
    let mut out = Vec::new();
    let img = image::RgbImage::from_raw(w as u32, h as u32, cv.px)
        .ok_or_else(|| anyhow::anyhow!("canvas size"))?;
    img.write_to(&mut std::io::Cursor::new(&mut out), image::ImageFormat::Png)?;
    Ok(out)
}
