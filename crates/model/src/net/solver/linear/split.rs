//! The split of a net's matrix in two domains joined by a separator, factorised and solved
//! on two threads.
//!
//! A median cut of the free nodes (along the axis with the smallest separator) gives two
//! sets `A` and `B` that no element joins, and the separator `S`: the nodes of the upper
//! side with a neighbour below the cut. Every element goes to one domain (`A` when it
//! touches `A` or lies in `S`, else `B`), so the matrix is the sum `K = K^A + K^B` of two
//! element sums, each positive semi-definite on its own dofs `A + S` and `B + S`. Each
//! domain's matrix is factorised with its separator dofs ordered last (its interior by
//! nested dissection); the separator block of its factor then holds
//! `L_SS L_SS^T = K^X_SS + c I - K_SX K_XX^{-1} K_XS`, the domain's Schur complement on
//! `S` plus the shift `c` that keeps it definite when `S` is held by the other domain
//! alone. The two shares, less the shifts, add up to the Schur complement of the whole
//! matrix, which is dense (a few hundred dofs across a net) and factorised by a dense
//! Cholesky. A solve is a forward substitution in both domains at once, the dense solve
//! on `S`, and a back substitution in both at once (block Gaussian elimination; the
//! shifts cancel, see [`Split::solve`]).
//!
//! The split is exact block elimination, so its solutions agree with the whole
//! factorisation's to rounding. It pays on large nets, where one factorisation takes tens of
//! milliseconds and the two domains run on the machine's two cores; its factors hold 7-17 %
//! more entries than the whole one (each domain's ordering is held to its own half; the
//! interiors are ordered by nested dissection, [`nested_dissection`]).
//!
//! ## Reference
//! A. George, "Nested dissection of a regular finite element mesh", SIAM J. Numer. Anal.
//! 10 (1973) 345-363 (one level of it); B. Smith, P. Bjørstad, W. Gropp, *Domain
//! Decomposition*, Cambridge 1996, Ch. 4 (the Schur complement on the interface).

use std::thread;

use faer::dyn_stack::{MemBuffer, MemStack, StackReq};
use faer::linalg::cholesky::llt::factor::LltRegularization;
use faer::linalg::matmul::triangular::{BlockStructure, matmul};
use faer::reborrow::ReborrowMut;
use faer::{Accum, Conj, Mat, MatMut, MatRef};

use faer::sparse::linalg::cholesky::SymmetricOrdering;

use super::super::{PAR, SolveError};
use super::Domain;
use super::layout::{Layout, layout};
use super::ordering::{A, B, Graph, SEP, nested_dissection};
use crate::net::file::{Element, NodeIndex};

/// Runs `fa` here and `fb` on a second thread at the same time, or after `fa` when no
/// thread can be started. A panic in `fb` is a bug, not a result: it is passed on.
fn on_two_threads<RA, RB: Send>(
    fa: impl FnOnce() -> RA,
    fb: impl FnOnce() -> RB + Send,
) -> (RA, RB) {
    // Whoever runs `fb` takes it from here: the thread, or this one when the thread does
    // not start (a failed spawn drops its closure, so `fb` cannot live in it).
    let slot = std::sync::Mutex::new(Some(fb));
    let take = || {
        slot.lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner)
            .take()
            .expect("fb runs once")
    };
    thread::scope(
        |s| match thread::Builder::new().spawn_scoped(s, || take()()) {
            Ok(handle) => {
                let ra = fa();
                let rb = handle
                    .join()
                    .unwrap_or_else(|payload| std::panic::resume_unwind(payload));
                (ra, rb)
            }
            Err(_) => {
                let ra = fa();
                (ra, take()())
            }
        },
    )
}

/// Two domains and the dense factor of their separator's Schur complement.
pub(super) struct Split {
    pub(super) a: Domain,
    pub(super) b: Domain,
    /// Cholesky factor of the Schur complement (lower triangle).
    schur: Mat<f64>,
    schur_stack: MemBuffer,
    /// Global dofs of the separator.
    pub(super) sep_global: Vec<u32>,
    g: Vec<f64>,
}

impl Split {
    /// Lays out and analyses the two domains of the cut `side` (each free node's [`A`],
    /// [`B`] or [`SEP`]): every element goes to `A` when it touches `A` or lies in the
    /// separator, else to `B`; each domain's interior is ordered by nested dissection, its
    /// separator dofs last.
    pub(super) fn new(
        free_nodes: usize,
        elements: &[Element],
        side: &[u8],
        graph: &mut Graph,
    ) -> Result<(Self, Layout), SolveError> {
        let n = 3 * free_nodes;
        let element_side: Vec<u8> = elements
            .iter()
            .map(|el| {
                let mut s = SEP;
                for end in [el.a, el.b] {
                    if let NodeIndex::Free(i) = end
                        && side[i] != SEP
                    {
                        s = side[i];
                    }
                }
                if s == SEP { A } else { s }
            })
            .collect();
        let sep_nodes: Vec<usize> = (0..free_nodes).filter(|&i| side[i] == SEP).collect();
        let sep_global: Vec<u32> = sep_nodes
            .iter()
            .flat_map(|&i| (0..3).map(move |r| (3 * i + r) as u32))
            .collect();
        let mut domains = Vec::with_capacity(2);
        let mut offset = 0;
        for which in [A, B] {
            let interior: Vec<usize> = (0..free_nodes).filter(|&i| side[i] == which).collect();
            let els: Vec<&Element> = elements
                .iter()
                .zip(&element_side)
                .filter(|(_, s)| **s == which)
                .map(|(e, _)| e)
                .collect();
            // Nested dissection of the interior gives the order of its dofs.
            let mut global: Vec<u32> = nested_dissection(graph, &interior)
                .iter()
                .flat_map(|&i| (0..3).map(move |r| (3 * i + r) as u32))
                .collect();
            let sep = global.len();
            global.extend_from_slice(&sep_global);
            let mut domain = Domain::new(n, global, sep, &els, SymmetricOrdering::Identity, true)?;
            domain.offset = offset;
            offset += domain.nnz();
            domains.push(domain);
        }
        let b = domains.pop().expect("two domains");
        let a = domains.pop().expect("two domains");
        let layout = layout(
            elements,
            |e| if element_side[e] == A { &a } else { &b },
            |d| if side[d / 3] == B { &b } else { &a },
            n,
            offset,
        );
        let ns = sep_global.len();
        let schur_stack = MemBuffer::try_new(StackReq::any_of(&[
            faer::linalg::cholesky::llt::factor::cholesky_in_place_scratch::<f64>(
                ns,
                PAR,
                Default::default(),
            ),
            faer::linalg::cholesky::llt::solve::solve_in_place_scratch::<f64>(ns, 1, PAR),
        ]))
        .map_err(|e| SolveError::Factorisation(format!("workspace: {e:?}")))?;
        Ok((
            Self {
                a,
                b,
                schur: Mat::zeros(ns, ns),
                schur_stack,
                sep_global,
                g: vec![0.0; ns],
            },
            layout,
        ))
    }

    pub(super) fn factor(&mut self, values: &mut [f64]) -> Result<(), SolveError> {
        let (va, vb) = values.split_at_mut(self.b.offset);
        let (a, b) = (&mut self.a, &mut self.b);
        let (ra, rb) = on_two_threads(|| a.factor(va), || b.factor(vb));
        ra?;
        rb?;
        let ns = self.sep_global.len();
        for j in 0..ns {
            for i in j..ns {
                self.schur[(i, j)] = self.a.schur[(i, j)] + self.b.schur[(i, j)];
            }
        }
        faer::linalg::cholesky::llt::factor::cholesky_in_place(
            self.schur.as_mut(),
            LltRegularization::default(),
            PAR,
            MemStack::new(&mut self.schur_stack),
            Default::default(),
        )
        .map_err(|e| SolveError::Factorisation(format!("separator: {e:?}")))?;
        Ok(())
    }

    /// Block elimination. The forward substitutions give `L^X_SS w^X_S = b^X_S - K_SX
    /// K_XX^{-1} b_X` (the whole `b_S` is given to `A`), whose sum over both domains is
    /// the right-hand side of the separator's system; the back substitutions from
    /// `L^X_SS^T x_S` give `x_X = K_XX^{-1} (b_X - K_XS x_S)`. The shifts `c` enter only
    /// `L_SS`, which is used consistently in both, so they cancel.
    pub(super) fn solve(&mut self, rhs: &mut [f64]) {
        let ns = self.sep_global.len();
        for d in [&mut self.a, &mut self.b] {
            for (w, &g) in d.work.iter_mut().zip(&d.global) {
                *w = rhs[g as usize];
            }
        }
        self.b.work[self.b.sep..].fill(0.0);
        let (a, b) = (&mut self.a, &mut self.b);
        on_two_threads(|| a.substitute(false), || b.substitute(false));
        // g = L^A_SS w^A_S + L^B_SS w^B_S (lower triangular products).
        let mut g = MatMut::from_column_major_slice_mut(&mut self.g, ns, 1);
        for (d, accum) in [(&self.a, Accum::Replace), (&self.b, Accum::Add)] {
            matmul(
                g.rb_mut(),
                BlockStructure::Rectangular,
                accum,
                d.l_ss.as_ref(),
                BlockStructure::TriangularLower,
                MatRef::from_column_major_slice(&d.work[d.sep..], ns, 1),
                BlockStructure::Rectangular,
                1.0,
                PAR,
            );
        }
        faer::linalg::cholesky::llt::solve::solve_in_place_with_conj(
            self.schur.as_ref(),
            Conj::No,
            MatMut::from_column_major_slice_mut(&mut self.g, ns, 1),
            PAR,
            MemStack::new(&mut self.schur_stack),
        );
        // The back substitutions start from L^X_SS^T x_S.
        for d in [&mut self.a, &mut self.b] {
            matmul(
                MatMut::from_column_major_slice_mut(&mut d.work[d.sep..], ns, 1),
                BlockStructure::Rectangular,
                Accum::Replace,
                d.l_ss.as_ref().transpose(),
                BlockStructure::TriangularUpper,
                MatRef::from_column_major_slice(&self.g, ns, 1),
                BlockStructure::Rectangular,
                1.0,
                PAR,
            );
        }
        let (a, b) = (&mut self.a, &mut self.b);
        on_two_threads(|| a.substitute(true), || b.substitute(true));
        for d in [&self.a, &self.b] {
            for (&w, &g) in d.work[..d.sep].iter().zip(&d.global) {
                rhs[g as usize] = w;
            }
        }
        for (&x, &g) in self.g.iter().zip(&self.sep_global) {
            rhs[g as usize] = x;
        }
    }
}
