//! `hazardd predict VALUES.npy|pgm [--obstacles MASK.npy|pgm] --d-x D
//! --d-y D --cell-m C --horizons-s 10,30,60 [--scheme ftcs|implicit] --out
//! DIR`: the diffusion prediction (`crate::pipeline::predict`) of one
//! layer from files, written as `h1.npy`, `h2.npy`, ... (float32) and a
//! PNG of each, with a JSON summary on stdout.
//!
//! Inputs: NPY float32 or float64 (uint8 and bool too, for masks), C
//! order, two dimensions, row 0 at the lowest y as the map exports them;
//! PGM (P5, 8 or 16 bit) read as raw values, its top row the highest y
//! (an image), so `occupancy.pgm` and `temperature.npy` of one export line
//! up. In the obstacle mask a non-zero cell is an obstacle.

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context, bail};

use crate::offline::map::files;
use crate::pipeline::map::stitch::{Stitched, StitchedLayer};
use crate::pipeline::predict::{Diffusion, Domain, EndNode, Scheme, predict};

/// `hazardd predict` arguments.
#[derive(Debug, Clone, clap::Args)]
pub struct PredictArgs {
    /// The layer: NPY (float32/float64) or PGM.
    pub values: PathBuf,
    /// Obstacle mask of the same shape (NPY or PGM; non-zero: obstacle).
    #[arg(long)]
    pub obstacles: Option<PathBuf>,
    /// Read the mask as values instead: an obstacle where it is above
    /// this (`--obstacles occupancy.npy --occupied-above 0.65` takes the
    /// map export's occupancy probability as map_server does).
    #[arg(long)]
    pub occupied_above: Option<f32>,
    /// Diffusion coefficient along x, m²/s.
    #[arg(long)]
    pub d_x: f64,
    /// Diffusion coefficient along y, m²/s.
    #[arg(long)]
    pub d_y: f64,
    /// Cell side, m.
    #[arg(long)]
    pub cell_m: f64,
    /// The horizons, s, ascending (the deliverable's t1, t2, t3).
    #[arg(long, value_delimiter = ',', default_value = "10,30,60")]
    pub horizons_s: Vec<f64>,
    /// `ftcs` (the deliverable's explicit scheme, sub-stepped) or
    /// `implicit` (ADI, unconditionally stable).
    #[arg(long, value_enum, default_value = "ftcs")]
    pub scheme: SchemeArg,
    /// The step, s: FTCS takes the stability bound when this is larger or
    /// absent; the implicit scheme takes it as given (default: a tenth of
    /// the first horizon).
    #[arg(long)]
    pub dt_s: Option<f64>,
    /// The value unobserved (NaN) cells start at: ambient °C, 0 ppm, LRR 1.
    #[arg(long, default_value_t = 0.0)]
    pub background: f32,
    /// End nodes: `flux` (zero flux, conserves the sum) or `deliverable`
    /// (u'' ≈ 2 (u(x+Δx) − u(x)) / Δx² as the deliverable writes it).
    #[arg(long, value_enum, default_value = "flux")]
    pub end_node: EndNodeArg,
    /// The directory for h1.npy, h1.png, ...
    #[arg(long)]
    pub out: PathBuf,
}

/// `--scheme`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum SchemeArg {
    /// Explicit.
    Ftcs,
    /// Alternating direction implicit.
    Implicit,
}

/// `--end-node`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum EndNodeArg {
    /// Zero flux.
    Flux,
    /// The deliverable's rule.
    Deliverable,
}

/// What `hazardd predict` prints.
#[derive(Debug, Clone, serde::Serialize)]
pub struct PredictOut {
    /// The horizons, s.
    pub horizons_s: Vec<f64>,
    /// Steps taken up to each horizon.
    pub steps: Vec<u64>,
    /// The step, s.
    pub dt_s: f64,
    /// Whether FTCS cut the step to its stability bound.
    pub substepped: bool,
    /// Σ u × cell area over the free cells at each horizon.
    pub mass: Vec<f64>,
    /// The same at t = 0 (NaN cells at the background).
    pub mass_initial: f64,
    /// Milliseconds in the prediction itself (no file I/O).
    pub core_ms: f64,
    /// Free cells × steps per second of `core_ms`.
    pub cell_updates_per_s: f64,
    /// The scheme.
    pub scheme: Scheme,
    /// Cells per row, rows.
    pub width: usize,
    /// See `width`.
    pub height: usize,
    /// The files written.
    pub files: Vec<PathBuf>,
}

/// A grid read from a file: width, height, values with row 0 at the
/// lowest y.
type Raster = (usize, usize, Vec<f32>);

/// Runs `hazardd predict`.
pub fn run(a: &PredictArgs) -> anyhow::Result<PredictOut> {
    let positive = |v: f64| v.is_finite() && v > 0.0;
    if !(positive(a.cell_m)
        && a.d_x.is_finite()
        && a.d_x >= 0.0
        && a.d_y.is_finite()
        && a.d_y >= 0.0)
    {
        bail!("--cell-m must be positive and --d-x, --d-y non-negative");
    }
    if a.horizons_s.is_empty()
        || a.horizons_s.iter().any(|h| !positive(*h))
        || a.horizons_s.windows(2).any(|w| w[1] < w[0])
    {
        bail!("--horizons-s must be positive and ascending, e.g. 10,30,60");
    }
    let (w, h, values) = read(&a.values)?;
    let occupied = match &a.obstacles {
        None => None,
        Some(p) => {
            let (mw, mh, m) = read(p)?;
            if (mw, mh) != (w, h) {
                bail!(
                    "{}: {mw} × {mh} cells, the values are {w} × {h}",
                    p.display()
                );
            }
            Some(
                m.iter()
                    .map(|v| match a.occupied_above {
                        Some(t) => *v > t,
                        None => *v != 0.0 && !v.is_nan(),
                    })
                    .collect::<Vec<bool>>(),
            )
        }
    };
    let rule = match a.end_node {
        EndNodeArg::Flux => EndNode::Flux,
        EndNodeArg::Deliverable => EndNode::Deliverable,
    };
    let scheme = match a.scheme {
        SchemeArg::Ftcs => Scheme::Ftcs,
        SchemeArg::Implicit => Scheme::Implicit,
    };
    let phys = Diffusion {
        d_x: a.d_x,
        d_y: a.d_y,
        cell_m: a.cell_m,
    };
    let dom = Domain::new(w, h, occupied.as_deref(), rule);
    let initial: Vec<f32> = values
        .iter()
        .zip(&dom.free)
        .map(|(v, f)| {
            if !f {
                0.0
            } else if v.is_nan() {
                a.background
            } else {
                *v
            }
        })
        .collect();
    let t0 = Instant::now();
    let p = predict(
        &dom,
        &phys,
        scheme,
        &values,
        a.background,
        &a.horizons_s,
        a.dt_s.unwrap_or(0.0),
    );
    let core_s = t0.elapsed().as_secs_f64();
    std::fs::create_dir_all(&a.out).with_context(|| a.out.display().to_string())?;
    let mut files_out = Vec::new();
    for (k, field) in p.fields.iter().enumerate() {
        let st = Stitched {
            cell_m: a.cell_m,
            origin: [0.0, 0.0],
            width: w,
            height: h,
            observations: false,
            layers: vec![StitchedLayer {
                name: format!("h{}", k + 1),
                unit: format!("at {} s", a.horizons_s[k]),
                value: field.clone(),
                count: Vec::new(),
                last_s: Vec::new(),
            }],
        };
        for (ext, bytes) in [
            ("npy", files::npy(&st, &st.layers[0])),
            ("png", files::layer_png(&st, &st.layers[0])?),
        ] {
            let path = a.out.join(format!("h{}.{ext}", k + 1));
            std::fs::write(&path, bytes).with_context(|| path.display().to_string())?;
            files_out.push(path);
        }
    }
    let free = dom.free.iter().filter(|f| **f).count() as f64;
    let steps = p.steps.last().copied().unwrap_or(0) as f64;
    Ok(PredictOut {
        horizons_s: a.horizons_s.clone(),
        mass: p.fields.iter().map(|f| dom.mass(f, a.cell_m)).collect(),
        mass_initial: dom.mass(&initial, a.cell_m),
        steps: p.steps,
        dt_s: p.dt_s,
        substepped: p.substepped,
        core_ms: core_s * 1e3,
        cell_updates_per_s: free * steps / core_s.max(1e-9),
        scheme,
        width: w,
        height: h,
        files: files_out,
    })
}

/// Reads an NPY or PGM grid (module doc).
pub fn read(path: &Path) -> anyhow::Result<Raster> {
    let bytes = std::fs::read(path).with_context(|| path.display().to_string())?;
    let what = || path.display().to_string();
    if bytes.starts_with(b"\x93NUMPY") {
        read_npy(&bytes).with_context(what)
    } else if bytes.starts_with(b"P5") {
        read_pgm(&bytes).with_context(what)
    } else {
        bail!("{}: neither NPY nor binary PGM (P5)", path.display())
    }
}

/// NPY v1–v3: `<f4`, `<f8`, `|u1` or `|b1`, C order, two dimensions.
pub fn read_npy(b: &[u8]) -> anyhow::Result<Raster> {
    let major = *b.get(6).context("truncated NPY")?;
    let (len, start) = match major {
        1 => (
            u16::from_le_bytes([
                *b.get(8).context("truncated")?,
                *b.get(9).context("truncated")?,
            ]) as usize,
            10,
        ),
        2 | 3 => {
            let l = b.get(8..12).context("truncated NPY")?;
            (u32::from_le_bytes([l[0], l[1], l[2], l[3]]) as usize, 12)
        }
        v => bail!("NPY version {v} is not supported"),
    };
    let header = b.get(start..start + len).context("truncated NPY header")?;
    let header = std::str::from_utf8(header).context("NPY header is not text")?;
    if header.contains("'fortran_order': True") {
        bail!("Fortran-order NPY: save it in C order");
    }
    let descr = header
        .split("'descr':")
        .nth(1)
        .and_then(|s| s.split('\'').nth(1))
        .context("NPY header without descr")?;
    let shape: Vec<usize> = header
        .split("'shape':")
        .nth(1)
        .and_then(|s| s.split('(').nth(1))
        .and_then(|s| s.split(')').next())
        .context("NPY header without shape")?
        .split(',')
        .filter(|s| !s.trim().is_empty())
        .map(|s| s.trim().parse::<usize>())
        .collect::<Result<_, _>>()
        .context("NPY shape")?;
    let [h, w] = shape[..] else {
        bail!("NPY of shape {shape:?}: two dimensions (rows, columns) expected");
    };
    let data = &b[start + len..];
    let n = w.checked_mul(h).context("NPY shape overflows")?;
    let size = match descr {
        "<f4" => 4,
        "<f8" => 8,
        "|u1" | "|b1" => 1,
        d => bail!("NPY dtype {d}: float32, float64, uint8 or bool expected"),
    };
    if data.len() < n * size {
        bail!("NPY holds {} bytes for {h} × {w} {descr}", data.len());
    }
    let v = match size {
        4 => data[..n * 4]
            .chunks_exact(4)
            .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
            .collect(),
        8 => data[..n * 8]
            .chunks_exact(8)
            .map(|c| f64::from_le_bytes([c[0], c[1], c[2], c[3], c[4], c[5], c[6], c[7]]) as f32)
            .collect(),
        _ => data[..n].iter().map(|x| *x as f32).collect(),
    };
    Ok((w, h, v))
}

/// Binary PGM, 8 or 16 bit (big-endian), comments allowed; flipped so
/// that row 0 is the image's bottom row.
pub fn read_pgm(b: &[u8]) -> anyhow::Result<Raster> {
    let mut fields = Vec::new();
    let mut i = 2;
    while fields.len() < 3 {
        match b.get(i) {
            None => bail!("truncated PGM header"),
            Some(b'#') => {
                while b.get(i).is_some_and(|c| *c != b'\n') {
                    i += 1;
                }
            }
            Some(c) if c.is_ascii_whitespace() => i += 1,
            Some(_) => {
                let s = i;
                while b.get(i).is_some_and(|c| c.is_ascii_digit()) {
                    i += 1;
                }
                let t = std::str::from_utf8(&b[s..i]).unwrap_or("");
                fields.push(t.parse::<usize>().context("PGM header")?);
            }
        }
    }
    // One white-space byte ends the header.
    i += 1;
    let (w, h, max) = (fields[0], fields[1], fields[2]);
    let n = w.checked_mul(h).context("PGM size overflows")?;
    let size = if max < 256 { 1 } else { 2 };
    let data = b.get(i..).unwrap_or_default();
    if data.len() < n * size {
        bail!("PGM holds {} bytes for {w} × {h}", data.len());
    }
    let mut v = vec![0.0f32; n];
    for r in 0..h {
        let dst = (h - 1 - r) * w;
        for c in 0..w {
            let k = r * w + c;
            v[dst + c] = if size == 1 {
                data[k] as f32
            } else {
                u16::from_be_bytes([data[2 * k], data[2 * k + 1]]) as f32
            };
        }
    }
    Ok((w, h, v))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn npy_and_pgm_read_back_what_the_map_export_writes() {
        let st = Stitched {
            cell_m: 0.1,
            origin: [0.0, 0.0],
            width: 3,
            height: 2,
            observations: false,
            layers: vec![StitchedLayer {
                name: "t".into(),
                unit: "°C".into(),
                value: vec![1.0, f32::NAN, 3.0, 4.0, 5.0, 6.5],
                count: Vec::new(),
                last_s: Vec::new(),
            }],
        };
        let (w, h, v) = read_npy(&files::npy(&st, &st.layers[0])).unwrap();
        assert_eq!((w, h), (3, 2));
        assert!(v[1].is_nan() && v[5] == 6.5 && v[0] == 1.0);
        // An image: the first row in the file is the top (highest y).
        let pgm = b"P5\n# made by hand\n3 2\n255\n\x01\x02\x03\x04\x05\x06";
        let (w, h, v) = read_pgm(pgm).unwrap();
        assert_eq!((w, h), (3, 2));
        assert_eq!(v, vec![4.0, 5.0, 6.0, 1.0, 2.0, 3.0]);
        assert!(read_pgm(b"P5\n3 2\n255\n\x01").is_err(), "short data");
        assert!(
            read_npy(b"\x93NUMPY\x01\x00\xff\xff").is_err(),
            "short header"
        );
    }
}
