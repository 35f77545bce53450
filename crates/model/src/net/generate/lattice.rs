//! The three-direction hexagonal lattice of a generated net and its rim.
//!
//! Nodes have axial coordinates `(q, r)`. Ring `k` holds the `6k` nodes at hex distance `k`
//! from the centre (ring 0 is the centre alone), in the order of a walk that starts at
//! `k * DIRECTIONS[4]` and follows the six directions in turn, `k` steps each. Rings
//! `0..=R` are the free nodes of one net; ring `R+1` is the rim, whose `6 (R+1)` nodes
//! [`Rim`] maps onto the `n` batten ends. Every lattice edge joins two nodes one step
//! apart; [`Lattice::edges`] lists each once, none between two rim nodes.

use std::collections::{HashMap, HashSet};

/// Axial coordinates `(q, r)` of a lattice node.
pub(super) type Hex = (i64, i64);

/// The six axial directions, in the order a ring walk follows them.
const DIRECTIONS: [Hex; 6] = [(1, 0), (1, -1), (0, -1), (-1, 0), (-1, 1), (0, 1)];

/// The nodes of lattice ring `k >= 0` in walk order: `6k` nodes, or the centre for `k = 0`.
pub(super) fn hex_ring(k: i64) -> Vec<Hex> {
    if k == 0 {
        return vec![(0, 0)];
    }
    let mut ring = Vec::with_capacity(6 * k as usize);
    let mut hex = (DIRECTIONS[4].0 * k, DIRECTIONS[4].1 * k);
    for direction in DIRECTIONS {
        for _ in 0..k {
            ring.push(hex);
            hex = (hex.0 + direction.0, hex.1 + direction.1);
        }
    }
    ring
}

/// Hex distance of a node from the centre: the ring it lies on.
fn hex_distance(hex: Hex) -> i64 {
    (hex.0.abs() + hex.1.abs() + (hex.0 + hex.1).abs()) / 2
}

/// An end of a lattice edge: a free node (its index in [`Lattice::free_nodes`]) or a rim
/// node (the 1-based index of the batten whose end it stands for).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub(super) enum LatticeEnd {
    Free(usize),
    Rim(usize),
}

/// The assignment of the `6 (R+1)` rim nodes to the `n` battens.
#[derive(Debug, Clone, Copy)]
pub(super) struct Rim {
    /// Batten count n.
    bays: usize,
    /// Rim nodes `6 (R+1)`, at least `bays`.
    positions: usize,
}

impl Rim {
    /// The rim of a lattice with `rings` rings of free nodes on a truss of `bays` bays.
    pub(super) fn new(rings: usize, bays: usize) -> Self {
        Self {
            bays,
            positions: 6 * (rings + 1),
        }
    }

    /// The batten (1-based) of rim node `i`: the nearest in angle, and of two equally near
    /// the odd-numbered one, so that the rim nodes fanning into a batten end lie
    /// symmetrically about it. In the paper's family (`positions == bays`) it is `i + 1`.
    pub(super) fn batten_of(&self, i: usize) -> usize {
        let (quotient, remainder) = (
            i * self.bays / self.positions,
            i * self.bays % self.positions,
        );
        let nearest = match (2 * remainder).cmp(&self.positions) {
            std::cmp::Ordering::Less => quotient,
            std::cmp::Ordering::Greater => quotient + 1,
            std::cmp::Ordering::Equal => quotient + quotient % 2,
        };
        nearest % self.bays + 1
    }
}

/// The lattice of rings `0..=R+1`: its nodes ring by ring and the numbering of its free
/// nodes.
#[derive(Debug, Clone)]
pub(super) struct Lattice {
    /// Rings of free nodes R, >= 1.
    rings: usize,
    /// The nodes of rings `0..=R+1`, each ring in walk order.
    ring_nodes: Vec<Vec<Hex>>,
    /// `(ring, index in the ring)` of every node.
    place: HashMap<Hex, (usize, usize)>,
    /// `(ring, index in the ring)` of the free nodes (rings `0..=R`), ring by ring: the
    /// order in which the generator numbers them.
    free_nodes: Vec<(usize, usize)>,
    /// Index in `free_nodes` of each free `(ring, index in the ring)`.
    free_index: HashMap<(usize, usize), usize>,
}

impl Lattice {
    /// The lattice with `rings` rings of free nodes inside its rim.
    pub(super) fn new(rings: usize) -> Self {
        let ring_nodes: Vec<Vec<Hex>> = (0..=rings + 1).map(|k| hex_ring(k as i64)).collect();
        let mut place = HashMap::new();
        let mut free_nodes = Vec::new();
        for (ring, nodes) in ring_nodes.iter().enumerate() {
            for (i, &hex) in nodes.iter().enumerate() {
                place.insert(hex, (ring, i));
                if ring <= rings {
                    free_nodes.push((ring, i));
                }
            }
        }
        let free_index = free_nodes
            .iter()
            .enumerate()
            .map(|(i, &ring_and_index)| (ring_and_index, i))
            .collect();
        Self {
            rings,
            ring_nodes,
            place,
            free_nodes,
            free_index,
        }
    }

    /// `(ring, index in the ring)` of the free nodes, in the generator's numbering.
    pub(super) fn free_nodes(&self) -> &[(usize, usize)] {
        &self.free_nodes
    }

    /// Axial coordinates of node `index` of `ring`.
    pub(super) fn hex(&self, ring: usize, index: usize) -> Hex {
        self.ring_nodes[ring][index]
    }

    /// The edge end of node `index` of `ring`: a rim node stands for its batten end.
    fn end(&self, rim: &Rim, ring: usize, index: usize) -> LatticeEnd {
        if ring == self.rings + 1 {
            LatticeEnd::Rim(rim.batten_of(index))
        } else {
            LatticeEnd::Free(self.free_index[&(ring, index)])
        }
    }

    /// The lattice edges, each once (from every node along three of the six directions),
    /// none between two rim nodes; edges that become equal when their rim nodes merge onto
    /// one batten end are kept once. Order: by the first node's ring and walk index, then
    /// by direction.
    pub(super) fn edges(&self, rim: &Rim) -> Vec<(LatticeEnd, LatticeEnd)> {
        let rim_ring = self.rings + 1;
        let mut edges = Vec::new();
        let mut seen: HashSet<(LatticeEnd, LatticeEnd)> = HashSet::new();
        for &hex in self.ring_nodes.iter().flatten() {
            for direction in &DIRECTIONS[0..3] {
                let neighbour = (hex.0 + direction.0, hex.1 + direction.1);
                if hex_distance(neighbour) > rim_ring as i64 {
                    continue;
                }
                // Both are lattice nodes (within the rim), so `place` holds them.
                let (ring_a, index_a) = self.place[&hex];
                let (ring_b, index_b) = self.place[&neighbour];
                if ring_a == rim_ring && ring_b == rim_ring {
                    continue;
                }
                let a = self.end(rim, ring_a, index_a);
                let b = self.end(rim, ring_b, index_b);
                if seen.insert((a.min(b), a.max(b))) {
                    edges.push((a, b));
                }
            }
        }
        edges
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ring_k_has_6k_nodes_at_distance_k() {
        for k in 1..=5 {
            let ring = hex_ring(k);
            assert_eq!(ring.len(), 6 * k as usize);
            assert!(ring.iter().all(|&h| hex_distance(h) == k));
            let distinct: HashSet<Hex> = ring.iter().copied().collect();
            assert_eq!(distinct.len(), ring.len());
        }
    }

    #[test]
    fn a_lattice_inside_rim_ring_n_has_3n_times_3n_minus_1_edges() {
        // A hexagonal patch of radius N has 9N^2 + 3N edges, 6N of them along ring N;
        // without those, 3N (3N - 1) with N = R+1: the paper's 30 per net at R = 1 and 72
        // at R = 2 (no rim nodes merge in the paper's family).
        for (rings, expected) in [(1, 30), (2, 72), (3, 132)] {
            let lattice = Lattice::new(rings);
            let rim = Rim::new(rings, 6 * (rings + 1));
            assert_eq!(lattice.edges(&rim).len(), expected, "R = {rings}");
            assert_eq!(3 * (rings + 1) * (3 * rings + 2), expected);
        }
    }

    #[test]
    fn a_rim_node_halfway_between_two_battens_goes_to_the_odd_numbered_one() {
        // 12 rim nodes on 6 battens: node i sits i/2 battens past batten 1. The nodes at
        // x.5 go to the odd-numbered neighbour, so battens 1, 3 and 5 take three nodes
        // each, symmetric about them, and battens 2, 4 and 6 one.
        let rim = Rim {
            bays: 6,
            positions: 12,
        };
        let battens: Vec<usize> = (0..12).map(|i| rim.batten_of(i)).collect();
        assert_eq!(battens, [1, 1, 2, 3, 3, 3, 4, 5, 5, 5, 6, 1]);
    }
}
