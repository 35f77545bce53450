//! The net as a system of equations: the elastic energy `E_c(x, phi)` of the free
//! coordinates `x` at a deployment angle, its gradient (the node force residual) and its
//! Hessian (the tangent stiffness), assembled into the value slots of the solver's sparse
//! factorisation; the tangent `dx/dphi` of the equilibrium path and the envelope slope.
//!
//! For an element `e` from node `a` to node `b` with chord `C_e = r_b - r_a`, length
//! `L_e = |C_e|`, stiffness `k_e` and rest length `l_e`,
//!
//! ```text
//! t_e = k_e max(L_e - l_e, 0),     E_c = sum_e t_e^2 / (2 k_e),                 (Eq. 24)
//! dE_c/dx_i = sum_e -t_e u_e (u_e the unit chord from i to the other end),
//! K_e = k_e u u^T + (t_e / L_e)(I - u u^T)  (zero for a slack element),
//! ```
//!
//! and the same with the smoothed tension law [`smooth_law`] when a smoothing `delta > 0`
//! is given (the Newton iteration steps on it; every reported quantity is exact).
//!
//! ## Reference
//! `docs/model.md`, "Cable net".

use nalgebra::{Matrix3, Vector3};

use super::linear::{Factor, Layout};
use super::{Equilibrium, SLACK_FRACTION, SolveError, UPPER};
use crate::net::file::{Element, Net, NodeIndex};
use crate::truss::{NodeForm, Truss};

/// Energy and tension statistics of a state (the gradient goes to a buffer of the caller).
#[derive(Debug, Clone, Copy)]
pub(super) struct Eval {
    /// `E_c` [J], of the exact law or of the smoothed one.
    pub energy: f64,
    /// Largest tension of the exact law [N] and its element.
    pub max_tension: f64,
    pub max_tension_element: usize,
    /// Elements at most [`SLACK_FRACTION`] of the tension scale.
    pub slack: usize,
}

/// Beyond `|s| > SMOOTH_CUTOFF d` the exact law stands for the smoothed one [-]: the
/// smoothed tension there differs from the exact one by less than `k d / (4
/// SMOOTH_CUTOFF)`.
const SMOOTH_CUTOFF: f64 = 1e3;

/// The relative residual at which [`NetSystem::tangent_refined`] stops refining [-].
const TANGENT_TOLERANCE: f64 = 1e-6;

/// One net on one truss as a system of equations: its elements in index form, the
/// boundary nodes' motion, the slot layout and values of its matrix, and the sparse factor.
pub(super) struct NetSystem {
    /// Free nodes; the system has `3 * free_nodes` unknowns, node-major.
    free_nodes: usize,
    pub elements: Vec<Element>,
    /// The motion of each boundary node (a batten end of the truss).
    boundary_forms: Vec<NodeForm>,
    /// Where each element block and each diagonal entry goes in `values`.
    layout: Layout,
    /// The assembled matrix, laid out by `layout` (one triangle).
    values: Vec<f64>,
    factor: Factor,
    /// Whether `factor` holds a numeric factorisation (the last one succeeded).
    has_factor: bool,
    /// Numeric factorisations so far.
    factorisations: usize,
    /// Largest element stiffness [N/m].
    pub k_max: f64,
    /// Mean rest length [m] (1 m while no rest length is known).
    pub l_mean: f64,
    /// Tension scale of the slack count [N], > 0.
    pub tension_scale: f64,
}

impl std::fmt::Debug for NetSystem {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("NetSystem")
            .field("free_nodes", &self.free_nodes)
            .field("elements", &self.elements.len())
            .field("nnz", &self.values.len())
            .field("factor_nnz", &self.factor.sparsity().1)
            .field("factor", &self.factor)
            .finish()
    }
}

impl NetSystem {
    /// Lays out and analyses the net's sparsity pattern on the given truss (split in two
    /// domains from `split_min_free` free nodes on). Elements with a NaN rest length
    /// (before form finding) are allowed here; solving needs rest lengths.
    pub fn new(
        net: &Net,
        truss: &Truss,
        split_min_free: usize,
        tension_scale: f64,
    ) -> Result<Self, SolveError> {
        let free_nodes = net.free_count();
        let (factor, layout) = Factor::new(
            free_nodes,
            &net.free_positions,
            &net.elements,
            split_min_free,
        )?;
        let boundary_forms = net.boundary.iter().map(|&b| truss.node_form(b)).collect();
        let k_max = net.elements.iter().map(|e| e.stiffness).fold(0.0, f64::max);
        let finite_l: Vec<f64> = net
            .elements
            .iter()
            .map(|e| e.rest_length)
            .filter(|l| l.is_finite())
            .collect();
        let l_mean = if finite_l.is_empty() {
            1.0
        } else {
            finite_l.iter().sum::<f64>() / finite_l.len() as f64
        };
        Ok(Self {
            free_nodes,
            elements: net.elements.clone(),
            boundary_forms,
            values: vec![0.0; layout.nnz],
            layout,
            factor,
            has_factor: false,
            factorisations: 0,
            k_max,
            l_mean,
            tension_scale,
        })
    }

    /// Number of free nodes.
    pub fn free_count(&self) -> usize {
        self.free_nodes
    }
    pub fn element_count(&self) -> usize {
        self.elements.len()
    }
    /// Sparse factorisations done so far (Newton steps and retries, form finding).
    pub fn factorisations(&self) -> usize {
        self.factorisations
    }
    /// Stored entries of `H` (one triangle) and of its Cholesky factor(s).
    pub fn sparsity(&self) -> (usize, usize) {
        self.factor.sparsity()
    }
    /// Floating-point operations of one numeric factorisation (the sum of squared column
    /// counts, and a third of the cube of a split's dense separator; NaN for a simplicial
    /// factor).
    pub fn factor_flops(&self) -> f64 {
        self.factor.flops()
    }
    /// Dofs of the separator between the two domains of a split solver (0 when whole).
    pub fn separator_dofs(&self) -> usize {
        self.factor.separator_dofs()
    }
    /// The elements in index form.
    pub fn elements(&self) -> &[Element] {
        &self.elements
    }
    /// Replaces the rest lengths (same element order as the net).
    pub fn set_rest_lengths(&mut self, rest: &[f64]) {
        for (e, &l) in self.elements.iter_mut().zip(rest) {
            e.rest_length = l;
        }
        let n = rest.len().max(1) as f64;
        self.l_mean = rest.iter().sum::<f64>() / n;
    }

    /// Boundary node positions at `phi` [m].
    pub fn boundary_positions(&self, phi: f64) -> Vec<Vector3<f64>> {
        self.boundary_forms
            .iter()
            .map(|f| f.position(phi))
            .collect()
    }
    /// Boundary node velocities `dr/dphi` at `phi` [m/rad].
    pub fn boundary_velocities(&self, phi: f64) -> Vec<Vector3<f64>> {
        self.boundary_forms
            .iter()
            .map(|f| f.velocity(phi))
            .collect()
    }

    #[inline]
    fn position(x: &[f64], boundary: &[Vector3<f64>], ix: NodeIndex) -> Vector3<f64> {
        match ix {
            NodeIndex::Free(i) => Vector3::new(x[3 * i], x[3 * i + 1], x[3 * i + 2]),
            NodeIndex::Boundary(b) => boundary[b],
        }
    }

    /// Chord `C = r_b - r_a`, its length and the tension of element `e`.
    #[inline]
    pub fn chord(
        &self,
        x: &[f64],
        boundary: &[Vector3<f64>],
        e: &Element,
    ) -> (Vector3<f64>, f64, f64) {
        let d = Self::position(x, boundary, e.b) - Self::position(x, boundary, e.a);
        let len = d.norm();
        let t = e.stiffness * (len - e.rest_length).max(0.0);
        (d, len, t)
    }

    /// Energy and, if asked, the gradient with respect to the free coordinates, of the
    /// exact law (`delta = 0`) or of the smoothed one. The tension statistics are always
    /// those of the exact law.
    pub fn evaluate(
        &self,
        x: &[f64],
        boundary: &[Vector3<f64>],
        grad: Option<&mut [f64]>,
        delta: f64,
    ) -> Eval {
        let mut out = Eval {
            energy: 0.0,
            max_tension: 0.0,
            max_tension_element: 0,
            slack: 0,
        };
        let mut grad = grad;
        if let Some(g) = grad.as_deref_mut() {
            g.fill(0.0);
        }
        let slack_below = SLACK_FRACTION * self.tension_scale;
        for (k, e) in self.elements.iter().enumerate() {
            let (d, len, t) = self.chord(x, boundary, e);
            if t <= slack_below {
                out.slack += 1;
            }
            if t > out.max_tension {
                out.max_tension = t;
                out.max_tension_element = k;
            }
            let (t, energy) = match smooth_law(len - e.rest_length, e.stiffness, delta) {
                Some((ts, psi, _)) => (ts, psi),
                None if delta == 0.0 => (t, 0.5 * t * t / e.stiffness),
                None => (
                    t,
                    0.5 * t * t / e.stiffness + smooth_offset(e.stiffness, delta, t > 0.0),
                ),
            };
            out.energy += energy;
            if t <= 0.0 {
                continue;
            }
            if let Some(g) = grad.as_deref_mut() {
                let f = d * (t / len);
                if let NodeIndex::Free(a) = e.a {
                    g[3 * a] -= f.x;
                    g[3 * a + 1] -= f.y;
                    g[3 * a + 2] -= f.z;
                }
                if let NodeIndex::Free(b) = e.b {
                    g[3 * b] += f.x;
                    g[3 * b + 1] += f.y;
                    g[3 * b + 2] += f.z;
                }
            }
        }
        out
    }

    /// Largest per-node force residual `max_i |g_i|` [N]; NaN when any component is NaN
    /// (`f64::max` would drop it, and the callers' finiteness checks would pass a NaN
    /// state).
    pub fn residual(grad: &[f64]) -> f64 {
        grad.chunks_exact(3)
            .map(|g| (g[0] * g[0] + g[1] * g[1] + g[2] * g[2]).sqrt())
            .fold(0.0, |m: f64, r| {
                if m.is_nan() || r.is_nan() {
                    f64::NAN
                } else {
                    m.max(r)
                }
            })
    }

    /// Element stiffness block `K_e = k_a u u^T + (t/L)(I - u u^T)`, `k_a = dt/dL`.
    #[inline]
    pub fn block(d: &Vector3<f64>, len: f64, t: f64, k: f64) -> Matrix3<f64> {
        let u = d / len;
        let uu = u * u.transpose();
        uu * (k - t / len) + Matrix3::identity() * (t / len)
    }

    /// Adds `sign * m` to the blocks of element `e` (diagonal blocks `+m`, coupling `-m`).
    #[inline]
    fn scatter(&mut self, e: usize, m: &Matrix3<f64>) {
        let s0 = self.layout.slot_start[e] as usize;
        let s1 = self.layout.slot_start[e + 1] as usize;
        let el = self.elements[e];
        let mut s = s0;
        for end in [el.a, el.b] {
            if let NodeIndex::Free(_) = end {
                for (r, c) in UPPER {
                    self.values[self.layout.slots[s] as usize] += m[(r, c)];
                    s += 1;
                }
            }
        }
        if s < s1 {
            // Coupling block between the two free ends: -m (symmetric, so the orientation
            // of the pair does not matter).
            for r in 0..3 {
                for c in 0..3 {
                    self.values[self.layout.slots[s] as usize] -= m[(r, c)];
                    s += 1;
                }
            }
        }
    }

    /// Assembles `H_d + mu I` at `x` (one triangle), `H_d` the Hessian of the energy with
    /// the law of smoothing `delta` [m].
    pub fn assemble(&mut self, x: &[f64], boundary: &[Vector3<f64>], mu: f64, delta: f64) {
        self.values.fill(0.0);
        for e in 0..self.elements.len() {
            let el = self.elements[e];
            if matches!(
                (el.a, el.b),
                (NodeIndex::Boundary(_), NodeIndex::Boundary(_))
            ) {
                continue;
            }
            let (d, len, t) = self.chord(x, boundary, &el);
            let (t, axial) = match smooth_law(len - el.rest_length, el.stiffness, delta) {
                Some((ts, _, dt)) => (ts, dt),
                None if t > 0.0 => (t, el.stiffness),
                None => continue,
            };
            if axial <= 1e-14 * el.stiffness && t <= 1e-14 * el.stiffness * len {
                continue;
            }
            let m = Self::block(&d, len, t, axial);
            self.scatter(e, &m);
        }
        for &s in &self.layout.diag_slots {
            self.values[s as usize] += mu;
        }
    }

    /// Assembles a matrix from per-element blocks given by `block(e)` (the interior-point
    /// iteration's, form finding's), plus `shift` on the diagonal, and factorises it.
    /// Elements between two boundary nodes have no block in the matrix and are skipped.
    pub fn factor_blocks(
        &mut self,
        block: impl Fn(usize) -> Option<Matrix3<f64>>,
        shift: f64,
    ) -> Result<(), SolveError> {
        self.values.fill(0.0);
        for e in 0..self.elements.len() {
            let el = self.elements[e];
            if matches!(
                (el.a, el.b),
                (NodeIndex::Boundary(_), NodeIndex::Boundary(_))
            ) {
                continue;
            }
            if let Some(m) = block(e) {
                self.scatter(e, &m);
            }
        }
        for &s in &self.layout.diag_slots {
            self.values[s as usize] += shift;
        }
        self.factor()
    }

    /// Numeric factorisation of the assembled values.
    pub fn factor(&mut self) -> Result<(), SolveError> {
        self.factorisations += 1;
        self.has_factor = false;
        self.factor.factor(&mut self.values)?;
        self.has_factor = true;
        Ok(())
    }

    /// Solves with the last factorisation in place.
    pub fn solve_in_place(&mut self, rhs: &mut [f64]) {
        self.factor.solve_in_place(rhs);
    }

    /// The step `p = -F^{-1} g` with the factorisation `F` in place; returns the slope
    /// `g . p` (negative for a descent direction).
    pub fn newton_direction(&mut self, g: &[f64], p: &mut [f64]) -> f64 {
        for (pi, gi) in p.iter_mut().zip(g) {
            *pi = -gi;
        }
        self.solve_in_place(p);
        p.iter().zip(g).map(|(a, b)| a * b).sum()
    }

    /// The residual a solve must reach [N]: [`SolverOptions::residual_tolerance`] times the
    /// largest tension at the point, or the tension scale when that is larger.
    /// Whether a factorisation is available for [`Self::tangent`].
    pub fn has_factor(&self) -> bool {
        self.has_factor
    }

    /// Tangent `dx/dphi` at `(x, phi)` from the last factorisation: the solution of
    /// `H dx = sum_e K_e dr_b/dphi` over elements with a free and a boundary end.
    pub fn tangent(&mut self, x: &[f64], phi: f64) -> Option<Vec<f64>> {
        self.tangent_refined(x, phi, 0)
    }

    /// [`Self::tangent`] with `H` the exact stiffness at `(x, phi)`: the last factorisation
    /// may be of an earlier iterate or angle (Newton reuses factorisations), smoothed, or of
    /// the interior point, so up to `refinements` steps of iterative refinement follow, while
    /// each at least halves the relative residual and it is above [`TANGENT_TOLERANCE`]; a
    /// step that raises the residual is undone. (On the paper's 12-bay net, whose curve
    /// reuses factorisations over many angles, the unrefined tangent's `E''` is off enough
    /// to make the quintic error estimate take 182 angles instead of 36.)
    pub fn tangent_refined(&mut self, x: &[f64], phi: f64, refinements: usize) -> Option<Vec<f64>> {
        if !self.has_factor {
            return None;
        }
        let boundary = self.boundary_positions(phi);
        let velocities = self.boundary_velocities(phi);
        let mut rhs = vec![0.0; 3 * self.free_nodes];
        for e in &self.elements {
            let (free, b) = match (e.a, e.b) {
                (NodeIndex::Free(a), NodeIndex::Boundary(b))
                | (NodeIndex::Boundary(b), NodeIndex::Free(a)) => (a, b),
                _ => continue,
            };
            let (d, len, t) = self.chord(x, &boundary, e);
            if t <= 0.0 {
                continue;
            }
            let v = Self::block(&d, len, t, e.stiffness) * velocities[b];
            rhs[3 * free] += v.x;
            rhs[3 * free + 1] += v.y;
            rhs[3 * free + 2] += v.z;
        }
        let b = if refinements > 0 {
            rhs.clone()
        } else {
            Vec::new()
        };
        self.solve_in_place(&mut rhs);
        if !rhs.iter().all(|v| v.is_finite()) {
            return None;
        }
        if refinements == 0 {
            return Some(rhs);
        }
        let norm = |v: &[f64]| v.iter().map(|a| a * a).sum::<f64>().sqrt();
        let b_norm = norm(&b);
        let mut r = vec![0.0; b.len()];
        let mut previous = rhs.clone();
        let mut best = f64::INFINITY;
        for k in 0..=refinements {
            self.stiffness_product(x, &boundary, &rhs, &mut r);
            for (ri, bi) in r.iter_mut().zip(&b) {
                *ri = bi - *ri;
            }
            let rel = norm(&r) / b_norm.max(f64::MIN_POSITIVE);
            if rel > best {
                // The last correction made it worse (a factorisation far from this
                // stiffness): the iterate before it is the best.
                rhs.copy_from_slice(&previous);
                break;
            }
            if rel <= TANGENT_TOLERANCE || rel >= 0.5 * best || k == refinements {
                break;
            }
            best = rel;
            self.solve_in_place(&mut r);
            if !r.iter().all(|v| v.is_finite()) {
                break;
            }
            previous.copy_from_slice(&rhs);
            for (xi, ri) in rhs.iter_mut().zip(&r) {
                *xi += ri;
            }
        }
        Some(rhs)
    }

    /// `out = H v` with `H` the exact stiffness of the free coordinates at `(x, boundary)`
    /// (taut elements' tangent blocks; slack ones add nothing).
    fn stiffness_product(&self, x: &[f64], boundary: &[Vector3<f64>], v: &[f64], out: &mut [f64]) {
        out.fill(0.0);
        let at = |ix: NodeIndex| match ix {
            NodeIndex::Free(i) => Vector3::new(v[3 * i], v[3 * i + 1], v[3 * i + 2]),
            NodeIndex::Boundary(_) => Vector3::zeros(),
        };
        for e in &self.elements {
            let (d, len, t) = self.chord(x, boundary, e);
            if t <= 0.0 {
                continue;
            }
            let f = Self::block(&d, len, t, e.stiffness) * (at(e.b) - at(e.a));
            if let NodeIndex::Free(b) = e.b {
                out[3 * b] += f.x;
                out[3 * b + 1] += f.y;
                out[3 * b + 2] += f.z;
            }
            if let NodeIndex::Free(a) = e.a {
                out[3 * a] -= f.x;
                out[3 * a + 1] -= f.y;
                out[3 * a + 2] -= f.z;
            }
        }
    }

    /// The state at `(x, phi)` as it is (no solve): energy, envelope slope, residual,
    /// tensions. For an `x` that is not an equilibrium the slope is not exact.
    pub fn state(&self, x: &[f64], phi: f64, iterations: usize) -> Equilibrium {
        let boundary = self.boundary_positions(phi);
        let mut g = vec![0.0; 3 * self.free_nodes];
        let eval = self.evaluate(x, &boundary, Some(&mut g), 0.0);
        Equilibrium {
            phi,
            energy: eval.energy,
            derivative: self.envelope_derivative(x, phi),
            max_residual: Self::residual(&g),
            max_tension: eval.max_tension,
            max_tension_element: eval.max_tension_element,
            slack: eval.slack,
            iterations,
            interior_iterations: 0,
        }
    }

    /// `E_c` at `(x, phi)` without solving [J].
    pub fn energy(&self, x: &[f64], phi: f64) -> f64 {
        let boundary = self.boundary_positions(phi);
        self.evaluate(x, &boundary, None, 0.0).energy
    }

    /// Element tensions at `(x, phi)` [N], element order.
    pub fn tensions(&self, x: &[f64], phi: f64) -> Vec<f64> {
        let boundary = self.boundary_positions(phi);
        self.elements
            .iter()
            .map(|e| self.chord(x, &boundary, e).2)
            .collect()
    }

    /// Largest free-node force residual at `(x, phi)` [N].
    pub fn max_residual(&self, x: &[f64], phi: f64) -> f64 {
        let boundary = self.boundary_positions(phi);
        let mut g = vec![0.0; 3 * self.free_nodes];
        self.evaluate(x, &boundary, Some(&mut g), 0.0);
        Self::residual(&g)
    }

    /// `dE_c/dphi = sum_b f_b . dr_b/dphi` at `(x, phi)` (exact at an equilibrium) [J/rad].
    pub fn envelope_derivative(&self, x: &[f64], phi: f64) -> f64 {
        let boundary = self.boundary_positions(phi);
        let velocities = self.boundary_velocities(phi);
        let mut s = 0.0;
        for e in &self.elements {
            let (d, len, t) = self.chord(x, &boundary, e);
            if t <= 0.0 {
                continue;
            }
            let f = d * (t / len); // dE/dr_b for the element's end b; -f for end a
            if let NodeIndex::Boundary(b) = e.b {
                s += f.dot(&velocities[b]);
            }
            if let NodeIndex::Boundary(a) = e.a {
                s -= f.dot(&velocities[a]);
            }
        }
        s
    }

    /// `d^2E_c/dphi^2` along the equilibrium path through `(x, phi)`, given its tangent
    /// `dx = dx/dphi` ([`Self::tangent_refined`]) [J/rad^2]. The envelope slope is
    /// `sum_e f_e . w_e` with `f_e = t C/|C|` and `w_e` the boundary ends' velocities
    /// (`dr_b/dphi` at end b, minus that at end a); its derivative is
    /// `sum_e (K_e C') . w_e + f_e . w'_e`, where `C'` is the chord's rate (`dx` at free
    /// ends, the velocity at boundary ends), `K_e` the element's tangent stiffness and
    /// `w'_e` the boundary ends' accelerations. Elements at or below their rest length add
    /// nothing (the one-sided derivative of the slackening side). Exact to the tangent's
    /// accuracy.
    pub fn envelope_second_derivative(&self, x: &[f64], phi: f64, dx: &[f64]) -> f64 {
        let boundary = self.boundary_positions(phi);
        let velocities = self.boundary_velocities(phi);
        let accelerations: Vec<Vector3<f64>> = self
            .boundary_forms
            .iter()
            .map(|f| f.acceleration(phi))
            .collect();
        let rate = |ix: NodeIndex| match ix {
            NodeIndex::Free(i) => Vector3::new(dx[3 * i], dx[3 * i + 1], dx[3 * i + 2]),
            NodeIndex::Boundary(b) => velocities[b],
        };
        let mut s = 0.0;
        for e in &self.elements {
            let (w, wd) = match (e.a, e.b) {
                (NodeIndex::Free(_), NodeIndex::Free(_)) => continue,
                (NodeIndex::Free(_), NodeIndex::Boundary(b)) => (velocities[b], accelerations[b]),
                (NodeIndex::Boundary(a), NodeIndex::Free(_)) => (-velocities[a], -accelerations[a]),
                (NodeIndex::Boundary(a), NodeIndex::Boundary(b)) => (
                    velocities[b] - velocities[a],
                    accelerations[b] - accelerations[a],
                ),
            };
            let (d, len, t) = self.chord(x, &boundary, e);
            if t <= 0.0 {
                continue;
            }
            let dd = rate(e.b) - rate(e.a);
            let f = d * (t / len);
            s += (Self::block(&d, len, t, e.stiffness) * dd).dot(&w) + f.dot(&wd);
        }
        s
    }
}

/// The smoothed tension law at stretch `s = L - l` [m] with smoothing `d` [m]: tension [N],
/// energy [J] and stiffness `dt/ds` [N/m]. The Chen-Harker-Kanzow-Smale smoothing of
/// `k max(s, 0)`,
///
/// ```text
/// t_d(s) = k (s + r) / 2,   E_d(s) = k/4 (s (s + r) + d^2 ln((s + r) / d)),   r = sqrt(s^2 + d^2),
/// ```
///
/// is convex and smooth, exceeds the exact law by at most `k d / 2`, and gives every slack
/// element a small tension and stiffness: the soft directions of a partly slack net get a
/// curvature consistent with the gradient, which the constant Levenberg shift does not
/// give. `None` for `d = 0` and beyond `|s| > SMOOTH_CUTOFF d`, where the exact law plus
/// [`smooth_offset`] stands for it (the dropped tail tension is below `k d / (4
/// SMOOTH_CUTOFF)`, and the energy is continuous at the cutoff to `O(k d^2 / SMOOTH_CUTOFF)`).
/// The forms for `s < 0` avoid the cancellation of `s + r`.
#[inline]
fn smooth_law(s: f64, k: f64, d: f64) -> Option<(f64, f64, f64)> {
    if d.is_nan() || d <= 0.0 || s.abs() > SMOOTH_CUTOFF * d {
        return None;
    }
    let r = s.hypot(d);
    let (spr, one_plus) = if s >= 0.0 {
        (s + r, 1.0 + s / r)
    } else {
        let q = d * d / (r - s);
        (q, q / r)
    };
    let t = 0.5 * k * spr;
    let energy = 0.25 * k * (s * spr + d * d * (spr / d).ln());
    Some((t, energy, 0.5 * k * one_plus))
}

/// The smoothed energy beyond the cutoff minus the exact one [J]: `+O` for a taut element,
/// `-O` for a slack one, `O = k d^2 (1/2 + ln(2 SMOOTH_CUTOFF)) / 4`, the limits of `E_d`
/// at `s = +-SMOOTH_CUTOFF d`.
#[inline]
fn smooth_offset(k: f64, d: f64, taut: bool) -> f64 {
    let o = 0.25 * k * d * d * (0.5 + (2.0 * SMOOTH_CUTOFF).ln());
    if taut { o } else { -o }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The residual is the largest node force, and NaN when any component is NaN, wherever
    /// it sits.
    #[test]
    fn the_residual_is_the_largest_node_force_and_keeps_nan() {
        let g = [3.0, 4.0, 0.0, 0.0, 0.0, 12.0, 1.0, 0.0, 0.0];
        assert_eq!(NetSystem::residual(&g), 12.0);
        assert_eq!(NetSystem::residual(&[]), 0.0);
        for k in 0..g.len() {
            let mut bad = g;
            bad[k] = f64::NAN;
            assert!(NetSystem::residual(&bad).is_nan(), "NaN at {k}");
        }
    }

    /// The smoothed law against central differences (energy -> tension -> stiffness), its
    /// distance from the exact law, and the energy's continuity at the cutoff.
    #[test]
    fn smoothed_law_is_consistent_and_close_to_the_exact_one() {
        let (k, d) = (15000.0, 1e-6);
        for s in [-5e-4, -3e-6, -1e-6, -2e-7, 0.0, 4e-7, 1e-6, 7e-6, 5e-4] {
            let (t, _, dt) = smooth_law(s, k, d).unwrap();
            let h = 1e-3 * d;
            let (tp, ep, _) = smooth_law(s + h, k, d).unwrap();
            let (tm, em, _) = smooth_law(s - h, k, d).unwrap();
            assert!(
                ((ep - em) / (2.0 * h) - t).abs() <= 1e-6 * (k * d),
                "E' at {s}"
            );
            assert!(((tp - tm) / (2.0 * h) - dt).abs() <= 1e-6 * k, "t' at {s}");
            let exact = k * s.max(0.0);
            assert!(
                t >= exact && t - exact <= 0.5 * k * d + 1e-12,
                "t - k s+ at {s}"
            );
        }
        assert!(smooth_law(0.0, k, 0.0).is_none());
        for sign in [1.0, -1.0] {
            let edge = sign * SMOOTH_CUTOFF * d;
            let (_, inside, _) = smooth_law(edge, k, d).unwrap();
            let exact = 0.5 * k * edge.max(0.0).powi(2);
            let outside = exact + smooth_offset(k, d, sign > 0.0);
            assert!(
                (inside - outside).abs() <= 1e-3 * k * d * d,
                "energy jump at {edge}"
            );
        }
    }
}
