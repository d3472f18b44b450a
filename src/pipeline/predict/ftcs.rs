//! The deliverable's explicit scheme (§3.4, the two-dimensional central
//! version):
//!
//!   (U^{t+1}_{i,j} − U^t_{i,j}) / Δt
//!       = d_x (U_{i+1,j} − 2U_{i,j} + U_{i−1,j}) / Δx²
//!       + d_y (U_{i,j+1} − 2U_{i,j} + U_{i,j−1}) / Δy²,
//!
//! written as the weighted sum w_l (U_{i−1} − U_i) + w_r (U_{i+1} − U_i)
//! per axis, the weights (1 in free space, 0 or 2 at an end node: see
//! [`super::Domain`]) carrying the end-node rule, so one loop with no
//! branch covers every cell. Stable for Δt ≤ 1 / (2 (d_x/Δx² + d_y/Δy²)).

use super::{Diffusion, Domain, EndNode};

/// One explicit step of `dt` s from `u` into `out` (occupied cells: 0).
/// Unguarded: the caller keeps `dt` under [`Diffusion::stable_dt`]. With
/// the zero-flux rule it prepares a [`FluxStep`] each call; a loop of
/// steps of one size should keep one.
pub fn step(dom: &Domain, phys: &Diffusion, dt: f64, u: &[f32], out: &mut [f32]) {
    let (w, h) = (dom.width, dom.height);
    if w == 0 || h == 0 || u.len() < w * h || out.len() < w * h {
        return;
    }
    let h2 = phys.cell_m * phys.cell_m;
    let (ax, ay) = ((dt * phys.d_x / h2) as f32, (dt * phys.d_y / h2) as f32);
    if dom.rule == EndNode::Flux && w >= 3 {
        // Occupied cells must hold 0 for the prepared step; a caller's
        // field may not, so it is tidied first (the prediction's always is).
        let step = FluxStep::new(dom, phys, dt);
        if u.iter().zip(&dom.free).all(|(v, f)| *f || *v == 0.0) {
            step.step(dom, u, out);
        } else {
            let tidy: Vec<f32> = u
                .iter()
                .zip(&dom.free)
                .map(|(v, f)| if *f { *v } else { 0.0 })
                .collect();
            step.step(dom, &tidy, out);
        }
        return;
    }
    let [wl, wr, wd, wu] = &dom.w;
    for r in 0..h {
        let row = r * w..(r + 1) * w;
        let c = &u[row.clone()];
        // A missing row's weight is 0; any row of the right length does.
        let dn = if r > 0 {
            &u[row.start - w..row.start]
        } else {
            c
        };
        let up = if r + 1 < h {
            &u[row.end..row.end + w]
        } else {
            c
        };
        let o = &mut out[row.clone()];
        let (wl, wr, wd, wu) = (
            &wl[row.clone()],
            &wr[row.clone()],
            &wd[row.clone()],
            &wu[row],
        );
        // The cells with both x neighbours on the row, in one
        // vectorisable loop; the first and the last below.
        let cell = |k: usize, left: f32, right: f32| {
            let x = c[k];
            x + ax * (wl[k] * (left - x) + wr[k] * (right - x))
                + ay * (wd[k] * (dn[k] - x) + wu[k] * (up[k] - x))
        };
        if w >= 3 {
            let inner = o[1..w - 1]
                .iter_mut()
                .zip(c.windows(3))
                .zip(&wl[1..w - 1])
                .zip(&wr[1..w - 1])
                .zip(&wd[1..w - 1])
                .zip(&wu[1..w - 1])
                .zip(&dn[1..w - 1])
                .zip(&up[1..w - 1]);
            for (((((((o, win), l), rr), d), uu), dv), uv) in inner {
                let x = win[1];
                *o = x
                    + ax * (l * (win[0] - x) + rr * (win[2] - x))
                    + ay * (d * (dv - x) + uu * (uv - x));
            }
        }
        o[0] = cell(0, c[0], c[1.min(w - 1)]);
        if w > 1 {
            o[w - 1] = cell(w - 1, c[w - 2], c[w - 1]);
        }
    }
    for (o, f) in out.iter_mut().zip(&dom.free) {
        if !f {
            *o = 0.0;
        }
    }
}

/// The zero-flux rule's step for one step size, prepared. Occupied cells
/// hold 0 (the prediction keeps them so: they hold no quantity), and off
/// the grid counts as 0 too, so a free cell's
/// Σ m_n (u_n − u) = Σ u_n − k u, k its free neighbours on the axis; with
/// its mask m (1 free, 0 occupied),
///
///   u' = m (u + a_x (u_W + u_E − k_x u) + a_y (u_S + u_N − k_y u))
///      = c u + m (a_x (u_W + u_E) + a_y (u_S + u_N)),
///   c = m (1 − a_x k_x − a_y k_y),  a = d Δt / Δx²,
///
/// the same update as the weighted form with a third of its arithmetic:
/// per cell two sums, then c and m.
#[derive(Debug, Clone)]
pub struct FluxStep {
    ax: f32,
    ay: f32,
    c: Vec<f32>,
}

impl FluxStep {
    /// The coefficients of a step of `dt` s on `dom` (zero-flux rule).
    pub fn new(dom: &Domain, phys: &Diffusion, dt: f64) -> FluxStep {
        let (w, h) = (dom.width, dom.height);
        let h2 = phys.cell_m * phys.cell_m;
        let (ax, ay) = ((dt * phys.d_x / h2) as f32, (dt * phys.d_y / h2) as f32);
        let m = &dom.free;
        let at = |c: i64, r: i64| -> f32 {
            if c < 0 || r < 0 || c as usize >= w || r as usize >= h {
                0.0
            } else {
                f32::from(u8::from(m[r as usize * w + c as usize]))
            }
        };
        let c = (0..w * h)
            .map(|i| {
                let (x, y) = ((i % w) as i64, (i / w) as i64);
                let kx = at(x - 1, y) + at(x + 1, y);
                let ky = at(x, y - 1) + at(x, y + 1);
                f32::from(u8::from(m[i])) * (1.0 - ax * kx - ay * ky)
            })
            .collect();
        FluxStep { ax, ay, c }
    }

    /// One step from `u` (occupied cells 0) into `out`.
    pub fn step(&self, dom: &Domain, u: &[f32], out: &mut [f32]) {
        let n = dom.width * dom.height;
        if dom.width < 3 || u.len() < n || out.len() < n || self.c.len() < n {
            return;
        }
        flux_rows(
            dom.width, dom.height, &dom.free, &self.c, self.ax, self.ay, u, out,
        );
    }
}

#[allow(clippy::too_many_arguments)]
#[multiversion::multiversion(targets("x86_64+avx2+fma", "x86_64+sse4.1"))]
fn flux_rows(
    w: usize,
    h: usize,
    m: &[bool],
    coef: &[f32],
    ax: f32,
    ay: f32,
    u: &[f32],
    out: &mut [f32],
) {
    let zero = vec![0.0f32; w];
    for r in 0..h {
        let row = r * w..(r + 1) * w;
        let c = &u[row.clone()];
        let (mc, kc) = (&m[row.clone()], &coef[row.clone()]);
        // Off the grid: 0, as an occupied cell.
        let dn = if r > 0 {
            &u[row.start - w..row.start]
        } else {
            &zero[..]
        };
        let up = if r + 1 < h {
            &u[row.end..row.end + w]
        } else {
            &zero[..]
        };
        let o = &mut out[row];
        let f = |b: bool| f32::from(u8::from(b));
        let cell = |k: usize, left: f32, right: f32| {
            kc[k] * c[k] + f(mc[k]) * (ax * (left + right) + ay * (dn[k] + up[k]))
        };
        // Three shifted slices rather than windows: plain loads the
        // vectoriser turns into unaligned vector loads.
        let n = w - 2;
        let (cl, cm, cr) = (&c[..n], &c[1..n + 1], &c[2..]);
        let (mm, km) = (&mc[1..n + 1], &kc[1..n + 1]);
        let (dn_, up_) = (&dn[1..n + 1], &up[1..n + 1]);
        let o_in = &mut o[1..n + 1];
        for k in 0..n {
            o_in[k] = km[k] * cm[k] + f(mm[k]) * (ax * (cl[k] + cr[k]) + ay * (dn_[k] + up_[k]));
        }
        o[0] = cell(0, 0.0, c[1]);
        o[w - 1] = cell(w - 1, c[w - 2], 0.0);
    }
}
