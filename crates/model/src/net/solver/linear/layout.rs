//! Where the solver's matrix values go: the value slot of every element block and of every
//! diagonal entry, and the sparsity pattern (compressed columns) of a domain's matrix.
//!
//! An element with two free ends contributes the upper triangles of the diagonal blocks of
//! both ends and the full 3x3 block that couples them; an element with one free end, the
//! diagonal block of that end. The slots are laid out once per solver, so each assembly is
//! a scatter into a flat value array that the factorisation reads in place.

use faer::sparse::SymbolicSparseColMat;

use super::super::UPPER;
use super::Domain;
use crate::net::file::{Element, NodeIndex};

/// Where the solver's values go: the slots of each element's blocks and of each diagonal
/// entry, in one value array of `nnz` entries (the domains' values one after the other).
pub(crate) struct Layout {
    pub slots: Vec<u32>,
    pub slot_start: Vec<u32>,
    pub diag_slots: Vec<u32>,
    pub nnz: usize,
}

/// Calls `f(row, col)` with the global dof pairs of element `el`'s blocks, in the order
/// of `EquilibriumSolver::scatter`: the upper triangle of the diagonal block of each
/// free end, then the coupling block of two free ends.
pub(super) fn element_entries(el: &Element, mut f: impl FnMut(usize, usize)) {
    for end in [el.a, el.b] {
        if let NodeIndex::Free(i) = end {
            for (r, c) in UPPER {
                f(3 * i + r, 3 * i + c);
            }
        }
    }
    if let (NodeIndex::Free(a), NodeIndex::Free(b)) = (el.a, el.b) {
        let (p, q) = (a.min(b), a.max(b));
        for r in 0..3 {
            for c in 0..3 {
                f(3 * p + r, 3 * q + c);
            }
        }
    }
}

/// The pattern of the `(col, row)` pairs (sorted and deduplicated here) of an `n x n`
/// matrix, column by column.
pub(super) fn csc(n: usize, entries: &mut Vec<(u32, u32)>) -> SymbolicSparseColMat<usize> {
    entries.sort_unstable();
    entries.dedup();
    let mut col_ptr = vec![0usize; n + 1];
    let mut row_idx = Vec::with_capacity(entries.len());
    for &(c, r) in entries.iter() {
        col_ptr[c as usize + 1] += 1;
        row_idx.push(r as usize);
    }
    for c in 0..n {
        col_ptr[c + 1] += col_ptr[c];
    }
    SymbolicSparseColMat::new_checked(n, n, col_ptr, None, row_idx)
}

/// The slots of every element's blocks (in the domain `domain_of_element(e)`) and of
/// every diagonal entry (in `domain_of_dof(d)`), in a value array of `nnz` entries.
pub(super) fn layout<'d>(
    elements: &[Element],
    domain_of_element: impl Fn(usize) -> &'d Domain,
    domain_of_dof: impl Fn(usize) -> &'d Domain,
    n: usize,
    nnz: usize,
) -> Layout {
    let mut slots = Vec::new();
    let mut slot_start = Vec::with_capacity(elements.len() + 1);
    slot_start.push(0u32);
    for (e, el) in elements.iter().enumerate() {
        let d = domain_of_element(e);
        element_entries(el, |r, c| slots.push(d.global_slot(r, c)));
        slot_start.push(slots.len() as u32);
    }
    let diag_slots = (0..n).map(|g| domain_of_dof(g).global_slot(g, g)).collect();
    Layout {
        slots,
        slot_start,
        diag_slots,
        nnz,
    }
}
