//! The filter's only source of randomness: a seeded ChaCha generator with uniform and
//! Gaussian draws. One seed in, the same stream out on every target.

use rand_chacha::ChaCha8Rng;
use rand_core::{Rng, SeedableRng};

/// Seeded random numbers: ChaCha8 (a counter-based stream cipher, identical on every
/// platform), uniform `f32` in [0, 1) from the top 24 bits, Gaussian by Box–Muller through
/// `libm`.
///
/// Invariant: the stream depends on the seed and on the sequence of calls only.
#[derive(Clone, Debug)]
pub struct SlamRng {
    inner: ChaCha8Rng,
    spare_gaussian: Option<f32>,
}

impl SlamRng {
    /// A generator whose whole stream is fixed by `seed`.
    #[must_use]
    pub fn from_seed(seed: u64) -> Self {
        SlamRng {
            inner: ChaCha8Rng::seed_from_u64(seed),
            spare_gaussian: None,
        }
    }

    /// 32 uniformly random bits.
    pub fn next_u32(&mut self) -> u32 {
        self.inner.next_u32()
    }

    /// 64 uniformly random bits.
    pub fn next_u64(&mut self) -> u64 {
        self.inner.next_u64()
    }

    /// Uniform in [0, 1): the top 24 bits scaled by 2⁻²⁴, so every value is exact in `f32`.
    pub fn uniform(&mut self) -> f32 {
        let bits = self.next_u32() >> 8;
        bits as f32 * (1.0 / 16_777_216.0)
    }

    /// Uniform in (0, 1]: never zero, safe under `ln`.
    pub fn uniform_open0(&mut self) -> f32 {
        let bits = (self.next_u32() >> 8).saturating_add(1);
        bits as f32 * (1.0 / 16_777_216.0)
    }

    /// Uniform integer in `[0, bound)` by widening multiplication (no loop; bias below 2⁻³²
    /// for any bound). Returns 0 when `bound` is 0.
    pub fn below_u64(&mut self, bound: u64) -> u64 {
        let wide = u128::from(self.next_u64()).wrapping_mul(u128::from(bound));
        // The high half of a 64×64-bit product always fits in 64 bits.
        (wide >> 64) as u64
    }

    /// Standard normal draw (mean 0, variance 1), Box–Muller with the second value cached.
    pub fn standard_normal(&mut self) -> f32 {
        if let Some(z) = self.spare_gaussian.take() {
            return z;
        }
        let u1 = self.uniform_open0();
        let u2 = self.uniform();
        let r = libm::sqrtf(-2.0 * libm::logf(u1));
        let (s, c) = libm::sincosf(2.0 * core::f32::consts::PI * u2);
        self.spare_gaussian = Some(r * s);
        r * c
    }

    /// Normal draw with the given mean and standard deviation.
    pub fn normal(&mut self, mean: f32, std_dev: f32) -> f32 {
        mean + std_dev * self.standard_normal()
    }
}

#[cfg(test)]
mod tests {
    extern crate std;
    use super::*;
    use proptest::prelude::*;
    use std::vec::Vec;

    #[test]
    fn same_seed_same_stream() {
        let mut a = SlamRng::from_seed(7);
        let mut b = SlamRng::from_seed(7);
        for _ in 0..1000 {
            assert_eq!(a.standard_normal().to_bits(), b.standard_normal().to_bits());
        }
        let mut c = SlamRng::from_seed(8);
        assert_ne!(a.next_u64(), c.next_u64());
    }

    #[test]
    fn gaussian_moments() {
        let mut r = SlamRng::from_seed(1);
        let n = 200_000;
        let (mut s, mut s2) = (0.0f64, 0.0f64);
        for _ in 0..n {
            let z = f64::from(r.normal(2.0, 3.0));
            s += z;
            s2 += z * z;
        }
        let mean = s / n as f64;
        let var = s2 / n as f64 - mean * mean;
        assert!((mean - 2.0).abs() < 0.03, "mean {mean}");
        assert!((var - 9.0).abs() < 0.15, "var {var}");
    }

    #[test]
    fn uniform_ranges() {
        let mut r = SlamRng::from_seed(3);
        for _ in 0..10_000 {
            let u = r.uniform();
            assert!((0.0..1.0).contains(&u));
            let v = r.uniform_open0();
            assert!(v > 0.0 && v <= 1.0);
            assert!(r.below_u64(7) < 7);
        }
        assert_eq!(r.below_u64(0), 0);
    }

    /// One call on the generator, so a property can drive an arbitrary interleaving.
    #[derive(Clone, Copy, Debug)]
    enum Call {
        U32,
        U64,
        Uniform,
        UniformOpen0,
        Below(u64),
        StandardNormal,
        Normal(f32, f32),
    }

    fn bound() -> impl Strategy<Value = u64> {
        prop_oneof![
            3 => 0u64..64,
            2 => any::<u64>(),
            1 => prop_oneof![
                Just(1u64),
                Just(2),
                Just(1 << 63),
                Just(u64::MAX - 1),
                Just(u64::MAX)
            ],
        ]
    }

    fn call() -> impl Strategy<Value = Call> {
        prop_oneof![
            Just(Call::U32),
            Just(Call::U64),
            Just(Call::Uniform),
            Just(Call::UniformOpen0),
            bound().prop_map(Call::Below),
            Just(Call::StandardNormal),
            (-1e3f32..1e3, 0.0f32..1e3).prop_map(|(m, s)| Call::Normal(m, s)),
        ]
    }

    /// The call's result as bits, so streams compare exactly (NaN included, were there one).
    fn run(rng: &mut SlamRng, c: Call) -> u64 {
        match c {
            Call::U32 => u64::from(rng.next_u32()),
            Call::U64 => rng.next_u64(),
            Call::Uniform => u64::from(rng.uniform().to_bits()),
            Call::UniformOpen0 => u64::from(rng.uniform_open0().to_bits()),
            Call::Below(n) => rng.below_u64(n),
            Call::StandardNormal => u64::from(rng.standard_normal().to_bits()),
            Call::Normal(m, s) => u64::from(rng.normal(m, s).to_bits()),
        }
    }

    /// Box–Muller's largest radius: `u1 ≥ 2⁻²⁴`, so `|z| ≤ √(−2 ln 2⁻²⁴) = √(48 ln 2) ≈ 5.768`.
    const GAUSSIAN_BOUND: f32 = 5.7683;

    proptest! {
        /// The Invariant: the stream depends on the seed and the sequence of calls only. Two
        /// generators with one seed agree bit for bit on any interleaving of calls, and a clone
        /// taken midway (with a cached Gaussian or not) continues exactly as the original.
        #[test]
        fn same_seed_and_calls_give_the_same_stream(
            seed in any::<u64>(),
            calls in proptest::collection::vec(call(), 1..200),
            split in 0usize..200,
        ) {
            let mut a = SlamRng::from_seed(seed);
            let mut b = SlamRng::from_seed(seed);
            let split = split.min(calls.len());
            let (head, tail) = calls.split_at(split);
            for &c in head {
                prop_assert_eq!(run(&mut a, c), run(&mut b, c), "{:?}", c);
            }
            let mut forked = a.clone();
            let rest_a: Vec<u64> = tail.iter().map(|&c| run(&mut a, c)).collect();
            let rest_b: Vec<u64> = tail.iter().map(|&c| run(&mut b, c)).collect();
            let rest_f: Vec<u64> = tail.iter().map(|&c| run(&mut forked, c)).collect();
            prop_assert_eq!(&rest_a, &rest_b);
            prop_assert_eq!(&rest_a, &rest_f);
        }

        /// Different seeds give different streams (a collision of the first 128 bits would
        /// mean the seed is not reaching the cipher).
        #[test]
        fn distinct_seeds_give_distinct_streams(a in any::<u64>(), b in any::<u64>()) {
            prop_assume!(a != b);
            let (mut ra, mut rb) = (SlamRng::from_seed(a), SlamRng::from_seed(b));
            let sa = [ra.next_u64(), ra.next_u64()];
            let sb = [rb.next_u64(), rb.next_u64()];
            prop_assert_ne!(sa, sb);
        }

        /// Every draw stays in its documented range, for any seed and interleaving:
        /// `uniform` in [0, 1) on the 2⁻²⁴ lattice, `uniform_open0` in (0, 1] (so `ln` is finite),
        /// `below_u64(n) < n` for every `n ≥ 1` (0 for `n = 0`), Gaussians finite and within the
        /// Box–Muller bound.
        #[test]
        fn draws_stay_in_their_ranges(
            seed in any::<u64>(),
            calls in proptest::collection::vec(call(), 1..200),
        ) {
            let mut r = SlamRng::from_seed(seed);
            for &c in &calls {
                match c {
                    Call::Uniform => {
                        let u = r.uniform();
                        prop_assert!((0.0..1.0).contains(&u), "{}", u);
                        let scaled = u * 16_777_216.0;
                        prop_assert_eq!(scaled, libm::floorf(scaled));
                    }
                    Call::UniformOpen0 => {
                        let u = r.uniform_open0();
                        prop_assert!(u > 0.0 && u <= 1.0, "{}", u);
                        prop_assert!(libm::logf(u).is_finite());
                    }
                    Call::Below(n) => {
                        let v = r.below_u64(n);
                        if n == 0 {
                            prop_assert_eq!(v, 0);
                        } else {
                            prop_assert!(v < n, "below_u64({}) = {}", n, v);
                        }
                    }
                    Call::StandardNormal => {
                        let z = r.standard_normal();
                        prop_assert!(z.is_finite() && z.abs() <= GAUSSIAN_BOUND, "{}", z);
                    }
                    Call::Normal(m, s) => {
                        let z = r.normal(m, s);
                        prop_assert!(z.is_finite());
                        let reach = GAUSSIAN_BOUND * s * 1.0001 + m.abs() * 1e-6;
                        prop_assert!((z - m).abs() <= reach, "{} {} {}", m, s, z);
                    }
                    other => {
                        run(&mut r, other);
                    }
                }
            }
        }

        /// `normal(m, s)` is `m + s · z` for the standard draw `z` the same stream gives: finite
        /// for any finite mean and deviation that the Box–Muller bound keeps inside `f32`, and
        /// exactly `m` for `s = 0`.
        #[test]
        fn normal_is_shifted_and_scaled_standard_normal(
            seed in any::<u64>(),
            m_exp in -30.0f32..37.0, s_exp in -30.0f32..37.0,
            neg in any::<bool>(),
        ) {
            let m = libm::powf(10.0, m_exp) * if neg { -1.0 } else { 1.0 };
            let s = libm::powf(10.0, s_exp);
            let mut a = SlamRng::from_seed(seed);
            let mut b = SlamRng::from_seed(seed);
            for _ in 0..4 {
                let z = b.standard_normal();
                let x = a.normal(m, s);
                prop_assert_eq!(x.to_bits(), (m + s * z).to_bits());
                prop_assert!(x.is_finite(), "normal({}, {}) = {}", m, s, x);
            }
            let mut c = SlamRng::from_seed(seed);
            prop_assert_eq!(c.normal(m, 0.0), m);
        }

        /// `below_u64(n)` reaches every value of a small range (so it is not stuck, e.g.
        /// returning 0): with 2000 draws the chance that a fair draw misses one of 16 values is
        /// below 10⁻⁵⁰.
        #[test]
        fn below_covers_small_ranges(seed in any::<u64>(), n in 1u64..=16) {
            let mut r = SlamRng::from_seed(seed);
            let mut seen = [false; 16];
            for _ in 0..2000 {
                seen[r.below_u64(n) as usize] = true;
            }
            prop_assert!(seen.iter().take(n as usize).all(|&s| s), "{:?}", seen);
        }
    }
}
