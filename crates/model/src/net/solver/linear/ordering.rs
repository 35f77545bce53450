//! Geometric orderings of the free nodes: the median cut that splits a net in two domains
//! and a separator ([`partition`]), and the nested dissection of each domain's interior
//! ([`nested_dissection`]).
//!
//! Both cut a subset of the free nodes at the median of one coordinate, along the axis
//! that leaves the smallest separator (the nodes above the cut with a neighbour below it,
//! on the graph of the free-free elements). The generated nets are nearly planar lattices,
//! so an axis cut crosses about the square root of their nodes.
//!
//! ## Reference
//! A. George, "Nested dissection of a regular finite element mesh", SIAM J. Numer. Anal.
//! 10 (1973) 345-363.

use nalgebra::Vector3;

use crate::net::file::{Element, NodeIndex};

/// A node below the cut.
pub(super) const A: u8 = 0;
/// A node above the cut without a neighbour below it.
pub(super) const B: u8 = 1;
/// A node of the separator: above the cut, with a neighbour below it.
pub(super) const SEP: u8 = 2;

/// A separator larger than this fraction of the free nodes is not worth splitting for.
const MAX_SEPARATOR_FRACTION: f64 = 0.15;

/// Nor one of more nodes than this, whatever the net's size: the separator is factorised
/// dense, and five dense matrices of its size are kept (500 nodes: 1,500 dofs, 18 MB each,
/// 1.1e9 flops per dense factorisation; the generated 99,361-element net's has 274).
const MAX_SEPARATOR_NODES: usize = 500;

/// Splits the free nodes into `A`, `B` and the separator `SEP` by a median cut along the
/// coordinate axis that gives the smallest separator, or `None` when no cut gives a
/// separator of at most [`MAX_SEPARATOR_FRACTION`] of the nodes (and at most
/// [`MAX_SEPARATOR_NODES`]) with at least a quarter of them on each side.
pub(super) fn partition(graph: &mut Graph) -> Option<Vec<u8>> {
    let free_nodes = graph.positions.len();
    let all: Vec<usize> = (0..free_nodes).collect();
    graph.best_cut(&all, |[na, nb, ns]| {
        let balanced = 4 * na >= free_nodes && 4 * nb >= free_nodes;
        let small =
            (ns as f64) <= MAX_SEPARATOR_FRACTION * free_nodes as f64 && ns <= MAX_SEPARATOR_NODES;
        balanced && small
    })
}

/// Nested dissection stops at subsets of this many free nodes (24 dofs), which keep the
/// order they came in. (Leaves of 4 / 8 / 16 / 32 nodes gave 7.61 / 7.62 / 7.63 / 7.73e9
/// flops per factorisation of the 99,361-element net's domains.)
const DISSECTION_LEAF: usize = 8;

/// Nested-dissection order of the free nodes `nodes` on the graph of the free-free
/// elements: a median cut of the subset along the coordinate axis with the smallest
/// separator (the nodes on the upper side with a neighbour below; each side at least a fifth
/// of the subset), both sides ordered the same way, then the separator. Geometric, as the
/// split's cut ([`partition`]), and applied to each domain's interior, where it does what
/// AMD cannot see: that the separator comes last. Flops per factorisation of the two
/// domains (sum of squared column counts; AMD on each interior before):
/// - 9,967 elements: 1.98e8 against 2.47e8;
/// - 34,933 elements: 1.48e9 against 1.82e9 (the whole matrix by AMD: 1.45e9);
/// - 99,361 elements: 7.62e9 against 9.65e9;
///
/// with 1-6 % fewer factor entries. On whole nets the two are close (dissection 1.41e9
/// against AMD's 1.45e9 at 34,933 elements, 10 % more at 5,917), so whole matrices keep
/// AMD.
/// Cuts along the lattice's other directions in the net's plane (30-150 deg) never gave a
/// smaller separator than the axes.
pub(super) fn nested_dissection(graph: &mut Graph, nodes: &[usize]) -> Vec<usize> {
    let mut order = Vec::with_capacity(nodes.len());
    graph.dissect(nodes.to_vec(), &mut order);
    order
}

/// The graph of the free-free elements and the free nodes' positions, for the median cuts
/// of [`partition`] and [`nested_dissection`].
pub(super) struct Graph<'a> {
    positions: &'a [Vector3<f64>],
    adj: Vec<Vec<usize>>,
    /// The tag of the subset being cut, at its nodes.
    member: Vec<u32>,
    tag: u32,
}

impl<'a> Graph<'a> {
    pub(super) fn new(positions: &'a [Vector3<f64>], elements: &[Element]) -> Self {
        let mut adj: Vec<Vec<usize>> = vec![Vec::new(); positions.len()];
        for el in elements {
            if let (NodeIndex::Free(i), NodeIndex::Free(j)) = (el.a, el.b) {
                adj[i].push(j);
                adj[j].push(i);
            }
        }
        Self {
            positions,
            adj,
            member: vec![0; positions.len()],
            tag: 0,
        }
    }

    /// The median cut of `nodes` along the axis with the smallest separator among those
    /// that `accept` (given the counts `[A, B, SEP]`): each node's side, `A` below the
    /// median coordinate, `B` above, `SEP` above with a neighbour in `nodes` below.
    fn best_cut(
        &mut self,
        nodes: &[usize],
        accept: impl Fn([usize; 3]) -> bool,
    ) -> Option<Vec<u8>> {
        self.tag += 1;
        for &i in nodes {
            self.member[i] = self.tag;
        }
        let n = nodes.len();
        let mut best: Option<(usize, Vec<u8>)> = None;
        for axis in 0..3 {
            let mut coords: Vec<f64> = nodes.iter().map(|&i| self.positions[i][axis]).collect();
            coords.sort_unstable_by(f64::total_cmp);
            let cut = coords[n / 2];
            let below = |i: usize| self.positions[i][axis] < cut;
            let side: Vec<u8> = nodes
                .iter()
                .map(|&i| {
                    if below(i) {
                        A
                    } else if self.adj[i]
                        .iter()
                        .any(|&j| self.member[j] == self.tag && below(j))
                    {
                        SEP
                    } else {
                        B
                    }
                })
                .collect();
            let ns = side.iter().filter(|&&s| s == SEP).count();
            let na = side.iter().filter(|&&s| s == A).count();
            let nb = n - na - ns;
            if accept([na, nb, ns]) && best.as_ref().is_none_or(|(b, _)| ns < *b) {
                best = Some((ns, side));
            }
        }
        best.map(|(_, side)| side)
    }

    /// Appends the nested-dissection order of `nodes` to `order` (recursion depth: about
    /// `log2` of the nodes over the leaf size, 12 for 28,154 nodes; at most `log_{5/4}` of
    /// it, since each side keeps at least a fifth).
    fn dissect(&mut self, nodes: Vec<usize>, order: &mut Vec<usize>) {
        let n = nodes.len();
        let side = if n <= DISSECTION_LEAF {
            None
        } else {
            self.best_cut(&nodes, |[na, nb, _]| 5 * na >= n && 5 * nb >= n)
        };
        let Some(side) = side else {
            order.extend(nodes);
            return;
        };
        let pick = |w: u8| -> Vec<usize> {
            nodes
                .iter()
                .zip(&side)
                .filter(|(_, s)| **s == w)
                .map(|(&i, _)| i)
                .collect()
        };
        let (a, b, sep) = (pick(A), pick(B), pick(SEP));
        self.dissect(a, order);
        self.dissect(b, order);
        order.extend(sep);
    }
}
