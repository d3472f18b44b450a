//! Connected regions of a grid and ids that persist from one grid to the
//! next: the hotspot layer's hot objects ([`super::hotspots`]) and the
//! prediction's threshold crossings (`crate::pipeline::predict::regions`)
//! are both "the 8-connected cells that satisfy a test, one hazard each,
//! with the id of the nearest earlier region".

/// Flood-fill scratch, kept between grids so that labelling allocates
/// nothing once warm.
#[derive(Debug, Clone, Default)]
pub struct Labeler {
    seen: Vec<bool>,
    stack: Vec<usize>,
    cells: Vec<usize>,
}

impl Labeler {
    /// Calls `region` with the cell indices (row-major, `width` per row)
    /// of each 8-connected region of the cells where `member` holds, in
    /// the order of their first cell.
    pub fn each_region(
        &mut self,
        width: usize,
        height: usize,
        member: impl Fn(usize) -> bool,
        mut region: impl FnMut(&[usize]),
    ) {
        let n = width * height;
        self.seen.clear();
        self.seen.resize(n, false);
        for start in 0..n {
            if self.seen[start] || !member(start) {
                continue;
            }
            self.seen[start] = true;
            self.stack.clear();
            self.stack.push(start);
            self.cells.clear();
            while let Some(i) = self.stack.pop() {
                self.cells.push(i);
                let (c, r) = ((i % width) as i64, (i / width) as i64);
                for dr in -1i64..=1 {
                    for dc in -1i64..=1 {
                        let (cc, rr) = (c + dc, r + dr);
                        if cc < 0 || rr < 0 || cc as usize >= width || rr as usize >= height {
                            continue;
                        }
                        let j = rr as usize * width + cc as usize;
                        if !self.seen[j] && member(j) {
                            self.seen[j] = true;
                            self.stack.push(j);
                        }
                    }
                }
            }
            region(&self.cells);
        }
    }
}

/// Ids for `found` (positions, most important first): each takes the id
/// of the nearest earlier region (`earlier`: id and position) within
/// `radius_m` that no more important one took, or a new id from
/// `next_id`. So one physical thing keeps its id while it moves less
/// than the radius between two grids. The earlier regions are bucketed
/// by the radius, so each region looks at its neighbourhood only: a long
/// mission's map holds thousands of hot regions, and comparing each with
/// each took seconds an update.
pub fn match_ids(
    earlier: &[(u64, [f64; 2])],
    found: &[[f64; 2]],
    radius_m: f64,
    next_id: &mut u64,
) -> Vec<u64> {
    let mut taken = vec![false; earlier.len()];
    let mut buckets = Buckets::new(radius_m);
    for (k, (_, q)) in earlier.iter().enumerate() {
        buckets.insert(k, *q);
    }
    let mut near = Vec::new();
    found
        .iter()
        .map(|p| {
            buckets.around(*p, &mut near);
            // In the earlier regions' order, as one scan over them all
            // would meet them: the first of equally near ones wins.
            near.sort_unstable();
            let nearest = near
                .iter()
                .filter(|&&k| !taken[k])
                .map(|&k| {
                    let q = earlier[k].1;
                    (k, (q[0] - p[0]).hypot(q[1] - p[1]))
                })
                .filter(|(_, d)| *d <= radius_m)
                .min_by(|a, b| a.1.total_cmp(&b.1));
            match nearest {
                Some((k, _)) => {
                    taken[k] = true;
                    earlier[k].0
                }
                None => {
                    *next_id += 1;
                    *next_id - 1
                }
            }
        })
        .collect()
}

/// Points (by index) in square buckets of a radius: every point within
/// the radius of another lies in its bucket or one of the eight around.
pub(super) struct Buckets {
    /// Bucket side, metres; `None`: no buckets, every earlier region a
    /// candidate (a radius that is not a positive finite number).
    side: Option<f64>,
    /// The earlier regions (indices) of each bucket.
    map: std::collections::HashMap<(i64, i64), Vec<usize>>,
    /// Candidates for every point: all regions when there are no buckets.
    all: Vec<usize>,
}

impl Buckets {
    /// No points yet, buckets for `radius_m`.
    pub(super) fn new(radius_m: f64) -> Buckets {
        let side = (radius_m.is_finite() && radius_m > 0.0).then_some(radius_m);
        Buckets {
            side,
            map: std::collections::HashMap::new(),
            all: Vec::new(),
        }
    }

    /// Adds point `k` at `q`.
    pub(super) fn insert(&mut self, k: usize, q: [f64; 2]) {
        match self.key(q) {
            Some(key) => self.map.entry(key).or_default().push(k),
            // Without buckets, every one is a candidate; with them, one no
            // bucket holds is at no finite distance from anything.
            None if self.side.is_none() => self.all.push(k),
            None => {}
        }
    }

    /// The bucket of `p`; `None` without buckets or for a position no
    /// bucket holds (not finite: never within the radius of anything).
    fn key(&self, p: [f64; 2]) -> Option<(i64, i64)> {
        let side = self.side?;
        let (x, y) = ((p[0] / side).floor(), (p[1] / side).floor());
        // Well inside i64, so the neighbours' keys cannot overflow.
        let inside = |v: f64| v.is_finite() && v.abs() < 1e15;
        (inside(x) && inside(y)).then_some((x as i64, y as i64))
    }

    /// The points that may lie within the radius of `p`, in any order,
    /// into `out`.
    pub(super) fn around(&self, p: [f64; 2], out: &mut Vec<usize>) {
        out.clear();
        out.extend_from_slice(&self.all);
        if self.side.is_none() {
            return;
        }
        let Some((x, y)) = self.key(p) else {
            return;
        };
        for dy in -1..=1 {
            for dx in -1..=1 {
                if let Some(ks) = self.map.get(&(x + dx, y + dy)) {
                    out.extend_from_slice(ks);
                }
            }
        }
    }
}

/// Uniform numbers in [0, 1) from `seed`, the same on every run: the
/// bucketed matchers' tests draw their cases from it.
#[cfg(test)]
pub(super) fn uniform(mut seed: u64) -> impl FnMut() -> f64 {
    move || {
        seed = seed
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (seed >> 11) as f64 / (1u64 << 53) as f64
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn diagonal_cells_join_and_gaps_split() {
        // 5 × 3: an L of three cells touching diagonally, one lone cell.
        let on = [0usize, 6, 7, 4];
        let mut l = Labeler::default();
        let mut regions = Vec::new();
        l.each_region(
            5,
            3,
            |i| on.contains(&i),
            |cells| {
                let mut c = cells.to_vec();
                c.sort();
                regions.push(c);
            },
        );
        assert_eq!(regions, vec![vec![0, 6, 7], vec![4]]);
    }

    /// Bucketing the earlier regions changes no id: against the scan of
    /// every earlier region for every found one, over random scenes with
    /// ties, regions on bucket edges and far ones.
    #[test]
    fn bucketed_matching_is_the_scan_of_every_region() {
        let brute = |earlier: &[(u64, [f64; 2])], found: &[[f64; 2]], r: f64, next: &mut u64| {
            let mut taken = vec![false; earlier.len()];
            found
                .iter()
                .map(|p| {
                    let nearest = earlier
                        .iter()
                        .enumerate()
                        .filter(|(k, _)| !taken[*k])
                        .map(|(k, (_, q))| (k, (q[0] - p[0]).hypot(q[1] - p[1])))
                        .filter(|(_, d)| *d <= r)
                        .min_by(|a, b| a.1.total_cmp(&b.1));
                    match nearest {
                        Some((k, _)) => {
                            taken[k] = true;
                            earlier[k].0
                        }
                        None => {
                            *next += 1;
                            *next - 1
                        }
                    }
                })
                .collect::<Vec<u64>>()
        };
        let mut rnd = uniform(7);
        for case in 0..200 {
            let r = [0.5, 1.0, 0.25, 0.0, f64::INFINITY][case % 5];
            // On a 0.25 m lattice (ties, bucket edges) or anywhere.
            let mut at = |lattice: bool| {
                let (x, y) = (rnd() * 6.0 - 3.0, rnd() * 6.0 - 3.0);
                if lattice {
                    [(x * 4.0).round() / 4.0, (y * 4.0).round() / 4.0]
                } else {
                    [x, y]
                }
            };
            let lattice = case % 2 == 0;
            let earlier: Vec<(u64, [f64; 2])> =
                (0..40).map(|k| (100 + k as u64, at(lattice))).collect();
            let found: Vec<[f64; 2]> = (0..40).map(|_| at(lattice)).collect();
            let (mut a, mut b) = (1000, 1000);
            assert_eq!(
                match_ids(&earlier, &found, r, &mut a),
                brute(&earlier, &found, r, &mut b),
                "case {case}"
            );
            assert_eq!(a, b);
        }
    }

    #[test]
    fn ids_follow_the_nearest_earlier_region_once() {
        let mut next = 10;
        let earlier = [(3, [0.0, 0.0]), (4, [5.0, 0.0])];
        // Two regions near the first earlier one: the more important
        // keeps its id, the other is new; the far one is new too.
        let ids = match_ids(
            &earlier,
            &[[0.1, 0.0], [0.2, 0.0], [9.0, 9.0]],
            0.5,
            &mut next,
        );
        assert_eq!(ids, vec![3, 10, 11]);
        assert_eq!(next, 12);
    }
}
