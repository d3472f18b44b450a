//! The hazard prediction model of the deliverable's section 3.4: each
//! layer u (c_Propanol, c_Acetone, LRR, T) follows the diffusion equation
//!
//!   ∂u/∂t = d_x ∂²u/∂x² + d_y ∂²u/∂y²            (deliverable §3.4, eq. 1,
//!                                                 with d per axis)
//!
//! solved on the map's grid, the occupancy layer as the boundary map:
//! occupied cells hold no quantity, a free cell next to one is an *end
//! node*. Two schemes:
//! - [`ftcs`]: the deliverable's explicit scheme (forward time, central
//!   space), sub-stepped under its stability bound;
//! - [`implicit`]: beyond the deliverable, an unconditionally stable
//!   alternating-direction implicit scheme with line solves, so that a
//!   60 s horizon on a large map is a few steps, not thousands.
//!
//! End nodes. The deliverable writes u''(x) ≈ 2 (u(x+Δx) − u(x)) / Δx²
//! with the wall on the left (and −2 (u(x) − u(x−Δx)) / Δx² on the right):
//! the mirror (vertex-centred Neumann) condition, which conserves mass
//! only when an end node counts half. Our layers are cell averages, and an
//! operator's "how much gas is there" is their plain sum, so we go beyond
//! the deliverable on purpose: the default [`EndNode::Flux`] is the
//! cell-centred zero-flux rule u''(x) ≈ (u(x+Δx) − u(x)) / Δx² (no flux
//! through the face to the occupied cell), which conserves the plain sum
//! exactly; [`EndNode::Deliverable`] is the deliverable's rule as written.
//! The grid's edge counts as occupied (zero flux).
//!
//! Unobserved cells (NaN in the layer) are filled with the layer's
//! background (ambient temperature, zero concentration, LRR 1) before
//! predicting and then diffuse like any free cell: an unobserved cell is
//! not a wall, and treating it as one would pile the quantity up at the
//! edge of what the robot has seen. Occupied cells come out NaN.
//!
//! Pure: plain functions over slices, no I/O. Row-major grids, row 0 at
//! the lowest y (the map's NPY convention), x along a row.

pub mod config;
pub mod ftcs;
pub mod implicit;
pub mod layers;

/// Which boundary rule end nodes use (module doc).
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum EndNode {
    /// Zero flux through a face to an occupied cell (conservative).
    Flux,
    /// The deliverable's u'' ≈ ±2 (u(x ± Δx) − u(x)) / Δx².
    Deliverable,
}

/// The scheme a layer is predicted with.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Scheme {
    /// Explicit, sub-stepped under the stability bound.
    Ftcs,
    /// Alternating-direction implicit, unconditionally stable.
    Implicit,
}

/// The physics of one layer.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Diffusion {
    /// Diffusion coefficient along x, m²/s.
    pub d_x: f64,
    /// Along y, m²/s.
    pub d_y: f64,
    /// Cell side, m (Δx = Δy).
    pub cell_m: f64,
}

impl Diffusion {
    /// The largest stable explicit step, s:
    /// dt ≤ 1 / (2 (d_x/Δx² + d_y/Δy²)) (the FTCS bound).
    pub fn stable_dt(&self) -> f64 {
        let h2 = self.cell_m * self.cell_m;
        1.0 / (2.0 * (self.d_x / h2 + self.d_y / h2))
    }
}

/// The grid's free cells and, per cell, the weight of each neighbour in
/// the discrete second derivative (0 where there is no flux).
#[derive(Debug, Clone)]
pub struct Domain {
    /// Cells per row.
    pub width: usize,
    /// Rows.
    pub height: usize,
    /// Free (not occupied) cells.
    pub free: Vec<bool>,
    /// Weights of the left, right, lower and upper neighbour.
    pub w: [Vec<f32>; 4],
    /// The end-node rule the weights were made with.
    pub rule: EndNode,
}

impl Domain {
    /// The domain of `width × height` cells where `occupied[i]` is an
    /// obstacle (`None`: no obstacle at all).
    pub fn new(width: usize, height: usize, occupied: Option<&[bool]>, rule: EndNode) -> Domain {
        let n = width * height;
        let free: Vec<bool> = match occupied {
            Some(o) => (0..n).map(|i| !o.get(i).copied().unwrap_or(true)).collect(),
            None => vec![true; n],
        };
        let mut w = [vec![0.0; n], vec![0.0; n], vec![0.0; n], vec![0.0; n]];
        let at = |c: isize, r: isize| {
            c >= 0
                && r >= 0
                && (c as usize) < width
                && (r as usize) < height
                && free[r as usize * width + c as usize]
        };
        for r in 0..height as isize {
            for c in 0..width as isize {
                let i = r as usize * width + c as usize;
                if !free[i] {
                    continue;
                }
                // One axis at a time: (minus neighbour, plus neighbour).
                for (axis, (m, p)) in [(at(c - 1, r), at(c + 1, r)), (at(c, r - 1), at(c, r + 1))]
                    .into_iter()
                    .enumerate()
                {
                    let (wm, wp) = match (m, p, rule) {
                        (true, true, _) => (1.0, 1.0),
                        (false, false, _) => (0.0, 0.0),
                        // An end node: the wall on the minus side.
                        (false, true, EndNode::Flux) => (0.0, 1.0),
                        (false, true, EndNode::Deliverable) => (0.0, 2.0),
                        (true, false, EndNode::Flux) => (1.0, 0.0),
                        (true, false, EndNode::Deliverable) => (2.0, 0.0),
                    };
                    w[2 * axis][i] = wm;
                    w[2 * axis + 1][i] = wp;
                }
            }
        }
        Domain {
            width,
            height,
            free,
            w,
            rule,
        }
    }

    /// The quantity in the free cells: Σ u × cell area.
    pub fn mass(&self, u: &[f32], cell_m: f64) -> f64 {
        u.iter()
            .zip(&self.free)
            .filter(|(_, f)| **f)
            .map(|(v, _)| *v as f64)
            .sum::<f64>()
            * cell_m
            * cell_m
    }
}

/// What [`predict`] returns.
#[derive(Debug, Clone)]
pub struct Prediction {
    /// The field at each horizon (NaN in occupied cells).
    pub fields: Vec<Vec<f32>>,
    /// Steps taken up to each horizon.
    pub steps: Vec<u64>,
    /// The step used, s (the explicit one after sub-stepping).
    pub dt_s: f64,
    /// Whether the explicit step was cut to the stability bound.
    pub substepped: bool,
}

/// Predicts `u0` (NaN: unobserved, filled with `background`) at each of
/// `horizons_s` (ascending). `dt_s` is the step wanted: FTCS takes the
/// stability bound when `dt_s` is larger (or 0), the implicit scheme takes
/// it as given (0: a tenth of the first horizon).
pub fn predict(
    dom: &Domain,
    phys: &Diffusion,
    scheme: Scheme,
    u0: &[f32],
    background: f32,
    horizons_s: &[f64],
    dt_s: f64,
) -> Prediction {
    let mut u: Vec<f32> = u0
        .iter()
        .zip(&dom.free)
        .map(|(v, f)| match (*f, v.is_nan()) {
            (false, _) => 0.0,
            (true, true) => background,
            (true, false) => *v,
        })
        .collect();
    let mut scratch = vec![0.0f32; u.len()];
    let (dt, substepped) = match scheme {
        Scheme::Ftcs => {
            let bound = phys.stable_dt();
            if dt_s <= 0.0 || dt_s > bound {
                (bound, true)
            } else {
                (dt_s, false)
            }
        }
        Scheme::Implicit => {
            let first = horizons_s.first().copied().unwrap_or(1.0);
            (if dt_s > 0.0 { dt_s } else { first / 10.0 }, false)
        }
    };
    let mut prepared: Option<(f64, ftcs::FluxStep)> = None;
    let mut solver = implicit::Lines::default();
    if scheme == Scheme::Implicit {
        solver.load(&u);
    }
    let (mut t, mut steps) = (0.0f64, 0u64);
    let mut out = Prediction {
        fields: Vec::new(),
        steps: Vec::new(),
        dt_s: dt,
        substepped,
    };
    for &h in horizons_s {
        // Whole steps, the last one shortened to land on the horizon.
        while h - t > 1e-9 * h.max(1.0) {
            let step = dt.min(h - t);
            match scheme {
                Scheme::Ftcs if dom.rule == EndNode::Flux && dom.width >= 3 => {
                    // Prepared once per step size (the whole steps, then
                    // each horizon's shortened last one).
                    if prepared.as_ref().is_none_or(|(s, _)| *s != step) {
                        prepared = Some((step, ftcs::FluxStep::new(dom, phys, step)));
                    }
                    if let Some((_, p)) = &prepared {
                        p.step(dom, &u, &mut scratch);
                    }
                    std::mem::swap(&mut u, &mut scratch);
                }
                Scheme::Ftcs => {
                    ftcs::step(dom, phys, step, &u, &mut scratch);
                    std::mem::swap(&mut u, &mut scratch);
                }
                Scheme::Implicit => {
                    // Rannacher start-up: the first step as two implicit
                    // Euler half steps, which damp the grid-scale modes a
                    // point release excites and that the Crank–Nicolson
                    // type step alone would carry on as oscillations.
                    if steps == 0 {
                        solver.euler(dom, phys, step / 2.0);
                        solver.euler(dom, phys, step / 2.0);
                    } else {
                        solver.adi(dom, phys, step);
                    }
                }
            }
            t += step;
            steps += 1;
        }
        if scheme == Scheme::Implicit {
            solver.store(&mut u);
        }
        out.fields.push(
            u.iter()
                .zip(&dom.free)
                .map(|(v, f)| if *f { *v } else { f32::NAN })
                .collect(),
        );
        out.steps.push(steps);
    }
    out
}

#[cfg(test)]
mod tests;
