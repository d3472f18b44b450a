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
/// than the radius between two grids.
pub fn match_ids(
    earlier: &[(u64, [f64; 2])],
    found: &[[f64; 2]],
    radius_m: f64,
    next_id: &mut u64,
) -> Vec<u64> {
    let mut taken = vec![false; earlier.len()];
    found
        .iter()
        .map(|p| {
            let nearest = earlier
                .iter()
                .enumerate()
                .filter(|(k, _)| !taken[*k])
                .map(|(k, (_, q))| (k, (q[0] - p[0]).hypot(q[1] - p[1])))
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
