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
/// Unguarded: the caller keeps `dt` under [`Diffusion::stable_dt`].
pub fn step(dom: &Domain, phys: &Diffusion, dt: f64, u: &[f32], out: &mut [f32]) {
    let (w, h) = (dom.width, dom.height);
    if w == 0 || h == 0 || u.len() < w * h || out.len() < w * h {
        return;
    }
    let h2 = phys.cell_m * phys.cell_m;
    let (ax, ay) = ((dt * phys.d_x / h2) as f32, (dt * phys.d_y / h2) as f32);
    if dom.rule == EndNode::Flux && w >= 3 {
        return step_flux(dom, ax, ay, u, out);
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

/// The zero-flux rule's step: a neighbour's weight is its mask value (1
/// free, 0 occupied; off the grid 0), and the cell's own mask zeroes an
/// occupied cell, so the loop reads the field and one mask.
#[multiversion::multiversion(targets("x86_64+avx2+fma", "x86_64+sse4.1"))]
fn step_flux(dom: &Domain, ax: f32, ay: f32, u: &[f32], out: &mut [f32]) {
    let (w, h) = (dom.width, dom.height);
    let m = &dom.mask;
    let zero = vec![0.0f32; w];
    for r in 0..h {
        let row = r * w..(r + 1) * w;
        let c = &u[row.clone()];
        let mc = &m[row.clone()];
        // Off the grid: weight 0 (the value read there does not matter).
        let (dn, mdn) = if r > 0 {
            (&u[row.start - w..row.start], &m[row.start - w..row.start])
        } else {
            (c, &zero[..])
        };
        let (up, mup) = if r + 1 < h {
            (&u[row.end..row.end + w], &m[row.end..row.end + w])
        } else {
            (c, &zero[..])
        };
        let o = &mut out[row];
        let cell = |k: usize, left: f32, ml: f32, right: f32, mr: f32| {
            let x = c[k];
            mc[k]
                * (x + ax * (ml * (left - x) + mr * (right - x))
                    + ay * (mdn[k] * (dn[k] - x) + mup[k] * (up[k] - x)))
        };
        // Three shifted slices rather than windows: plain loads the
        // vectoriser turns into unaligned vector loads.
        let n = w - 2;
        let (cl, cm, cr) = (&c[..n], &c[1..n + 1], &c[2..]);
        let (ml, mm, mr) = (&mc[..n], &mc[1..n + 1], &mc[2..]);
        let (dn, mdn_, up, mup_) = (&dn[1..n + 1], &mdn[1..n + 1], &up[1..n + 1], &mup[1..n + 1]);
        let o_in = &mut o[1..n + 1];
        for k in 0..n {
            let x = cm[k];
            o_in[k] = mm[k]
                * (x + ax * (ml[k] * (cl[k] - x) + mr[k] * (cr[k] - x))
                    + ay * (mdn_[k] * (dn[k] - x) + mup_[k] * (up[k] - x)));
        }
        o[0] = cell(0, c[0], 0.0, c[1], mc[1]);
        o[w - 1] = cell(w - 1, c[w - 2], mc[w - 2], c[w - 1], 0.0);
    }
}
