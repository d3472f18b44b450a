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

use super::{Diffusion, Domain};

/// One explicit step of `dt` s from `u` into `out` (occupied cells: 0).
/// Unguarded: the caller keeps `dt` under [`Diffusion::stable_dt`].
pub fn step(dom: &Domain, phys: &Diffusion, dt: f64, u: &[f32], out: &mut [f32]) {
    let (w, h) = (dom.width, dom.height);
    if w == 0 || h == 0 || u.len() < w * h || out.len() < w * h {
        return;
    }
    let h2 = phys.cell_m * phys.cell_m;
    let (ax, ay) = ((dt * phys.d_x / h2) as f32, (dt * phys.d_y / h2) as f32);
    let [wl, wr, wd, wu] = &dom.w;
    for r in 0..h {
        let row = r * w..(r + 1) * w;
        let c = &u[row.clone()];
        // A missing row's weight is 0; any row of the right length does.
        let dn = if r > 0 { &u[row.start - w..row.start] } else { c };
        let up = if r + 1 < h { &u[row.end..row.end + w] } else { c };
        let o = &mut out[row.clone()];
        let (wl, wr, wd, wu) = (&wl[row.clone()], &wr[row.clone()], &wd[row.clone()], &wu[row]);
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
