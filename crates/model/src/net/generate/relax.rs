//! Heights of the free nodes that no tie holds.
//!
//! A free node of a curved net needs a tie: on a strictly convex surface every neighbour of
//! a node lies on one side of its tangent plane, so tensions alone cannot balance it (no
//! positive combination of the element directions vanishes). A node without a tie is
//! therefore placed where its own elements balance it along the ring axis: with force
//! densities `q_ij = t_ij / L_ij` and the net's uniform target tension, the height `y_i`
//! solves
//!
//! ```text
//! sum_j w_ij (y_j - y_i) = 0,   w_ij = 1 / d_ij   (d_ij the plan length of edge ij)
//! ```
//!
//! for every untied node `i`, the tied nodes staying on their paraboloid and the rim on its
//! batten ends: a discrete harmonic surface, which lies within the heights that bound it
//! (so the nets cannot cross). The plan length stands for `L_ij` (the slopes of the nets
//! are small); form finding then finds the exact tensions. The symmetric positive definite
//! system is solved by conjugate gradients with a Jacobi preconditioner.

use super::lattice::LatticeEnd;

/// Relative residual at which the conjugate gradients stop [-]: rounding level.
const RELAX_TOLERANCE: f64 = 1e-14;

/// The heights of a net's free nodes: `fixed[i]` where it is given (tied nodes), the
/// balanced heights above elsewhere. `edges` are the net's lattice edges, `weights` their
/// `1/d_ij` [1/m], `rim_height` the height of the batten ends the net's rim joins [m].
pub(super) fn relaxed_heights(
    fixed: &[Option<f64>],
    edges: &[(LatticeEnd, LatticeEnd)],
    weights: &[f64],
    rim_height: f64,
) -> Vec<f64> {
    let mut unknown = vec![usize::MAX; fixed.len()];
    let mut count = 0;
    for (i, f) in fixed.iter().enumerate() {
        if f.is_none() {
            unknown[i] = count;
            count += 1;
        }
    }
    let mut heights: Vec<f64> = fixed.iter().map(|f| f.unwrap_or(0.0)).collect();
    if count == 0 {
        return heights;
    }
    // The system `K y = b` over the unknowns: `K` from its diagonal and the edges between
    // two unknowns, `b` from the edges to known heights.
    let mut diagonal = vec![0.0; count];
    let mut rhs = vec![0.0; count];
    let mut couplings: Vec<(usize, usize, f64)> = Vec::new();
    let known = |end: LatticeEnd| match end {
        LatticeEnd::Rim(_) => Some(rim_height),
        LatticeEnd::Free(i) => fixed[i],
    };
    let index = |end: LatticeEnd| match end {
        LatticeEnd::Free(i) if fixed[i].is_none() => Some(unknown[i]),
        _ => None,
    };
    for (&(a, b), &w) in edges.iter().zip(weights) {
        match (index(a), index(b)) {
            (Some(u), Some(v)) => {
                diagonal[u] += w;
                diagonal[v] += w;
                couplings.push((u, v, w));
            }
            (Some(u), None) => {
                diagonal[u] += w;
                rhs[u] += w * known(b).unwrap_or(0.0);
            }
            (None, Some(v)) => {
                diagonal[v] += w;
                rhs[v] += w * known(a).unwrap_or(0.0);
            }
            (None, None) => {}
        }
    }
    let apply = |y: &[f64], out: &mut [f64]| {
        for (o, (&d, &v)) in out.iter_mut().zip(diagonal.iter().zip(y)) {
            *o = d * v;
        }
        for &(u, v, w) in &couplings {
            out[u] -= w * y[v];
            out[v] -= w * y[u];
        }
    };
    let y = conjugate_gradients(apply, &diagonal, &rhs, 20 * count + 100);
    for (i, &u) in unknown.iter().enumerate() {
        if u != usize::MAX {
            heights[i] = y[u];
        }
    }
    heights
}

/// Solves `K y = b` for a symmetric positive definite `K` given by `apply` and its
/// `diagonal` (the Jacobi preconditioner), from `y = 0`, to [`RELAX_TOLERANCE`] of `|b|`
/// or `max_iterations`.
fn conjugate_gradients(
    apply: impl Fn(&[f64], &mut [f64]),
    diagonal: &[f64],
    b: &[f64],
    max_iterations: usize,
) -> Vec<f64> {
    let dot = |u: &[f64], v: &[f64]| u.iter().zip(v).map(|(a, b)| a * b).sum::<f64>();
    let n = b.len();
    let mut y = vec![0.0; n];
    let mut r = b.to_vec();
    let mut z: Vec<f64> = r.iter().zip(diagonal).map(|(r, d)| r / d).collect();
    let mut p = z.clone();
    let mut kp = vec![0.0; n];
    let mut rz = dot(&r, &z);
    let target = RELAX_TOLERANCE * dot(b, b).sqrt();
    for _ in 0..max_iterations {
        if dot(&r, &r).sqrt() <= target {
            break;
        }
        apply(&p, &mut kp);
        let alpha = rz / dot(&p, &kp);
        for i in 0..n {
            y[i] += alpha * p[i];
            r[i] -= alpha * kp[i];
            z[i] = r[i] / diagonal[i];
        }
        let rz_next = dot(&r, &z);
        let beta = rz_next / rz;
        rz = rz_next;
        for i in 0..n {
            p[i] = z[i] + beta * p[i];
        }
    }
    y
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_chain_between_two_heights_is_straight() {
        // Free nodes 0..=4 in a chain, node 0 fixed at 1 m, node 4 joined to the rim at
        // 0 m, unit weights: the harmonic heights fall linearly, 1 - i/5.
        let fixed = [Some(1.0), None, None, None, None];
        let mut edges: Vec<(LatticeEnd, LatticeEnd)> = (0..4)
            .map(|i| (LatticeEnd::Free(i), LatticeEnd::Free(i + 1)))
            .collect();
        edges.push((LatticeEnd::Free(4), LatticeEnd::Rim(1)));
        let heights = relaxed_heights(&fixed, &edges, &[1.0; 5], 0.0);
        for (i, h) in heights.iter().enumerate() {
            assert!((h - (1.0 - i as f64 / 5.0)).abs() < 1e-14, "{i}: {h}");
        }
    }

    #[test]
    fn weights_are_force_densities() {
        // One unknown between a fixed node at 2 m (weight 3) and the rim at 0 (weight 1):
        // 3 (2 - y) = y, y = 1.5.
        let edges = [
            (LatticeEnd::Free(0), LatticeEnd::Free(1)),
            (LatticeEnd::Free(1), LatticeEnd::Rim(2)),
        ];
        let heights = relaxed_heights(&[Some(2.0), None], &edges, &[3.0, 1.0], 0.0);
        assert!((heights[1] - 1.5).abs() < 1e-15);
    }
}
