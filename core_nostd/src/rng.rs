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
}
