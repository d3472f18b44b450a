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
    /// Right-hand sides.
    rhs: Vec<f64>,
    /// The field between the two halves of a step.
    x: Vec<f64>,
    /// The elimination of (I − a L_x) and (I − a L_y), kept while `a`
    /// stays (every step of a prediction but the last, shortened one: the
    /// Rannacher half steps and the ADI halves share Δt/2).
    factors: [Factor; 2],
}

/// Thomas' forward elimination of one axis' systems, which depends only on
/// the domain and `a`: the modified super-diagonal c'ᵢ and 1/denominatorᵢ.
#[derive(Debug, Default, Clone)]
struct Factor {
    a: f64,
    cp: Vec<f64>,
    inv: Vec<f64>,
}

impl Factor {
    fn ensure(&mut self, dom: &Domain, axis: Axis, a: f64) {
        let n = dom.width * dom.height;
        if self.a == a && self.cp.len() == n {
            return;
        }
        self.a = a;
        self.cp.resize(n, 0.0);
        self.inv.resize(n, 0.0);
        let (wm, wp, stride) = weights(dom, axis);
        for i in 0..n {
            let (m, p) = (wm[i] as f64, wp[i] as f64);
            // The previous cell on the line; none at its start (weight 0).
            let c_prev = if m != 0.0 && i >= stride {
                self.cp[i - stride]
            } else {
                0.0
            };
            let d = 1.0 + a * (m + p) + a * m * c_prev;
            self.inv[i] = 1.0 / d;
            self.cp[i] = -a * p / d;
        }
    }
}

/// The minus and plus weights of `axis` and the index step along it.
fn weights(dom: &Domain, axis: Axis) -> (&[f32], &[f32], usize) {
    match axis {
        Axis::X => (&dom.w[0], &dom.w[1], 1),
        Axis::Y => (&dom.w[2], &dom.w[3], dom.width),
    }
}

/// Which axis an operation runs along.
#[derive(Debug, Clone, Copy)]
enum Axis {
    X,
    Y,
}

impl Lines {
    /// Takes `u` as the field to step (kept in f64 between steps).
    pub fn load(&mut self, u: &[f32]) {
        self.rhs.resize(u.len(), 0.0);
        self.x.clear();
        self.x.extend(u.iter().map(|v| *v as f64));
    }

    /// Writes the field into `u`.
    pub fn store(&self, u: &mut [f32]) {
        for (o, v) in u.iter_mut().zip(&self.x) {
            *o = *v as f32;
        }
    }

    /// One implicit Euler step of `dt` of the loaded field.
    pub fn euler(&mut self, dom: &Domain, phys: &Diffusion, dt: f64) {
        let n = dom.width * dom.height;
        if n == 0 || self.x.len() != n {
            return;
        }
        let (ax, ay) = coefficients(phys, dt);
        self.factors[0].ensure(dom, Axis::X, ax);
        self.factors[1].ensure(dom, Axis::Y, ay);
        self.rhs.copy_from_slice(&self.x);
        solve(dom, Axis::X, &self.factors[0], &self.rhs, &mut self.x);
        self.rhs.copy_from_slice(&self.x);
        solve(dom, Axis::Y, &self.factors[1], &self.rhs, &mut self.x);
    }

    /// One Peaceman–Rachford step of `dt` of the loaded field.
    pub fn adi(&mut self, dom: &Domain, phys: &Diffusion, dt: f64) {
        let n = dom.width * dom.height;
        if n == 0 || self.x.len() != n {
            return;
        }
        let (ax, ay) = coefficients(phys, dt / 2.0);
        self.factors[0].ensure(dom, Axis::X, ax);
        self.factors[1].ensure(dom, Axis::Y, ay);
        explicit(dom, Axis::Y, ay, &self.x, &mut self.rhs);
        solve(dom, Axis::X, &self.factors[0], &self.rhs, &mut self.x);
        explicit(dom, Axis::X, ax, &self.x, &mut self.rhs);
        solve(dom, Axis::Y, &self.factors[1], &self.rhs, &mut self.x);
    }
}

/// d Δt / Δx² per axis.
fn coefficients(phys: &Diffusion, dt: f64) -> (f64, f64) {
    let h2 = phys.cell_m * phys.cell_m;
    (dt * phys.d_x / h2, dt * phys.d_y / h2)
}

/// `out = u + a L_axis u`.
#[multiversion::multiversion(targets("x86_64+avx2+fma", "x86_64+sse4.1"))]
fn explicit(dom: &Domain, axis: Axis, a: f64, u: &[f64], out: &mut [f64]) {
    let n = dom.width * dom.height;
    let (wm, wp, stride) = weights(dom, axis);
    if n <= 2 * stride {
        // Too small for the shifted slices: weights 0 off the grid.
        for i in 0..n {
            let x = u[i];
            let m = if i >= stride { u[i - stride] } else { x };
            let p = if i + stride < n { u[i + stride] } else { x };
            out[i] = x + a * (wm[i] as f64 * (m - x) + wp[i] as f64 * (p - x));
        }
        return;
    }
    // The first and last `stride` cells have a neighbour off the grid on
    // one side, whose weight is 0: read the cell itself there.
    let inner = stride..n - stride;
    for i in (0..stride).chain(n - stride..n) {
        let x = u[i];
        let m = if i >= stride { u[i - stride] } else { x };
        let p = if i + stride < n { u[i + stride] } else { x };
        out[i] = x + a * (wm[i] as f64 * (m - x) + wp[i] as f64 * (p - x));
    }
    let (um, uc, up) = (&u[..n - 2 * stride], &u[inner.clone()], &u[2 * stride..]);
    let (wmi, wpi) = (&wm[inner.clone()], &wp[inner.clone()]);
    let o = &mut out[inner];
    for k in 0..o.len() {
        let x = uc[k];
        o[k] = x + a * (wmi[k] as f64 * (um[k] - x) + wpi[k] as f64 * (up[k] - x));
    }
}

/// Solves (I − a L_axis) x = rhs into `x` with the elimination `f`: rows
/// four at a time (four independent recurrences keep the multiplier busy
/// where one would wait on the last), columns all at once, row after row.
#[multiversion::multiversion(targets("x86_64+avx2+fma", "x86_64+sse4.1"))]
fn solve(dom: &Domain, axis: Axis, f: &Factor, rhs: &[f64], x: &mut [f64]) {
    let (w, h) = (dom.width, dom.height);
    let a = f.a;
    let (wm, _, _) = weights(dom, axis);
    match axis {
        Axis::X => {
            let mut r = 0;
            while r < h {
                let k = (h - r).min(4);
                let base: [usize; 4] = std::array::from_fn(|j| (r + j.min(k - 1)) * w);
                let mut y = [0.0f64; 4];
                for c in 0..w {
                    for j in 0..k {
                        let i = base[j] + c;
                        // y_i = (rhs_i − sub_i y_{i−1}) / d_i, sub = −a w_m.
                        y[j] = (rhs[i] + a * wm[i] as f64 * y[j]) * f.inv[i];
                        x[i] = y[j];
                    }
                }
                for c in (0..w.saturating_sub(1)).rev() {
                    for b in base.iter().take(k) {
                        let i = b + c;
                        x[i] -= f.cp[i] * x[i + 1];
                    }
                }
                r += k;
            }
        }
        Axis::Y => {
            for r in 0..h {
                let row = r * w..(r + 1) * w;
                if r == 0 {
                    for i in row {
                        x[i] = rhs[i] * f.inv[i];
                    }
                    continue;
                }
                let (before, now) = x.split_at_mut(row.start);
                let prev = &before[row.start - w..];
                let now = &mut now[..w];
                let (rh, wmr, inv) = (&rhs[row.clone()], &wm[row.clone()], &f.inv[row]);
                for c in 0..w {
                    now[c] = (rh[c] + a * wmr[c] as f64 * prev[c]) * inv[c];
                }
            }
            for r in (0..h.saturating_sub(1)).rev() {
                let (lo, hi) = x.split_at_mut((r + 1) * w);
                let xr = &mut lo[r * w..];
                let cp = &f.cp[r * w..(r + 1) * w];
                for c in 0..w {
                    xr[c] -= cp[c] * hi[c];
                }
            }
        }
    }
}
