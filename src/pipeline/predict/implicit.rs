//! Beyond the deliverable: an unconditionally stable scheme for long
//! horizons, on the same operator and end-node rule as [`super::ftcs`]
//! (L = L_x + L_y, each the weighted second difference of one axis).
//!
//! - [`Lines::adi`]: Peaceman–Rachford alternating direction implicit,
//!   second order in time,
//!   (I − Δt/2 L_x) U* = (I + Δt/2 L_y) U^t,
//!   (I − Δt/2 L_y) U^{t+1} = (I + Δt/2 L_x) U*;
//! - [`Lines::euler`]: implicit Euler split by axis (I − Δt L_x), then
//!   (I − Δt L_y): first order, but it damps every mode, which the
//!   start-up of a prediction needs (Rannacher).
//!
//! Each implicit half is one tridiagonal solve per grid line (Thomas'
//! algorithm). Obstacles need no splitting into segments: an occupied
//! cell's row of the system is the identity with zero couplings, which
//! cuts the line there. Rows are solved one by one; columns all at once,
//! row after row, so that the inner loop runs along memory.

use super::{Diffusion, Domain};

/// Scratch for the line solves, reused across steps. In f64: with
/// d Δt / Δx² of 25 and more, f32 elimination loses mass at the 1e-6 level
/// in a step or two.
#[derive(Debug, Default, Clone)]
pub struct Lines {
    /// Modified super-diagonal of the forward sweep.
    cp: Vec<f64>,
    /// Right-hand sides.
    rhs: Vec<f64>,
    /// The field between the two halves of a step.
    x: Vec<f64>,
}

/// Which axis an operation runs along.
#[derive(Debug, Clone, Copy)]
enum Axis {
    X,
    Y,
}

impl Lines {
    fn ready(&mut self, n: usize, u: &[f32]) {
        self.cp.resize(n, 0.0);
        self.rhs.resize(n, 0.0);
        self.x.clear();
        self.x.extend(u[..n].iter().map(|v| *v as f64));
    }

    fn store(&self, u: &mut [f32]) {
        for (o, v) in u.iter_mut().zip(&self.x) {
            *o = *v as f32;
        }
    }

    /// One implicit Euler step of `dt`, in place.
    pub fn euler(&mut self, dom: &Domain, phys: &Diffusion, dt: f64, u: &mut [f32]) {
        let n = dom.width * dom.height;
        if n == 0 || u.len() < n {
            return;
        }
        self.ready(n, u);
        let (ax, ay) = coefficients(phys, dt);
        self.rhs.copy_from_slice(&self.x);
        solve(dom, Axis::X, ax, &self.rhs, &mut self.cp, &mut self.x);
        self.rhs.copy_from_slice(&self.x);
        solve(dom, Axis::Y, ay, &self.rhs, &mut self.cp, &mut self.x);
        self.store(u);
    }

    /// One Peaceman–Rachford step of `dt`, in place.
    pub fn adi(&mut self, dom: &Domain, phys: &Diffusion, dt: f64, u: &mut [f32]) {
        let n = dom.width * dom.height;
        if n == 0 || u.len() < n {
            return;
        }
        self.ready(n, u);
        let (ax, ay) = coefficients(phys, dt / 2.0);
        explicit(dom, Axis::Y, ay, &self.x, &mut self.rhs);
        solve(dom, Axis::X, ax, &self.rhs, &mut self.cp, &mut self.x);
        explicit(dom, Axis::X, ax, &self.x, &mut self.rhs);
        solve(dom, Axis::Y, ay, &self.rhs, &mut self.cp, &mut self.x);
        self.store(u);
    }
}

/// d Δt / Δx² per axis.
fn coefficients(phys: &Diffusion, dt: f64) -> (f64, f64) {
    let h2 = phys.cell_m * phys.cell_m;
    (dt * phys.d_x / h2, dt * phys.d_y / h2)
}

/// `out = u + a L_axis u`.
fn explicit(dom: &Domain, axis: Axis, a: f64, u: &[f64], out: &mut [f64]) {
    let w = dom.width;
    let (wm, wp) = match axis {
        Axis::X => (&dom.w[0], &dom.w[1]),
        Axis::Y => (&dom.w[2], &dom.w[3]),
    };
    let stride = match axis {
        Axis::X => 1,
        Axis::Y => w,
    };
    let n = dom.width * dom.height;
    for i in 0..n {
        let x = u[i];
        // A neighbour off the grid has weight 0; read the cell itself.
        let m = if i >= stride { u[i - stride] } else { x };
        let p = if i + stride < n { u[i + stride] } else { x };
        out[i] = x + a * (wm[i] as f64 * (m - x) + wp[i] as f64 * (p - x));
    }
}

/// Solves (I − a L_axis) x = rhs into `x`, line by line.
fn solve(dom: &Domain, axis: Axis, a: f64, rhs: &[f64], cp: &mut [f64], x: &mut [f64]) {
    let (w, h) = (dom.width, dom.height);
    match axis {
        Axis::X => {
            let (wm, wp) = (&dom.w[0], &dom.w[1]);
            for r in 0..h {
                let row = r * w..(r + 1) * w;
                thomas_row(
                    &wm[row.clone()],
                    &wp[row.clone()],
                    a,
                    &rhs[row.clone()],
                    &mut cp[row.clone()],
                    &mut x[row],
                );
            }
        }
        Axis::Y => {
            let (wm, wp) = (&dom.w[2], &dom.w[3]);
            // Forward sweep down the columns, a whole row at a time:
            // b = 1 + a (w_m + w_p), sub = −a w_m, sup = −a w_p.
            for r in 0..h {
                let row = r * w..(r + 1) * w;
                if r == 0 {
                    for (((c, xo), (m, p)), b) in cp[row.clone()]
                        .iter_mut()
                        .zip(&mut x[row.clone()])
                        .zip(wm[row.clone()].iter().zip(&wp[row.clone()]))
                        .zip(&rhs[row.clone()])
                    {
                        let (m, p) = (*m as f64, *p as f64);
                        let d = 1.0 + a * (m + p);
                        *c = -a * p / d;
                        *xo = b / d;
                    }
                    continue;
                }
                let (before, now) = cp.split_at_mut(row.start);
                let cp_prev = &before[row.start - w..];
                let (xb, xn) = x.split_at_mut(row.start);
                let x_prev = &xb[row.start - w..];
                for (((((c, xo), (m, p)), b), cpp), xp) in now[..w]
                    .iter_mut()
                    .zip(&mut xn[..w])
                    .zip(wm[row.clone()].iter().zip(&wp[row.clone()]))
                    .zip(&rhs[row.clone()])
                    .zip(cp_prev)
                    .zip(x_prev)
                {
                    let (m, p) = (*m as f64, *p as f64);
                    let sub = -a * m;
                    let d = 1.0 + a * (m + p) - sub * cpp;
                    *c = -a * p / d;
                    *xo = (b - sub * xp) / d;
                }
            }
            // Back substitution up the columns.
            for r in (0..h.saturating_sub(1)).rev() {
                let (lo, hi) = x.split_at_mut((r + 1) * w);
                let xr = &mut lo[r * w..];
                for ((xv, c), xn) in xr.iter_mut().zip(&cp[r * w..(r + 1) * w]).zip(&hi[..w]) {
                    *xv -= c * xn;
                }
            }
        }
    }
}

/// Thomas' algorithm on one line: b = 1 + a (w_m + w_p), sub = −a w_m,
/// sup = −a w_p (a diagonally dominant system: no pivoting needed).
fn thomas_row(wm: &[f32], wp: &[f32], a: f64, rhs: &[f64], cp: &mut [f64], x: &mut [f64]) {
    let n = x.len();
    let (mut c_prev, mut x_prev) = (0.0f64, 0.0f64);
    for i in 0..n {
        let (m, p) = (wm[i] as f64, wp[i] as f64);
        let sub = -a * m;
        let d = 1.0 + a * (m + p) - sub * c_prev;
        c_prev = -a * p / d;
        x_prev = (rhs[i] - sub * x_prev) / d;
        cp[i] = c_prev;
        x[i] = x_prev;
    }
    for i in (0..n.saturating_sub(1)).rev() {
        x[i] -= cp[i] * x[i + 1];
    }
}
