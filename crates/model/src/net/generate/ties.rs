//! The generator's choices of which nodes the ties join and of the edge cables.
//!
//! [`TieLayout`] picks the front free nodes that get a tie, ring by ring. Each tie runs from
//! its front node to the rear free node nearest to it in plan ([`nearest_in_plan`]): the
//! rear node straight below when both nets have the same lattice, otherwise the nearest one,
//! so that a tie leans at most about half a rear lattice edge from the ring axis' direction.
//! [`EdgeCables`] adds cables between neighbouring batten ends along the rim.

use serde::{Deserialize, Serialize};

/// Which front free nodes are tied to the rear net (a generate spec's `ties`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(rename_all = "snake_case")]
pub enum TieLayout {
    /// `"all"` (default): every front free node, `3R(R+1) + 1` ties.
    #[default]
    All,
    /// `"every_other_ring"`: the outermost free ring R and every second ring inward from
    /// it (R, R-2, ..., the centre when R is even).
    EveryOtherRing,
    /// `"rim"`: the outermost free ring R only, `6R` ties.
    Rim,
}

impl TieLayout {
    /// Whether this is the default (left out of a job's canonical form, so that a job that
    /// leaves `ties` out and one that sets `"all"` have the same parameter hash).
    pub fn is_default(&self) -> bool {
        *self == Self::All
    }

    /// Whether the front nodes of lattice `ring` (0 the centre) of a net with `rings` free
    /// rings get ties.
    pub(super) fn ties_ring(self, ring: usize, rings: usize) -> bool {
        match self {
            Self::All => true,
            Self::EveryOtherRing => (rings - ring).is_multiple_of(2),
            Self::Rim => ring == rings,
        }
    }
}

/// Cables between neighbouring batten ends along the rim (a generate spec's
/// `edge_cables`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(rename_all = "snake_case")]
pub enum EdgeCables {
    /// `"none"` (default).
    #[default]
    None,
    /// `"front"`: `A_j` to `A_{j+1}` (group `front_edge`), n cables.
    Front,
    /// `"rear"`: `B_j` to `B_{j+1}` (group `rear_edge`), n cables.
    Rear,
    /// `"both"`: 2n cables.
    Both,
}

impl EdgeCables {
    /// Whether this is the default (left out of a job's canonical form).
    pub fn is_default(&self) -> bool {
        *self == Self::None
    }

    /// Whether there are cables along the front rim (the batten tops).
    pub(super) fn front(self) -> bool {
        matches!(self, Self::Front | Self::Both)
    }

    /// Whether there are cables along the rear rim (the batten bottoms).
    pub(super) fn rear(self) -> bool {
        matches!(self, Self::Rear | Self::Both)
    }
}

/// For each point of `from`, the index of the point of `to` nearest to it in plan (of
/// two equally near, the lower index). A uniform grid of cells of size `cell` [m] (about
/// the spacing of `to`) keeps it near-linear: the search widens ring by ring of cells
/// until the nearest point found lies within the cells searched. `to` must not be empty.
pub(super) fn nearest_in_plan(from: &[(f64, f64)], to: &[(f64, f64)], cell: f64) -> Vec<usize> {
    let key = |(x, z): (f64, f64)| ((x / cell).floor() as i64, (z / cell).floor() as i64);
    let mut grid: std::collections::HashMap<(i64, i64), Vec<usize>> =
        std::collections::HashMap::new();
    for (j, &p) in to.iter().enumerate() {
        grid.entry(key(p)).or_default().push(j);
    }
    // No point of `to` lies farther than this many cells from any point of `from` (both
    // lie in the same disk; the bound stops the widening for any input).
    let span = from
        .iter()
        .chain(to)
        .map(|&(x, z)| (x.abs() + z.abs()) / cell)
        .fold(0.0, f64::max) as i64
        * 2
        + 2;
    from.iter()
        .map(|&p| {
            let (cx, cz) = key(p);
            let mut best: Option<(f64, usize)> = None;
            for r in 0..=span {
                for dx in -r..=r {
                    for dz in -r..=r {
                        if dx.abs() != r && dz.abs() != r {
                            continue;
                        }
                        for &j in grid.get(&(cx + dx, cz + dz)).into_iter().flatten() {
                            let d = (to[j].0 - p.0).hypot(to[j].1 - p.1);
                            if best.is_none_or(|(bd, bj)| d < bd || (d == bd && j < bj)) {
                                best = Some((d, j));
                            }
                        }
                    }
                }
                // Every point within r cells' width of `p` lies in the cells searched.
                if let Some((d, j)) = best
                    && d <= r as f64 * cell
                {
                    return j;
                }
            }
            best.map_or(0, |(_, j)| j)
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_grid_search_finds_what_a_brute_force_search_finds() {
        // Points on a jittered grid and a coarser, rotated one.
        let from: Vec<(f64, f64)> = (0..400)
            .map(|i| {
                let (a, b) = ((i % 20) as f64, (i / 20) as f64);
                (0.1 * a + 0.013 * (i as f64).sin(), 0.1 * b - 1.0)
            })
            .collect();
        let to: Vec<(f64, f64)> = (0..150)
            .map(|i| {
                let (a, b) = ((i % 15) as f64, (i / 15) as f64);
                (0.14 * a * 0.9 - 0.05 * b, 0.2 * b - 1.03 + 0.02 * a)
            })
            .collect();
        let fast = nearest_in_plan(&from, &to, 0.15);
        for (p, &j) in from.iter().zip(&fast) {
            let best = to
                .iter()
                .map(|q| (q.0 - p.0).hypot(q.1 - p.1))
                .fold(f64::INFINITY, f64::min);
            let found = (to[j].0 - p.0).hypot(to[j].1 - p.1);
            assert_eq!(found, best);
        }
    }

    #[test]
    fn tie_layouts_pick_their_rings() {
        let rings = |layout: TieLayout, r: usize| -> Vec<usize> {
            (0..=r).filter(|&k| layout.ties_ring(k, r)).collect()
        };
        assert_eq!(rings(TieLayout::All, 3), [0, 1, 2, 3]);
        assert_eq!(rings(TieLayout::EveryOtherRing, 3), [1, 3]);
        assert_eq!(rings(TieLayout::EveryOtherRing, 4), [0, 2, 4]);
        assert_eq!(rings(TieLayout::Rim, 4), [4]);
    }
}
