//! The Sobol' low-discrepancy sequence in up to [`MAX_DIMENSIONS`] dimensions, in Gray-code
//! order, with 32-bit direction numbers.
//!
//! Dimension 1 has the direction numbers v_k = 2^-k (the van der Corput sequence); dimension
//! j >= 2 those of a primitive polynomial x^s + a_1 x^(s-1) + ... + a_(s-1) x + 1 over GF(2)
//! and initial numbers m_1..m_s: v_k = m_k / 2^k for k <= s, then
//!
//! v_k = a_1 v_(k-1) ^ a_2 v_(k-2) ^ ... ^ a_(s-1) v_(k-s+1) ^ v_(k-s) ^ (v_(k-s) / 2^s)
//!
//! (^ the bitwise exclusive or of the binary fractions). Point i is x_i = x_(i-1) ^ v_c with
//! c the position of the lowest zero bit of i - 1 (Antonov and Saleev's Gray-code order),
//! x_0 = 0. The first 2^m points of each dimension hit each interval [k/2^m, (k+1)/2^m)
//! exactly once.
//!
//! A seed applies a random digital shift: each dimension's points are XORed with one random
//! 32-bit word. The shift maps every dyadic interval onto another of the same length, so
//! the equidistribution above holds for the shifted points too.
//!
//! ## Reference
//! S. Joe and F. Y. Kuo, Constructing Sobol sequences with better two-dimensional
//! projections, SIAM J. Sci. Comput. 30, 2635-2654 (2008); their direction numbers
//! `new-joe-kuo-6.21201`, of which the first [`MAX_DIMENSIONS`] dimensions are below.
//! I. A. Antonov and V. M. Saleev, An economic method of computing LP_tau-sequences, USSR
//! Comput. Math. Math. Phys. 19, 252-256 (1979).

use super::SplitMix64;

/// Most dimensions (axes) a Sobol' design has: the dimensions of the direction-number
/// table below.
pub const MAX_DIMENSIONS: usize = 32;

/// Most points of one sequence: 2^32 (the direction numbers have 32 bits).
pub const MAX_POINTS: u64 = 1 << 32;

/// Joe and Kuo's `new-joe-kuo-6.21201` for dimensions 2 to 32: the degree s of the
/// primitive polynomial, its inner coefficients a (a_1 the highest bit of s - 1 bits) and
/// the initial direction numbers m_1..m_s (m_k odd, < 2^k).
const JOE_KUO: [(u32, u32, &[u32]); MAX_DIMENSIONS - 1] = [
    (1, 0, &[1]),
    (2, 1, &[1, 3]),
    (3, 1, &[1, 3, 1]),
    (3, 2, &[1, 1, 1]),
    (4, 1, &[1, 1, 3, 3]),
    (4, 4, &[1, 3, 5, 13]),
    (5, 2, &[1, 1, 5, 5, 17]),
    (5, 4, &[1, 1, 5, 5, 5]),
    (5, 7, &[1, 1, 7, 11, 19]),
    (5, 11, &[1, 1, 5, 1, 1]),
    (5, 13, &[1, 1, 1, 3, 11]),
    (5, 14, &[1, 3, 5, 5, 31]),
    (6, 1, &[1, 3, 3, 9, 7, 49]),
    (6, 13, &[1, 1, 1, 15, 21, 21]),
    (6, 16, &[1, 3, 1, 13, 27, 49]),
    (6, 19, &[1, 1, 1, 15, 7, 5]),
    (6, 22, &[1, 3, 1, 15, 13, 25]),
    (6, 25, &[1, 1, 5, 5, 19, 61]),
    (7, 1, &[1, 3, 7, 11, 23, 15, 103]),
    (7, 4, &[1, 3, 7, 13, 13, 15, 69]),
    (7, 7, &[1, 1, 3, 13, 7, 35, 63]),
    (7, 8, &[1, 3, 5, 9, 1, 25, 53]),
    (7, 14, &[1, 3, 1, 13, 9, 35, 107]),
    (7, 19, &[1, 3, 1, 5, 27, 61, 31]),
    (7, 21, &[1, 1, 5, 11, 19, 41, 61]),
    (7, 28, &[1, 3, 5, 3, 3, 13, 69]),
    (7, 31, &[1, 1, 7, 13, 1, 19, 1]),
    (7, 32, &[1, 3, 7, 5, 13, 19, 59]),
    (7, 37, &[1, 1, 3, 9, 25, 29, 41]),
    (7, 41, &[1, 3, 5, 13, 23, 1, 55]),
    (7, 42, &[1, 3, 7, 3, 13, 59, 17]),
];

/// The 32 direction numbers v_1..v_32 of dimension `d` (0-based), as 32-bit fractions.
fn direction_numbers(d: usize) -> [u32; 32] {
    let mut v = [0u32; 32];
    if d == 0 {
        for (k, vk) in v.iter_mut().enumerate() {
            *vk = 1 << (31 - k);
        }
        return v;
    }
    let (s, a, m) = JOE_KUO[d - 1];
    let s = s as usize;
    for k in 0..s {
        v[k] = m[k] << (31 - k);
    }
    for k in s..32 {
        v[k] = v[k - s] ^ (v[k - s] >> s);
        for l in 1..s {
            if (a >> (s - 1 - l)) & 1 == 1 {
                v[k] ^= v[k - l];
            }
        }
    }
    v
}

/// The first `count` points of the `dims`-dimensional Sobol' sequence as 32-bit fractions
/// (divide by 2^32 for [0, 1)), point-major; each dimension XORed with its word of `shift`
/// (all zero: the sequence itself).
///
/// # Panics
/// Unless `dims <= MAX_DIMENSIONS`, `count <= MAX_POINTS` and `shift.len() == dims`
/// (a study's design is checked against these limits when it is parsed).
pub fn sobol_bits(count: usize, dims: usize, shift: &[u32]) -> Vec<Vec<u32>> {
    assert!(dims <= MAX_DIMENSIONS && shift.len() == dims && count as u64 <= MAX_POINTS);
    let v: Vec<[u32; 32]> = (0..dims).map(direction_numbers).collect();
    let mut x = vec![0u32; dims];
    let mut points = Vec::with_capacity(count);
    for i in 0..count {
        if i > 0 {
            let c = (i - 1).trailing_ones() as usize;
            for (xd, vd) in x.iter_mut().zip(&v) {
                *xd ^= vd[c];
            }
        }
        points.push(x.iter().zip(shift).map(|(xd, s)| xd ^ s).collect());
    }
    points
}

/// The first `count` points of the `dims`-dimensional Sobol' sequence in [0, 1)^dims,
/// digitally shifted by words drawn from `seed` with [`SplitMix64`] (the high 32 bits of
/// one draw per dimension, first dimension first).
pub fn sobol_points(count: usize, dims: usize, seed: u64) -> Vec<Vec<f64>> {
    let mut rng = SplitMix64::new(seed);
    let shift: Vec<u32> = (0..dims).map(|_| (rng.next_u64() >> 32) as u32).collect();
    const SCALE: f64 = 4_294_967_296.0; // 2^32
    sobol_bits(count, dims, &shift)
        .into_iter()
        .map(|p| p.into_iter().map(|x| f64::from(x) / SCALE).collect())
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    const SCALE: f64 = 4_294_967_296.0;

    #[test]
    fn the_first_points_are_the_published_ones() {
        // Joe and Kuo's sobol.cc on new-joe-kuo-6.21201 (also scipy.stats.qmc.Sobol with
        // scramble=False), first 8 points in 3 dimensions.
        let want = [
            [0.0, 0.0, 0.0],
            [0.5, 0.5, 0.5],
            [0.75, 0.25, 0.25],
            [0.25, 0.75, 0.75],
            [0.375, 0.375, 0.625],
            [0.875, 0.875, 0.125],
            [0.625, 0.125, 0.875],
            [0.125, 0.625, 0.375],
        ];
        let got = sobol_bits(8, 3, &[0; 3]);
        for (i, (p, w)) in got.iter().zip(want).enumerate() {
            for d in 0..3 {
                // Binary fractions of a few bits: exact.
                assert_eq!(f64::from(p[d]) / SCALE, w[d], "point {i}, dimension {d}");
            }
        }
    }

    #[test]
    fn the_direction_numbers_start_with_the_table_and_are_odd_fractions() {
        for d in 0..MAX_DIMENSIONS {
            let v = direction_numbers(d);
            for (k, vk) in v.iter().enumerate() {
                // v_k = m_k / 2^k with m_k odd: bit 31 - k set, none below.
                assert_eq!(vk.trailing_zeros() as usize, 31 - k, "dimension {d}, k {k}");
            }
            if d > 0 {
                let (s, _, m) = JOE_KUO[d - 1];
                assert_eq!(m.len(), s as usize, "dimension {d}");
                for (k, mk) in m.iter().enumerate() {
                    assert_eq!(v[k] >> (31 - k), *mk, "dimension {d}, k {k}");
                }
            }
        }
    }

    /// The dyadic interval of length 2^-m that holds `x`.
    fn cell(x: u32, m: u32) -> u64 {
        if m == 0 { 0 } else { u64::from(x >> (32 - m)) }
    }

    #[test]
    fn the_first_2_to_the_k_points_hit_each_dyadic_interval_once_per_dimension() {
        for shift in [[0u32; MAX_DIMENSIONS], [0x9E37_79B9; MAX_DIMENSIONS]] {
            let points = sobol_bits(1 << 10, MAX_DIMENSIONS, &shift);
            for k in 0..=10u32 {
                let n = 1usize << k;
                for d in 0..MAX_DIMENSIONS {
                    let mut hit: Vec<u64> = points[..n].iter().map(|p| cell(p[d], k)).collect();
                    hit.sort_unstable();
                    assert_eq!(
                        hit,
                        (0..n as u64).collect::<Vec<_>>(),
                        "k {k}, dimension {d}, shift {:x}",
                        shift[0]
                    );
                }
            }
        }
    }

    #[test]
    fn the_first_two_dimensions_are_a_0_m_2_net() {
        // Each box [a/2^i, (a+1)/2^i) x [b/2^(m-i), (b+1)/2^(m-i)) holds one of the first
        // 2^m points: dimensions 1 and 2 form a (0, 2)-sequence.
        let m = 8u32;
        let points = sobol_bits(1 << m, 2, &[0, 0]);
        for i in 0..=m {
            let mut boxes: Vec<u64> = points
                .iter()
                .map(|p| (cell(p[0], i) << (m - i)) | cell(p[1], m - i))
                .collect();
            boxes.sort_unstable();
            assert_eq!(boxes, (0..1u64 << m).collect::<Vec<_>>(), "i {i}");
        }
    }

    #[test]
    fn a_seed_repeats_its_points_and_another_seed_shifts_them() {
        let a = sobol_points(64, 4, 7);
        assert_eq!(a, sobol_points(64, 4, 7));
        let b = sobol_points(64, 4, 8);
        assert_ne!(a, b);
        assert!(a.iter().flatten().all(|x| (0.0..1.0).contains(x)));
        // The shift is one XOR per dimension: point i ^ point 0 is the unshifted point i.
        let plain = sobol_bits(64, 4, &[0; 4]);
        for (i, p) in a.iter().enumerate() {
            for d in 0..4 {
                let bits = (p[d] * SCALE) as u32 ^ (a[0][d] * SCALE) as u32;
                assert_eq!(bits, plain[i][d], "point {i}, dimension {d}");
            }
        }
    }
}
