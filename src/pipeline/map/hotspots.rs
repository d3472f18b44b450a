//! Remote hotspots from the map's hotspot layer: its connected regions
//! above a probability, each one physical object, with an id kept from
//! one update to the next (nearest earlier region within a radius) so that
//! an operator sees one hazard whose position converges, not a new one
//! per detection. Beyond the paper (its stated future work, see
//! [`super`]).

use super::regions::{Buckets, Labeler, match_ids};
use super::stitch::Stitched;

/// One hot region of the hotspot layer.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct LayerHotspot {
    /// Stable across updates while the region stays within the match
    /// radius of where it was.
    pub id: u64,
    /// Centroid weighted by probability, map frame, metres.
    pub position: [f64; 2],
    /// The highest probability in the region, 0..1.
    pub probability: f32,
    /// The highest temperature the temperature layer holds in the region,
    /// °C, if it observed any of its cells.
    pub celsius: Option<f32>,
    /// Cells in the region.
    pub cells: usize,
}

/// The regions of successive maps, with their ids.
#[derive(Debug, Clone)]
pub struct HotspotRegions {
    /// A cell is hot at or above this probability.
    pub threshold: f32,
    /// A region within this of an earlier one keeps its id, metres.
    pub match_radius_m: f64,
    next_id: u64,
    regions: Vec<LayerHotspot>,
    labeler: Labeler,
}

impl HotspotRegions {
    /// No regions yet.
    pub fn new(threshold: f32, match_radius_m: f64) -> HotspotRegions {
        HotspotRegions {
            threshold,
            match_radius_m,
            next_id: 1,
            regions: Vec::new(),
            labeler: Labeler::default(),
        }
    }

    /// The regions of the last update.
    pub fn regions(&self) -> &[LayerHotspot] {
        &self.regions
    }

    /// Finds the hot regions of `st` (8-connected cells at or above the
    /// threshold) and gives each the id of the nearest earlier region
    /// within the match radius (each earlier id to one region at most,
    /// the hottest first), or a new one.
    pub fn update(&mut self, st: &Stitched) -> &[LayerHotspot] {
        let (Some(hot), temp) = (st.layer("hotspot"), st.layer("temperature")) else {
            self.regions.clear();
            return &self.regions;
        };
        let mut found = Vec::new();
        let threshold = self.threshold;
        self.labeler.each_region(
            st.width,
            st.height,
            |i| hot.value[i] >= threshold,
            |cells| {
                let (mut sw, mut sx, mut sy, mut peak) = (0.0f64, 0.0, 0.0, 0.0f32);
                let mut celsius: Option<f32> = None;
                for &i in cells {
                    let (c, r) = (i % st.width, i / st.width);
                    let p = hot.value[i];
                    let wgt = p as f64;
                    sw += wgt;
                    sx += wgt * (st.origin[0] + (c as f64 + 0.5) * st.cell_m);
                    sy += wgt * (st.origin[1] + (r as f64 + 0.5) * st.cell_m);
                    peak = peak.max(p);
                    if let Some(t) = temp.map(|t| t.value[i]).filter(|t| t.is_finite()) {
                        celsius = Some(celsius.map_or(t, |m: f32| m.max(t)));
                    }
                }
                found.push(LayerHotspot {
                    id: 0,
                    position: [sx / sw, sy / sw],
                    probability: peak,
                    celsius,
                    cells: cells.len(),
                });
            },
        );
        found.sort_by(|a, b| {
            b.probability
                .total_cmp(&a.probability)
                .then(b.cells.cmp(&a.cells))
        });
        let earlier: Vec<(u64, [f64; 2])> =
            self.regions.iter().map(|r| (r.id, r.position)).collect();
        let positions: Vec<[f64; 2]> = found.iter().map(|f| f.position).collect();
        let ids = match_ids(&earlier, &positions, self.match_radius_m, &mut self.next_id);
        for (f, id) in found.iter_mut().zip(ids) {
            f.id = id;
        }
        self.regions = found;
        &self.regions
    }
}

/// Regions (and features, doors) this close are one object, metres.
pub const OBJECT_RADIUS_M: f64 = 1.0;

/// The regions folded into one per object: a region within
/// `within_m` of a hotter (or larger) one joins it (cells summed,
/// the hottest temperature, the cell-weighted centroid, the first one's
/// id). One object seen as two patches (the demo's pile: 24 cells at its
/// top, 13 at its side, 0.7 m apart) is otherwise two detections the
/// tracker takes for one hazard, and its position jumps between them.
pub fn objects(regions: &[LayerHotspot], within_m: f64) -> Vec<LayerHotspot> {
    let mut out: Vec<(LayerHotspot, [f64; 2])> = Vec::new();
    // The leads by bucket, so each region looks at its neighbourhood only
    // (a long mission's layer holds thousands of regions); the first lead
    // within reach joins, as a scan of all of them in order would find.
    let mut leads = Buckets::new(within_m);
    let mut near = Vec::new();
    for r in regions {
        leads.around(r.position, &mut near);
        let first = near
            .iter()
            .copied()
            .filter(|&k| {
                let p = out[k].0.position;
                (p[0] - r.position[0]).hypot(p[1] - r.position[1]) <= within_m
            })
            .min();
        match first.and_then(|k| out.get_mut(k)) {
            Some((lead, sum)) => {
                let n = r.cells as f64;
                sum[0] += r.position[0] * n;
                sum[1] += r.position[1] * n;
                lead.cells += r.cells;
                lead.probability = lead.probability.max(r.probability);
                lead.celsius = match (lead.celsius, r.celsius) {
                    (Some(a), Some(b)) => Some(a.max(b)),
                    (a, b) => a.or(b),
                };
            }
            None => {
                let n = r.cells as f64;
                leads.insert(out.len(), r.position);
                out.push((r.clone(), [r.position[0] * n, r.position[1] * n]));
            }
        }
    }
    out.into_iter()
        .map(|(mut lead, sum)| {
            let n = lead.cells.max(1) as f64;
            lead.position = [sum[0] / n, sum[1] / n];
            lead
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::super::stitch::StitchedLayer;
    use super::*;

    /// A 20 × 20 map of 0.1 m cells with the hotspot probability `p` and
    /// the temperature `t` at the listed cells, nothing elsewhere.
    fn map(cells: &[(usize, usize, f32, f32)], origin: [f64; 2]) -> Stitched {
        let n = 400;
        let mut hot = vec![f32::NAN; n];
        let mut temp = vec![f32::NAN; n];
        for &(c, r, p, t) in cells {
            hot[r * 20 + c] = p;
            temp[r * 20 + c] = t;
        }
        let layer = |name: &str, value: Vec<f32>| StitchedLayer {
            name: name.into(),
            unit: String::new(),
            value,
            count: Vec::new(),
            last_s: Vec::new(),
        };
        Stitched {
            cell_m: 0.1,
            origin,
            width: 20,
            height: 20,
            observations: false,
            layers: vec![layer("temperature", temp), layer("hotspot", hot)],
        }
    }

    #[test]
    fn one_object_is_one_region_with_an_id_that_stays() {
        let mut regions = HotspotRegions::new(0.5, 0.5);
        // A 2 × 2 hot object (a diagonal neighbour included), a cool cell
        // beside it, and a second object far away.
        let cells = [
            (3, 3, 0.9, 250.0),
            (4, 3, 0.8, 240.0),
            (3, 4, 0.7, 200.0),
            (4, 5, 0.6, 150.0),
            (6, 6, 0.2, 30.0),
            (15, 15, 0.95, 120.0),
        ];
        let first = regions.update(&map(&cells, [0.0, 0.0])).to_vec();
        assert_eq!(first.len(), 2, "{first:?}");
        let obj = first.iter().find(|r| r.cells == 4).expect("the object");
        assert_eq!(obj.celsius, Some(250.0));
        assert!((obj.probability - 0.9).abs() < 1e-6);
        assert!((obj.position[0] - 0.41).abs() < 0.05 && (obj.position[1] - 0.41).abs() < 0.05);
        assert_ne!(first[0].id, first[1].id);
        // The next map: a loop closure shifted everything by 0.2 m, and
        // one object cooled away.
        let shifted = regions.update(&map(&cells[..4], [0.2, 0.0])).to_vec();
        assert_eq!(shifted.len(), 1);
        assert_eq!(shifted[0].id, obj.id);
        // It comes back: the old id is not reused, a new one is given.
        let back = regions.update(&map(&cells, [0.2, 0.0])).to_vec();
        let far = back.iter().find(|r| r.cells == 1).expect("far object");
        assert!(first.iter().all(|r| r.id != far.id));
        assert!(back.iter().any(|r| r.id == obj.id));
    }

    fn region(id: u64, at: [f64; 2], cells: usize, celsius: f32) -> LayerHotspot {
        LayerHotspot {
            id,
            position: at,
            probability: 0.99,
            celsius: Some(celsius),
            cells,
        }
    }

    #[test]
    fn two_patches_of_one_object_are_one_region_and_far_ones_stay_apart() {
        // The demo's pile as the map sees it, and the door 1.5 m away.
        let merged = objects(
            &[
                region(2, [7.95, 4.40], 24, 70.0),
                region(3, [7.27, 4.23], 13, 68.0),
                region(1, [7.90, 3.00], 45, 327.0),
            ],
            1.0,
        );
        assert_eq!(merged.len(), 2, "{merged:?}");
        let pile = &merged[0];
        assert_eq!((pile.id, pile.cells, pile.celsius), (2, 37, Some(70.0)));
        let x = (7.95 * 24.0 + 7.27 * 13.0) / 37.0;
        assert!((pile.position[0] - x).abs() < 1e-9);
        assert_eq!(merged[1].id, 1);
    }

    /// Bucketing the leads changes nothing: against each region joining
    /// the first lead within reach of all of them, on random scenes with
    /// regions on a lattice (ties, bucket edges) and anywhere.
    #[test]
    fn bucketed_folding_is_the_scan_of_every_lead() {
        let brute = |regions: &[LayerHotspot], within: f64| {
            let mut leads: Vec<(usize, Vec<u64>)> = Vec::new();
            for (k, r) in regions.iter().enumerate() {
                let near = leads.iter_mut().find(|(lead, _)| {
                    let p = regions[*lead].position;
                    (p[0] - r.position[0]).hypot(p[1] - r.position[1]) <= within
                });
                match near {
                    Some((_, members)) => members.push(r.id),
                    None => leads.push((k, vec![r.id])),
                }
            }
            leads
                .iter()
                .map(|(_, m)| (m[0], m.len()))
                .collect::<Vec<_>>()
        };
        let mut rnd = super::super::regions::uniform(11);
        for case in 0..100 {
            let within = [1.0, 0.5, 0.0][case % 3];
            let regions: Vec<LayerHotspot> = (0..60)
                .map(|k| {
                    let (x, y) = (rnd() * 8.0 - 4.0, rnd() * 8.0 - 4.0);
                    let at = if case % 2 == 0 {
                        [(x * 2.0).round() / 2.0, (y * 2.0).round() / 2.0]
                    } else {
                        [x, y]
                    };
                    region(k, at, 1, 50.0)
                })
                .collect();
            let got: Vec<(u64, usize)> = objects(&regions, within)
                .iter()
                .map(|o| (o.id, o.cells))
                .collect();
            assert_eq!(got, brute(&regions, within), "case {case}");
        }
    }
}
