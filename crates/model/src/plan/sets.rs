//! Sets of squared speeds `x = phidot^2 >= 0` as unions of closed intervals.
//!
//! The planner's reachable and controllable sets are intervals in the usual case, but a
//! drive with an acceleration limit and a falling inertia can make a band of speeds
//! infeasible between two feasible ones, so the sets are kept as sorted, disjoint unions.

/// A union of disjoint closed intervals `[lo, hi]`, sorted, with `0 <= lo <= hi <= inf`.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct SpeedSet(Vec<(f64, f64)>);

impl SpeedSet {
    /// The empty set.
    pub fn empty() -> Self {
        Self(Vec::new())
    }

    /// `[lo, hi]` clipped to `x >= 0`; empty when `lo > hi` or either is NaN.
    pub fn interval(lo: f64, hi: f64) -> Self {
        let lo = lo.max(0.0);
        if lo <= hi {
            Self(vec![(lo, hi)])
        } else {
            Self::empty()
        }
    }

    /// Every `x >= 0`.
    pub fn all() -> Self {
        Self::interval(0.0, f64::INFINITY)
    }

    /// The union of intervals (each clipped to `x >= 0`; empty ones dropped).
    pub fn union_of(mut parts: Vec<(f64, f64)>) -> Self {
        parts.retain(|(lo, hi)| hi.max(0.0) >= *lo && *hi >= 0.0);
        for p in &mut parts {
            p.0 = p.0.max(0.0);
        }
        parts.sort_by(|a, b| a.0.total_cmp(&b.0));
        let mut out: Vec<(f64, f64)> = Vec::with_capacity(parts.len());
        for (lo, hi) in parts {
            match out.last_mut() {
                Some(last) if lo <= last.1 => last.1 = last.1.max(hi),
                _ => out.push((lo, hi)),
            }
        }
        Self(out)
    }

    pub fn is_empty(&self) -> bool {
        self.0.is_empty()
    }

    /// The intervals, sorted.
    pub fn parts(&self) -> &[(f64, f64)] {
        &self.0
    }

    /// Least element.
    pub fn min(&self) -> Option<f64> {
        self.0.first().map(|p| p.0)
    }

    /// Greatest element (may be infinite).
    pub fn max(&self) -> Option<f64> {
        self.0.last().map(|p| p.1)
    }

    pub fn intersect(&self, other: &SpeedSet) -> SpeedSet {
        let mut out = Vec::new();
        let (mut i, mut j) = (0, 0);
        while i < self.0.len() && j < other.0.len() {
            let (a, b) = (self.0[i], other.0[j]);
            let lo = a.0.max(b.0);
            let hi = a.1.min(b.1);
            if lo <= hi {
                out.push((lo, hi));
            }
            if a.1 < b.1 {
                i += 1;
            } else {
                j += 1;
            }
        }
        Self(out)
    }

    /// The greatest element within `[lo, hi]`, if any.
    pub fn greatest_within(&self, lo: f64, hi: f64) -> Option<f64> {
        self.0
            .iter()
            .rev()
            .find(|p| p.0 <= hi && p.1 >= lo)
            .map(|p| p.1.min(hi))
    }

    /// The element of the set nearest to `x`.
    pub fn nearest(&self, x: f64) -> Option<f64> {
        self.0
            .iter()
            .map(|p| x.clamp(p.0, p.1))
            .min_by(|a, b| (a - x).abs().total_cmp(&(b - x).abs()))
    }

    /// The image under an increasing function (endpoints mapped; infinity kept).
    pub fn map_increasing(&self, f: impl Fn(f64) -> f64) -> SpeedSet {
        let g = |v: f64| if v.is_infinite() { v } else { f(v) };
        Self::union_of(self.0.iter().map(|p| (g(p.0), g(p.1))).collect())
    }
}

/// `{s >= s0 : p s^2 + q s + r >= 0}`, as a set of `s` (the caller maps `s` to speeds).
pub fn quadratic_at_least_zero(p: f64, q: f64, r: f64, s0: f64) -> SpeedSet {
    let scale = p.abs() + q.abs() + r.abs();
    let from = SpeedSet::interval(s0, f64::INFINITY);
    if scale == 0.0 {
        return from;
    }
    let set = if p.abs() <= 1e-15 * scale {
        if q > 0.0 {
            SpeedSet::interval(-r / q, f64::INFINITY)
        } else if q < 0.0 {
            SpeedSet::interval(0.0, -r / q)
        } else if r >= 0.0 {
            SpeedSet::all()
        } else {
            SpeedSet::empty()
        }
    } else {
        let disc = q * q - 4.0 * p * r;
        if disc < 0.0 {
            if p > 0.0 {
                SpeedSet::all()
            } else {
                SpeedSet::empty()
            }
        } else {
            // Roots without cancellation.
            let w = -0.5 * (q + q.signum() * disc.sqrt());
            let (mut s1, mut s2) = if w == 0.0 { (0.0, 0.0) } else { (w / p, r / w) };
            if s1 > s2 {
                std::mem::swap(&mut s1, &mut s2);
            }
            if p > 0.0 {
                SpeedSet::union_of(vec![(0.0, s1), (s2, f64::INFINITY)])
            } else {
                SpeedSet::interval(s1, s2)
            }
        }
    };
    set.intersect(&from)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn unions_merge_and_intersections_cut() {
        let a = SpeedSet::union_of(vec![(3.0, 4.0), (0.0, 1.0), (0.5, 2.0), (-2.0, -1.0)]);
        assert_eq!(a.parts(), &[(0.0, 2.0), (3.0, 4.0)]);
        let b = SpeedSet::interval(1.5, 3.5);
        assert_eq!(a.intersect(&b).parts(), &[(1.5, 2.0), (3.0, 3.5)]);
        assert_eq!(a.greatest_within(0.0, 2.5), Some(2.0));
        assert_eq!(a.greatest_within(2.1, 2.9), None);
        assert_eq!(a.nearest(2.8), Some(3.0));
        assert!(SpeedSet::interval(2.0, 1.0).is_empty());
    }

    #[test]
    fn quadratic_sets_match_a_scan() {
        for &(p, q, r) in &[
            (1.0, -3.0, 2.0),
            (-1.0, 3.0, -2.0),
            (0.0, 2.0, -1.0),
            (0.0, -2.0, 1.0),
            (1.0, 0.0, 1.0),
            (-1.0, 0.0, -1.0),
            (-0.5, 1.0, 3.0),
        ] {
            let set = quadratic_at_least_zero(p, q, r, 0.25);
            for k in 0..=400 {
                let s = 0.25 + k as f64 * 0.01;
                let v = p * s * s + q * s + r;
                let inside = set.parts().iter().any(|(lo, hi)| *lo <= s && s <= *hi);
                if v.abs() > 1e-9 {
                    assert_eq!(inside, v > 0.0, "p {p} q {q} r {r} s {s}");
                }
            }
        }
    }
}
