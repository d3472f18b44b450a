//! Gas concentrations: a 2D advection-diffusion model of the scenario's
//! gas sources over the floor plan (the seeds name gas sensing as a
//! low-level monitor but give no dispersion model; this one is ours):
//!
//! ∂c/∂t + v·∇c = D ∇²c − k c + Σ qᵢ δ(x − xᵢ)
//!
//! with c in ppm, v the draught (`wind_mps`), D the diffusivity, k the
//! ventilation loss and qᵢ the sources in ppm·m²/s (`[gas_model]`). Finite
//! volumes on a square grid, explicit time steps within the stability
//! limits, upwind advection. Walls are closed faces (no flux across them),
//! as is the grid's edge, so without loss the gas's total is exactly what
//! the sources emitted. Boxes do not block: the gas is taken at breathing
//! height, above the furniture.

use super::scenario::Scenario;
use super::sensors::segments_cross;

/// The concentration fields of every species, at time `t_s`.
#[derive(Debug, Clone)]
pub struct GasField {
    /// Simulated time, s.
    pub t_s: f64,
    /// Grid origin (the corner of cell (0, 0)).
    pub origin: [f64; 2],
    /// Cell size, m.
    pub cell_m: f64,
    /// Columns (x).
    pub nx: usize,
    /// Rows (y).
    pub ny: usize,
    /// Species names, in the order of `c`.
    pub species: Vec<String>,
    /// Per species, ppm per cell, row-major (y then x).
    pub c: Vec<Vec<f64>>,
    /// Per source: species index and cell index.
    sources: Vec<(usize, usize, f64, f64)>,
    /// Open face between cell i and i + 1 (x), and i and i + nx (y).
    open_x: Vec<bool>,
    open_y: Vec<bool>,
    d: f64,
    v: [f64; 2],
    k: f64,
    next: Vec<f64>,
}

impl GasField {
    /// An empty field over the scenario's floor plan (its walls' bounding
    /// box, or the sources' with a margin when there are no walls).
    pub fn new(s: &Scenario) -> GasField {
        let m = &s.gas_model;
        let pts = s
            .walls
            .iter()
            .flat_map(|w| [w.from, w.to])
            .chain(s.gas.iter().map(|g| g.position));
        let (mut lo, mut hi) = ([f64::MAX; 2], [f64::MIN; 2]);
        for p in pts {
            for k in 0..2 {
                lo[k] = lo[k].min(p[k]);
                hi[k] = hi[k].max(p[k]);
            }
        }
        if lo[0] > hi[0] {
            (lo, hi) = ([0.0; 2], [1.0; 2]);
        }
        let h = m.cell_m;
        let nx = (((hi[0] - lo[0]) / h).ceil() as usize).max(1);
        let ny = (((hi[1] - lo[1]) / h).ceil() as usize).max(1);
        let center =
            |i: usize, j: usize| [lo[0] + (i as f64 + 0.5) * h, lo[1] + (j as f64 + 0.5) * h];
        let blocked =
            |a: [f64; 2], b: [f64; 2]| s.walls.iter().any(|w| segments_cross(a, b, w.from, w.to));
        let mut open_x = vec![false; nx * ny];
        let mut open_y = vec![false; nx * ny];
        for j in 0..ny {
            for i in 0..nx {
                if i + 1 < nx {
                    open_x[j * nx + i] = !blocked(center(i, j), center(i + 1, j));
                }
                if j + 1 < ny {
                    open_y[j * nx + i] = !blocked(center(i, j), center(i, j + 1));
                }
            }
        }
        let mut species: Vec<String> = Vec::new();
        let mut sources = Vec::new();
        for g in &s.gas {
            let sp = match species.iter().position(|x| *x == g.species) {
                Some(i) => i,
                None => {
                    species.push(g.species.clone());
                    species.len() - 1
                }
            };
            let i = (((g.position[0] - lo[0]) / h) as usize).min(nx - 1);
            let j = (((g.position[1] - lo[1]) / h) as usize).min(ny - 1);
            sources.push((sp, j * nx + i, g.rate, g.start_s));
        }
        GasField {
            t_s: 0.0,
            origin: lo,
            cell_m: h,
            nx,
            ny,
            c: vec![vec![0.0; nx * ny]; species.len()],
            species,
            sources,
            open_x,
            open_y,
            d: m.diffusivity_m2_s,
            v: m.wind_mps,
            k: m.decay_per_s,
            next: vec![0.0; nx * ny],
        }
    }

    /// The largest stable explicit step: diffusion (D dt / h² ≤ 1/4 in
    /// 2D) and advection (|v| dt / h ≤ 1), with a safety factor.
    fn max_dt(&self) -> f64 {
        let h = self.cell_m;
        let mut dt = f64::INFINITY;
        if self.d > 0.0 {
            dt = dt.min(h * h / (4.0 * self.d));
        }
        let speed = self.v[0].abs() + self.v[1].abs();
        if speed > 0.0 {
            dt = dt.min(h / speed);
        }
        if self.k > 0.0 {
            dt = dt.min(1.0 / self.k);
        }
        (0.9 * dt).min(1.0)
    }

    /// Ends every release now (the field goes on spreading, draught and
    /// loss unchanged): a what-if for comparing with a model that has no
    /// sources, as the deliverable's diffusion prediction.
    pub fn stop_sources(&mut self) {
        self.sources.clear();
    }

    /// Advances the fields to time `t_s` (no-op if already past it).
    pub fn advance_to(&mut self, t_s: f64) {
        let max_dt = self.max_dt();
        while self.t_s < t_s - 1e-12 {
            let dt = (t_s - self.t_s).min(max_dt);
            self.step(dt);
        }
    }

    fn step(&mut self, dt: f64) {
        let (nx, ny, h) = (self.nx, self.ny, self.cell_m);
        let (dif, k) = (self.d * dt / (h * h), self.k * dt);
        let (cx, cy) = (self.v[0] * dt / h, self.v[1] * dt / h);
        for sp in 0..self.c.len() {
            let c = &self.c[sp];
            self.next.copy_from_slice(c);
            // Fluxes across every open face (conservative: what leaves one
            // cell enters its neighbour).
            for j in 0..ny {
                for i in 0..nx {
                    let a = j * nx + i;
                    for (b, open, courant) in [
                        (a + 1, i + 1 < nx && self.open_x[a], cx),
                        (a + nx, j + 1 < ny && self.open_y[a], cy),
                    ] {
                        if !open {
                            continue;
                        }
                        let upwind = if courant >= 0.0 { c[a] } else { c[b] };
                        let flux = dif * (c[a] - c[b]) + courant * upwind;
                        self.next[a] -= flux;
                        self.next[b] += flux;
                    }
                }
            }
            let c = &mut self.c[sp];
            for (x, n) in c.iter_mut().zip(&self.next) {
                *x = n * (1.0 - k);
            }
            for &(s, cell, rate, start) in &self.sources {
                // Seconds of this step during which the source emitted.
                let on = (self.t_s + dt - start.max(self.t_s)).clamp(0.0, dt);
                if s == sp && on > 0.0 {
                    c[cell] += rate * on / (h * h);
                }
            }
        }
        self.t_s += dt;
    }

    /// Concentration of `species` at (x, y), ppm (the cell's value; 0 for
    /// an unknown species or outside the grid).
    pub fn ppm(&self, species: &str, x: f64, y: f64) -> f64 {
        let Some(sp) = self.species.iter().position(|s| s == species) else {
            return 0.0;
        };
        let (fx, fy) = (
            (x - self.origin[0]) / self.cell_m,
            (y - self.origin[1]) / self.cell_m,
        );
        if fx < 0.0 || fy < 0.0 || fx >= self.nx as f64 || fy >= self.ny as f64 {
            return 0.0;
        }
        self.c[sp][fy as usize * self.nx + fx as usize]
    }

    /// Total amount of `species` in the field, ppm·m².
    pub fn total(&self, species: &str) -> f64 {
        self.species
            .iter()
            .position(|s| s == species)
            .map_or(0.0, |sp| {
                self.c[sp].iter().sum::<f64>() * self.cell_m * self.cell_m
            })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Two rooms side by side: a closed wall between them, or one with a
    /// 1 m gap.
    fn rooms(gap: bool, wind: [f64; 2], decay: f64) -> Scenario {
        let middle = if gap {
            "{ from = [5, 0], to = [5, 2] }, { from = [5, 3], to = [5, 5] }"
        } else {
            "{ from = [5, 0], to = [5, 5] }"
        };
        toml::from_str(&format!(
            r#"
name = "rooms"
walls = [ {{ from = [0, 0], to = [10, 0] }}, {{ from = [10, 0], to = [10, 5] }},
          {{ from = [10, 5], to = [0, 5] }}, {{ from = [0, 5], to = [0, 0] }}, {middle} ]
gas = [ {{ species = "CO", position = [2.5, 2.5], rate = 10.0, start_s = 1.0 }} ]
gas_model = {{ wind_mps = [{}, {}], decay_per_s = {decay} }}
[robot]
waypoints = [[1, 1]]
speed_mps = 0
"#,
            wind[0], wind[1]
        ))
        .unwrap()
    }

    #[test]
    fn walls_hold_the_gas_and_nothing_is_lost() {
        let mut g = GasField::new(&rooms(false, [0.0, 0.0], 0.0));
        g.advance_to(61.0);
        // 60 s of 10 ppm·m²/s, all of it still there.
        assert!((g.total("CO") - 600.0).abs() < 1e-6, "{}", g.total("CO"));
        assert!(g.ppm("CO", 2.5, 2.5) > g.ppm("CO", 4.5, 2.5));
        assert!(g.ppm("CO", 4.5, 2.5) > 1.0, "it spreads");
        assert_eq!(g.ppm("CO", 5.5, 2.5), 0.0, "the closed wall holds it");
        // With a gap, it reaches the second room.
        let mut g = GasField::new(&rooms(true, [0.0, 0.0], 0.0));
        g.advance_to(61.0);
        assert!((g.total("CO") - 600.0).abs() < 1e-6);
        assert!(g.ppm("CO", 5.5, 2.5) > 0.1, "{}", g.ppm("CO", 5.5, 2.5));
        assert!(g.ppm("CO", 7.0, 2.5) < g.ppm("CO", 5.5, 2.5));
    }

    #[test]
    fn the_draught_carries_it_and_ventilation_removes_it() {
        let mut still = GasField::new(&rooms(false, [0.0, 0.0], 0.0));
        let mut windy = GasField::new(&rooms(false, [0.05, 0.0], 0.0));
        still.advance_to(40.0);
        windy.advance_to(40.0);
        let (down, up) = (windy.ppm("CO", 4.0, 2.5), windy.ppm("CO", 1.0, 2.5));
        assert!(down > 1.5 * up, "downwind {down} vs upwind {up}");
        // Cells 1.5 m either side of the source's cell.
        let s = (still.ppm("CO", 4.1, 2.6), still.ppm("CO", 1.1, 2.6));
        assert!(
            (s.0 - s.1).abs() < 0.1 * s.0,
            "symmetric without wind: {s:?}"
        );
        // Nothing before the source starts; loss with ventilation.
        let mut g = GasField::new(&rooms(false, [0.0, 0.0], 0.01));
        g.advance_to(1.0);
        assert_eq!(g.total("CO"), 0.0);
        g.advance_to(61.0);
        let t = g.total("CO");
        assert!(t < 600.0 * 0.9 && t > 600.0 * 0.6, "{t}");
    }
}
