//! Counter-based pseudo-random numbers: a value is a pure function of (seed, stream, index).
//!
//! Noise and random disturbances must be reproducible for a given seed whatever order the
//! simulator asks for them in, and must not carry state that a restart would lose. A
//! counter-based generator (SplitMix64 finaliser over a mixed key) gives exactly that:
//! `gaussian(seed, stream, k)` is the k-th standard normal of a stream, computed on demand.

/// SplitMix64 finaliser (Steele, Lea & Flood 2014): a bijective 64-bit mixer.
#[inline]
pub fn mix64(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

#[inline]
fn key(seed: u64, stream: u64, index: u64) -> u64 {
    mix64(seed ^ mix64(stream.wrapping_add(0x632B_E59B_D9B4_E019) ^ mix64(index)))
}

/// A uniform number in the open interval (0, 1), from 53 random bits.
#[inline]
pub fn uniform(seed: u64, stream: u64, index: u64) -> f64 {
    let bits = key(seed, stream, index) >> 11;
    (bits as f64 + 0.5) * (1.0 / (1u64 << 53) as f64)
}

/// A standard normal number (Box–Muller on two independent uniforms).
#[inline]
pub fn gaussian(seed: u64, stream: u64, index: u64) -> f64 {
    let u1 = uniform(seed, stream, index.wrapping_mul(2));
    let u2 = uniform(seed, stream, index.wrapping_mul(2).wrapping_add(1));
    (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn deterministic_and_roughly_normal() {
        assert_eq!(gaussian(7, 3, 11), gaussian(7, 3, 11));
        assert_ne!(gaussian(7, 3, 11), gaussian(8, 3, 11));
        assert_ne!(gaussian(7, 3, 11), gaussian(7, 4, 11));
        let n = 200_000u64;
        let (mut s, mut s2) = (0.0, 0.0);
        for k in 0..n {
            let g = gaussian(42, 0, k);
            s += g;
            s2 += g * g;
        }
        let mean = s / n as f64;
        let var = s2 / n as f64 - mean * mean;
        assert!(mean.abs() < 0.01, "mean {mean}");
        assert!((var - 1.0).abs() < 0.02, "var {var}");
        for k in 0..10_000 {
            let u = uniform(1, 2, k);
            assert!(u > 0.0 && u < 1.0);
        }
    }
}
