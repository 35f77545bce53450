//! The solver's sparse linear systems: the matrix is assembled element by element into
//! value slots ([`layout`]), then factorised by faer's sparse Cholesky, either whole
//! (ordered by AMD) or split in two domains joined by a separator that are factorised and
//! solved on two threads ([`split`], ordered by [`ordering`]). [`Factor`] is the one
//! facade over both; [`Domain`] is the sparse matrix of one domain and its factor.
//!
//! faer separates the symbolic analysis of the pattern from the numeric factorisation:
//! each domain is analysed once, when the solver is built, and refactorised numerically
//! into the same buffers at every Newton step.

mod layout;
mod ordering;
mod split;

use faer::dyn_stack::{MemBuffer, MemStack, StackReq};
use faer::linalg::cholesky::llt::factor::LltRegularization;
use faer::linalg::matmul::triangular::{BlockStructure, matmul};
use faer::sparse::linalg::SupernodalThreshold;
use faer::sparse::linalg::cholesky::supernodal::SupernodalLltRef;
use faer::sparse::linalg::cholesky::{
    CholeskySymbolicParams, LltRef, SymbolicCholesky, SymbolicCholeskyRaw, SymmetricOrdering,
    factorize_symbolic_cholesky,
};
use faer::sparse::{SparseColMatRef, SymbolicSparseColMat};
use faer::{Accum, Conj, Mat, MatMut, Side};
use nalgebra::Vector3;

pub(crate) use layout::Layout;
use layout::{csc, element_entries, layout};
use ordering::{Graph, partition};
use split::Split;

use super::{PAR, SolveError, UPPER};
use crate::net::file::Element;

/// Marks a global dof outside a domain in [`Domain::local`].
const NONE: u32 = u32::MAX;

/// The shift `c` on a domain's separator diagonal, relative to the largest diagonal entry
/// of its separator block: far above the rounding of the domain's Schur complement
/// (`~1e-13` of it) and far below anything that the subtraction after the factorisation
/// could lose.
const SEPARATOR_SHIFT: f64 = 1e-6;

/// One sparse symmetric matrix on a subset of the dofs, and its factor.
struct Domain {
    /// Global dof of each local dof.
    global: Vec<u32>,
    /// Local dof of each global dof (`NONE` outside the domain).
    local: Vec<u32>,
    /// Local dofs from here on are the separator's (`global.len()` without one).
    sep: usize,
    /// Offset of this domain's values in the solver's value array.
    offset: usize,
    pattern: SymbolicSparseColMat<usize>,
    symbolic: SymbolicCholesky<usize>,
    l_values: Vec<f64>,
    stack: MemBuffer,
    /// Value slots (in this domain) of the separator's diagonal, and their values while
    /// the shift is on.
    sep_diag: Vec<usize>,
    saved: Vec<f64>,
    shift: f64,
    /// The separator block of the factor (lower triangle) and the domain's share of the
    /// Schur complement, `L_SS L_SS^T - c I` (lower triangle).
    l_ss: Mat<f64>,
    schur: Mat<f64>,
    work: Vec<f64>,
}

impl Domain {
    /// The domain of the given global dofs (separator last, from `sep`) and elements.
    /// `ordering` is faer's fill-reducing ordering (AMD for a whole matrix; the identity
    /// when `global` is already ordered).
    fn new(
        n_global: usize,
        global: Vec<u32>,
        sep: usize,
        elements: &[&Element],
        ordering: SymmetricOrdering<'_, usize>,
        supernodal: bool,
    ) -> Result<Self, SolveError> {
        let n = global.len();
        let mut local = vec![NONE; n_global];
        for (l, &g) in global.iter().enumerate() {
            local[g as usize] = l as u32;
        }
        // (col, row) pairs of the lower triangle in local numbering: faer's supernodal
        // factorisation reads the lower triangle (an upper one would be transposed at
        // every factorisation).
        let mut entries: Vec<(u32, u32)> = Vec::with_capacity(2 * n + 27 * elements.len());
        let mut push = |r: usize, c: usize| {
            let (lr, lc) = (local[r], local[c]);
            debug_assert!(lr != NONE && lc != NONE, "element outside its domain");
            entries.push((lr.min(lc), lr.max(lc)));
        };
        // The diagonal block of every node (all three of its dofs are in the domain).
        for &g in &global {
            if g % 3 == 0 {
                let node = g as usize / 3;
                for (r, c) in UPPER {
                    push(3 * node + r, 3 * node + c);
                }
            }
        }
        for el in elements {
            element_entries(el, &mut push);
        }
        let pattern = csc(n, &mut entries);
        let params = CholeskySymbolicParams {
            supernodal_flop_ratio_threshold: if supernodal {
                SupernodalThreshold::FORCE_SUPERNODAL
            } else {
                SupernodalThreshold::AUTO
            },
            ..Default::default()
        };
        // faer 0.24's symbolic analysis with the identity ordering misreads a lower
        // triangle; the upper one has the same structure.
        let symbolic = if matches!(ordering, SymmetricOrdering::Identity) {
            let mut upper: Vec<(u32, u32)> = entries.iter().map(|&(c, r)| (r, c)).collect();
            let upper = csc(n, &mut upper);
            factorize_symbolic_cholesky(upper.as_ref(), Side::Upper, ordering, params)
        } else {
            factorize_symbolic_cholesky(pattern.as_ref(), Side::Lower, ordering, params)
        }
        .map_err(|e| SolveError::Factorisation(format!("{e:?}")))?;
        let req = StackReq::any_of(&[
            symbolic.factorize_numeric_llt_scratch::<f64>(PAR, Default::default()),
            symbolic.solve_in_place_scratch::<f64>(1, PAR),
        ]);
        let stack = MemBuffer::try_new(req)
            .map_err(|e| SolveError::Factorisation(format!("workspace: {e:?}")))?;
        let l_values = vec![0.0; symbolic.len_val()];
        let mut domain = Self {
            global,
            local,
            sep,
            offset: 0,
            pattern,
            symbolic,
            l_values,
            stack,
            sep_diag: Vec::new(),
            saved: Vec::new(),
            shift: 0.0,
            l_ss: Mat::zeros(n - sep, n - sep),
            schur: Mat::zeros(n - sep, n - sep),
            // The solve buffer of a split domain; a whole one solves in place.
            work: if sep < n { vec![0.0; n] } else { Vec::new() },
        };
        domain.sep_diag = (sep..n).map(|d| domain.slot(d, d)).collect();
        Ok(domain)
    }

    /// Value slot (in this domain) of the local pair `(r, c)` (either way round).
    fn slot(&self, r: usize, c: usize) -> usize {
        let (r, c) = (r.max(c), r.min(c));
        let lo = self.pattern.col_ptr()[c];
        let hi = self.pattern.col_ptr()[c + 1];
        // Every pair of the domain's elements is in the pattern.
        let found = self.pattern.row_idx()[lo..hi].binary_search(&r);
        debug_assert!(found.is_ok(), "pair ({r}, {c}) outside the pattern");
        lo + found.unwrap_or_else(|k| k)
    }

    /// Value slot (in the solver's value array) of the global pair `(r, c)`.
    fn global_slot(&self, r: usize, c: usize) -> u32 {
        let (lr, lc) = (self.local[r] as usize, self.local[c] as usize);
        (self.offset + self.slot(lr, lc)) as u32
    }

    fn nnz(&self) -> usize {
        self.pattern.row_idx().len()
    }

    /// Numeric factorisation of `values` (this domain's); with a separator, also its
    /// share of the Schur complement.
    fn factor(&mut self, values: &mut [f64]) -> Result<(), SolveError> {
        let ns = self.global.len() - self.sep;
        if ns > 0 {
            let largest = self
                .sep_diag
                .iter()
                .map(|&s| values[s].abs())
                .fold(0.0, f64::max);
            self.shift = SEPARATOR_SHIFT * largest.max(f64::MIN_POSITIVE);
            self.saved.clear();
            for &s in &self.sep_diag {
                self.saved.push(values[s]);
                values[s] += self.shift;
            }
        }
        let res = self.symbolic.factorize_numeric_llt::<f64>(
            &mut self.l_values,
            SparseColMatRef::new(self.pattern.as_ref(), values),
            Side::Lower,
            LltRegularization::default(),
            PAR,
            MemStack::new(&mut self.stack),
            Default::default(),
        );
        for (&s, &v) in self.sep_diag.iter().zip(&self.saved) {
            values[s] = v;
        }
        if let Err(e) = res {
            return Err(SolveError::Factorisation(format!("{e:?}")));
        }
        if ns > 0 {
            self.extract_separator();
            let l = self.l_ss.as_ref();
            matmul(
                self.schur.as_mut(),
                BlockStructure::TriangularLower,
                Accum::Replace,
                l,
                BlockStructure::TriangularLower,
                l.transpose(),
                BlockStructure::TriangularUpper,
                1.0,
                PAR,
            );
            for j in 0..ns {
                self.schur[(j, j)] -= self.shift;
            }
        }
        Ok(())
    }

    /// Copies the separator columns of the factor into `l_ss`: with the separator ordered
    /// last, its columns hold rows of the separator only.
    fn extract_separator(&mut self) {
        let sep = self.sep;
        let l_ss = &mut self.l_ss;
        let llt = supernodal(&self.symbolic, &self.l_values);
        let sym = llt.symbolic();
        for s in 0..sym.n_supernodes() {
            let node = llt.supernode(s);
            let start = node.start();
            let val = node.val();
            let ncols = val.ncols();
            if start + ncols <= sep {
                continue;
            }
            let pattern = node.pattern();
            for j in 0..ncols {
                let col = start + j;
                if col < sep {
                    continue;
                }
                for i in j..ncols {
                    l_ss[(start + i - sep, col - sep)] = val[(i, j)];
                }
                for (k, &row) in pattern.iter().enumerate() {
                    l_ss[(row - sep, col - sep)] = val[(ncols + k, j)];
                }
            }
        }
    }

    /// `work <- L^{-1} work`, or `L^{-T} work` with `transpose`.
    fn substitute(&mut self, transpose: bool) {
        let n = self.work.len();
        let l = supernodal(&self.symbolic, &self.l_values);
        let work = MatMut::from_column_major_slice_mut(&mut self.work, n, 1);
        let stack = MemStack::new(&mut self.stack);
        if transpose {
            l.l_transpose_solve_with_conj(Conj::No, work, PAR, stack);
        } else {
            l.l_solve_with_conj(Conj::No, work, PAR, stack);
        }
    }

    /// Solves with the whole factor in place (a domain without separator).
    fn solve_whole(&mut self, rhs: &mut [f64]) {
        let n = rhs.len();
        let llt = LltRef::new(&self.symbolic, &self.l_values);
        llt.solve_in_place_with_conj(
            Conj::No,
            MatMut::from_column_major_slice_mut(rhs, n, 1),
            PAR,
            MemStack::new(&mut self.stack),
        );
    }
}

/// The supernodal factor of a split domain (built supernodal, with the identity ordering).
fn supernodal<'a>(
    symbolic: &'a SymbolicCholesky<usize>,
    l_values: &'a [f64],
) -> SupernodalLltRef<'a, usize, f64> {
    match symbolic.raw() {
        SymbolicCholeskyRaw::Supernodal(s) => SupernodalLltRef::new(s, l_values),
        SymbolicCholeskyRaw::Simplicial(_) => unreachable!("split domains are supernodal"),
    }
}

/// The factorisation behind the solver: whole, or split in two domains.
pub(crate) struct Factor(Kind);

enum Kind {
    Whole(Box<Domain>),
    Split(Box<Split>),
}

impl std::fmt::Debug for Factor {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match &self.0 {
            Kind::Whole(_) => write!(f, "Whole"),
            Kind::Split(s) => write!(f, "Split(separator {} dofs)", s.sep_global.len()),
        }
    }
}

impl Factor {
    /// Lays out and analyses the matrix of `elements` on `free_nodes` free nodes: split in two
    /// domains when `free_nodes >= split_min_free` and a good separator exists, whole otherwise.
    pub fn new(
        free_nodes: usize,
        positions: &[Vector3<f64>],
        elements: &[Element],
        split_min_free: usize,
    ) -> Result<(Self, Layout), SolveError> {
        let n = 3 * free_nodes;
        let mut graph = Graph::new(positions, elements);
        let split = (free_nodes >= split_min_free && free_nodes >= 8)
            .then(|| partition(&mut graph))
            .flatten();
        let Some(side) = split else {
            let refs: Vec<&Element> = elements.iter().collect();
            let domain = Domain::new(
                n,
                (0..n as u32).collect(),
                n,
                &refs,
                SymmetricOrdering::Amd,
                false,
            )?;
            let layout = layout(elements, |_| &domain, |_| &domain, n, domain.nnz());
            return Ok((Self(Kind::Whole(Box::new(domain))), layout));
        };
        let (split, layout) = Split::new(free_nodes, elements, &side, &mut graph)?;
        Ok((Self(Kind::Split(Box::new(split))), layout))
    }

    /// Factorises the assembled `values` (laid out by [`Layout`]). The values are left
    /// as they were. The split needs each domain's share to be positive semi-definite:
    /// element blocks that are (the laws' Hessians, the form-finding blocks) and
    /// non-negative diagonal shifts; an indefinite share can make it fail on a matrix that
    /// is positive definite as a whole.
    pub fn factor(&mut self, values: &mut [f64]) -> Result<(), SolveError> {
        match &mut self.0 {
            Kind::Whole(d) => d.factor(values),
            Kind::Split(s) => s.factor(values),
        }
    }

    /// Solves with the last factorisation in place.
    pub fn solve_in_place(&mut self, rhs: &mut [f64]) {
        match &mut self.0 {
            Kind::Whole(d) => d.solve_whole(rhs),
            Kind::Split(s) => s.solve(rhs),
        }
    }

    /// Stored entries of the matrix (one triangle) and of its factor.
    pub fn sparsity(&self) -> (usize, usize) {
        match &self.0 {
            Kind::Whole(d) => (d.nnz(), d.l_values.len()),
            Kind::Split(s) => {
                let ns = s.sep_global.len();
                (
                    s.a.nnz() + s.b.nnz(),
                    s.a.l_values.len() + s.b.l_values.len() + ns * (ns + 1) / 2,
                )
            }
        }
    }

    /// Floating-point operations of one numeric factorisation, as the sum of the squared
    /// column counts of the factor(s) and a third of the cube of the dense separator (the
    /// usual count; NaN for a simplicial factor, which small nets get).
    pub fn flops(&self) -> f64 {
        let dom = |d: &Domain| -> f64 {
            match d.symbolic.raw() {
                SymbolicCholeskyRaw::Supernodal(sym) => {
                    let mut f = 0.0;
                    for s in 0..sym.n_supernodes() {
                        let c = sym.supernode_end()[s] - sym.supernode_begin()[s];
                        let r = sym.supernode(s).pattern().len();
                        for j in 0..c {
                            let m = (c - j + r) as f64;
                            f += m * m;
                        }
                    }
                    f
                }
                SymbolicCholeskyRaw::Simplicial(_) => f64::NAN,
            }
        };
        match &self.0 {
            Kind::Whole(d) => dom(d),
            Kind::Split(s) => {
                let ns = s.sep_global.len() as f64;
                dom(&s.a) + dom(&s.b) + ns.powi(3) / 3.0
            }
        }
    }

    /// Dofs of the separator (0 when whole).
    pub fn separator_dofs(&self) -> usize {
        match &self.0 {
            Kind::Whole(_) => 0,
            Kind::Split(s) => s.sep_global.len(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::ordering::nested_dissection;
    use super::*;
    use crate::net::file::NodeIndex;
    use nalgebra::Matrix3;

    /// Two triangulated `m x m` grids of free nodes, one above the other and joined node
    /// to node by ties, with their rims tied to boundary nodes: the shape of a generated
    /// net.
    fn two_layer_grid(m: usize) -> (Vec<Vector3<f64>>, Vec<Element>) {
        let id = |layer: usize, i: usize, j: usize| layer * m * m + i * m + j;
        let mut positions = Vec::new();
        for layer in 0..2 {
            for i in 0..m {
                for j in 0..m {
                    positions.push(Vector3::new(j as f64, i as f64, -(layer as f64)));
                }
            }
        }
        let el = |a: NodeIndex, b: NodeIndex| Element {
            a,
            b,
            stiffness: 1.0,
            rest_length: 1.0,
        };
        let mut elements = Vec::new();
        let mut boundary = 0;
        for layer in 0..2 {
            for i in 0..m {
                for j in 0..m {
                    let here = NodeIndex::Free(id(layer, i, j));
                    if j + 1 < m {
                        elements.push(el(here, NodeIndex::Free(id(layer, i, j + 1))));
                    }
                    if i + 1 < m {
                        elements.push(el(here, NodeIndex::Free(id(layer, i + 1, j))));
                    }
                    if i + 1 < m && j + 1 < m {
                        elements.push(el(here, NodeIndex::Free(id(layer, i + 1, j + 1))));
                    }
                    if i == 0 || j == 0 || i + 1 == m || j + 1 == m {
                        elements.push(el(here, NodeIndex::Boundary(boundary)));
                        boundary += 1;
                    }
                }
            }
        }
        for i in 0..m * m {
            elements.push(el(NodeIndex::Free(i), NodeIndex::Free(m * m + i)));
        }
        (positions, elements)
    }

    /// A positive semi-definite element block `k u u^T + s (I - u u^T)` with pseudo-random
    /// `u`, `k` and `s` (the law of a taut element, `s = t/L`), the axial stiffness over
    /// six decades (slack and taut elements) and the transverse one three below.
    fn block(e: usize) -> Matrix3<f64> {
        // splitmix64 of (e, k), to [0, 1).
        let r = |k: usize| {
            let mut z = (e as u64 * 8 + k as u64).wrapping_add(0x9E37_79B9_7F4A_7C15);
            z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
            z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
            ((z ^ (z >> 31)) >> 11) as f64 / (1u64 << 53) as f64
        };
        let u = Vector3::new(r(1) - 0.5, r(2) - 0.5, r(3) - 0.5).normalize();
        let k = 10f64.powf(-6.0 * r(4));
        let s = 1e-3 * 10f64.powf(-3.0 * r(5));
        u * u.transpose() * (k - s) + Matrix3::identity() * s
    }

    /// Assembles the blocks into `values` by the layout, with `shift` on the diagonal.
    fn assemble(elements: &[Element], layout: &Layout, shift: f64) -> Vec<f64> {
        let mut values = vec![0.0; layout.nnz];
        for (e, el) in elements.iter().enumerate() {
            let m = block(e);
            let mut s = layout.slot_start[e] as usize;
            let mut add = |v: f64| {
                values[layout.slots[s] as usize] += v;
                s += 1;
            };
            let ends = [el.a, el.b];
            for end in ends {
                if let NodeIndex::Free(_) = end {
                    for (r, c) in UPPER {
                        add(m[(r, c)]);
                    }
                }
            }
            if let (NodeIndex::Free(_), NodeIndex::Free(_)) = (el.a, el.b) {
                for r in 0..3 {
                    for c in 0..3 {
                        add(-m[(r, c)]);
                    }
                }
            }
        }
        for &d in &layout.diag_slots {
            values[d as usize] += shift;
        }
        values
    }

    /// `K x`, element by element (independent of any layout).
    fn apply(elements: &[Element], free_nodes: usize, x: &[f64], shift: f64) -> Vec<f64> {
        let mut y: Vec<f64> = x.iter().map(|v| v * shift).collect();
        let get = |end: NodeIndex| match end {
            NodeIndex::Free(i) => Vector3::new(x[3 * i], x[3 * i + 1], x[3 * i + 2]),
            NodeIndex::Boundary(_) => Vector3::zeros(),
        };
        for (e, el) in elements.iter().enumerate() {
            let f = block(e) * (get(el.a) - get(el.b));
            for (end, sign) in [(el.a, 1.0), (el.b, -1.0)] {
                if let NodeIndex::Free(i) = end {
                    for r in 0..3 {
                        y[3 * i + r] += sign * f[r];
                    }
                }
            }
        }
        assert_eq!(y.len(), 3 * free_nodes);
        y
    }

    /// A net in which every free node meets every other has no separator smaller than half
    /// of it: it is factorised whole whatever `split_min_free` says, and solved right.
    #[test]
    fn a_net_without_a_small_separator_is_factorised_whole() {
        let free_nodes = 24;
        let positions: Vec<Vector3<f64>> = (0..free_nodes)
            .map(|i| Vector3::new(i as f64, (i * i % 7) as f64, 0.0))
            .collect();
        let mut elements = Vec::new();
        for i in 0..free_nodes {
            for j in i + 1..free_nodes {
                elements.push(Element {
                    a: NodeIndex::Free(i),
                    b: NodeIndex::Free(j),
                    stiffness: 1.0,
                    rest_length: 1.0,
                });
            }
        }
        assert!(partition(&mut Graph::new(&positions, &elements)).is_none());
        let (mut factor, layout) =
            Factor::new(free_nodes, &positions, &elements, 0).expect("analysis");
        assert_eq!(factor.separator_dofs(), 0);
        let shift = 1e-3;
        let mut values = assemble(&elements, &layout, shift);
        factor.factor(&mut values).expect("factorisation");
        let rhs: Vec<f64> = (0..3 * free_nodes).map(|i| (i % 5) as f64 - 2.0).collect();
        let mut x = rhs.clone();
        factor.solve_in_place(&mut x);
        let r = apply(&elements, free_nodes, &x, shift);
        let x_max = x.iter().map(|v| v.abs()).fold(0.0, f64::max);
        for (a, b) in r.iter().zip(&rhs) {
            // |K| <= 24: 23 elements of stiffness <= 1 at a node, and the shift.
            assert!((a - b).abs() <= 1e-12 * 24.0 * x_max, "{a} against {b}");
        }
    }

    /// The split and the whole factorisation of the same matrices, refactorised in turn
    /// with two shifts, an indefinite one in between (an error, not a panic, and the next
    /// factorisation recovers): every solve against `K x` applied element by element, and
    /// the two solutions against each other.
    #[test]
    fn the_split_solves_what_the_whole_factorisation_solves() {
        let m = 24;
        let (positions, elements) = two_layer_grid(m);
        let free_nodes = positions.len();
        let shifts = [1e-6, 1e-2];
        let rhs: Vec<f64> = (0..3 * free_nodes)
            .map(|i| ((i * 37) % 11) as f64 - 5.0)
            .collect();
        let mut solutions = Vec::new();
        let mut sizes = Vec::new();
        for split_min_free in [usize::MAX, 0] {
            let (mut factor, layout) =
                Factor::new(free_nodes, &positions, &elements, split_min_free).expect("analysis");
            let mut per_shift = Vec::new();
            for (i, &shift) in shifts.iter().enumerate() {
                if i > 0 {
                    // |K| <= 10 and K has eigenvalues near 0: a shift of -1 makes it
                    // indefinite.
                    let mut bad = assemble(&elements, &layout, -1.0);
                    assert!(factor.factor(&mut bad).is_err(), "{split_min_free}");
                }
                let mut values = assemble(&elements, &layout, shift);
                let before = values.clone();
                factor.factor(&mut values).expect("factorisation");
                assert_eq!(values, before, "the values are left as they were");
                let mut x = rhs.clone();
                factor.solve_in_place(&mut x);
                // The residual of K x = b, with K applied element by element, against
                // |K| |x| (|K| <= 10: at most 10 elements of stiffness <= 1 at a node): a
                // stable factorisation leaves about 1e-16 of it.
                let r = apply(&elements, free_nodes, &x, shift);
                let err = r
                    .iter()
                    .zip(&rhs)
                    .map(|(a, b)| (a - b).abs())
                    .fold(0.0, f64::max);
                let x_max = x.iter().map(|v| v.abs()).fold(0.0, f64::max);
                assert!(
                    err <= 1e-12 * 10.0 * x_max,
                    "residual {err:e} against |x| {x_max:e} (split_min_free {split_min_free}, \
                     shift {shift})"
                );
                per_shift.push(x);
            }
            sizes.push((factor.separator_dofs(), factor.sparsity().1));
            solutions.push(per_shift);
        }
        // The whole factorisation has no separator; the split's is one row of nodes in
        // each layer (the cut is along an axis of the grid): 2 m nodes, 3 dofs each.
        assert_eq!(sizes[0].0, 0);
        assert_eq!(sizes[1].0, 3 * 2 * m);
        // Its dissected domains fill in no more than the whole (the order is taken the
        // right way round: the inverse gives several times the fill).
        assert!(
            (sizes[1].1 as f64) < 1.3 * sizes[0].1 as f64,
            "factor entries {sizes:?}"
        );
        for (whole, split) in solutions[0].iter().zip(&solutions[1]) {
            let scale = whole.iter().map(|v| v.abs()).fold(0.0, f64::max);
            let diff = whole
                .iter()
                .zip(split)
                .map(|(a, b)| (a - b).abs())
                .fold(0.0, f64::max);
            assert!(
                diff <= 1e-10 * scale,
                "solutions differ by {diff:e} of {scale:e}"
            );
        }
    }

    /// The dissection orders every node once, and the split's two dissected domains cost
    /// about what the whole AMD-ordered matrix costs: on a 2 x 60 x 60 grid 7.49e8 flops
    /// against 6.76e8 (with AMD on each domain's interior, as before: 8.28e8). Asserted:
    /// within 15 %.
    #[test]
    fn the_dissected_domains_cost_what_the_whole_matrix_costs() {
        let (positions, elements) = two_layer_grid(60);
        let free_nodes = positions.len();
        let all: Vec<usize> = (0..free_nodes).collect();
        let mut order = nested_dissection(&mut Graph::new(&positions, &elements), &all);
        order.sort_unstable();
        assert_eq!(order, all);
        let flops: Vec<f64> = [usize::MAX, 0]
            .map(|split_min_free| {
                let (factor, _) = Factor::new(free_nodes, &positions, &elements, split_min_free)
                    .expect("analysis");
                assert_eq!(factor.separator_dofs() > 0, split_min_free == 0);
                factor.flops()
            })
            .to_vec();
        assert!(
            flops[1] <= 1.15 * flops[0],
            "split against whole: {flops:?}"
        );
    }
}
