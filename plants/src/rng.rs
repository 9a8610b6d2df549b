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

/// Two independent standard normals from one Box–Muller transform (the cosine and the
/// sine branch), for callers that need many samples per step.
#[inline]
pub fn gaussian_pair(seed: u64, stream: u64, index: u64) -> (f64, f64) {
    let u1 = uniform(seed, stream, index.wrapping_mul(2));
    let u2 = uniform(seed, stream, index.wrapping_mul(2).wrapping_add(1));
    let r = (-2.0 * u1.ln()).sqrt();
    let (s, c) = (std::f64::consts::TAU * u2).sin_cos();
    (r * c, r * s)
}

/// A SplitMix64 stream for one (seed, stream) pair: the k-th output is
/// `mix64(base + k·γ)`, one mix per 64 random bits (the per-stream base is mixed once).
/// Hot loops that draw many samples per step use this instead of [`gaussian`].
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Stream {
    base: u64,
}

impl Stream {
    const GAMMA: u64 = 0x9E37_79B9_7F4A_7C15;

    /// The stream of `(seed, stream)`.
    pub fn new(seed: u64, stream: u64) -> Self {
        Stream {
            base: mix64(seed ^ mix64(stream ^ 0xA076_1D64_78BD_642F)),
        }
    }

    #[inline]
    fn bits(&self, k: u64) -> u64 {
        mix64(self.base.wrapping_add(k.wrapping_mul(Self::GAMMA)))
    }

    /// Uniform in (0, 1) at counter `k`.
    #[inline]
    pub fn uniform(&self, k: u64) -> f64 {
        ((self.bits(k) >> 11) as f64 + 0.5) * (1.0 / (1u64 << 53) as f64)
    }

    /// A standard normal at counter `k` by Marsaglia & Tsang's ziggurat (128 layers): about
    /// 99 % of draws cost one mix and one table lookup, no logarithm or trigonometry.
    /// Rejections draw further words at sub-counters `8k + 1 …`; after 7 the sample falls
    /// back to Box–Muller, so a sample is always a pure function of `(seed, stream, k)`.
    #[inline]
    pub fn normal(&self, k: u64) -> f64 {
        let z = ziggurat();
        let base = k.wrapping_mul(8);
        for j in 0..8u64 {
            let bits = self.bits(base.wrapping_add(j));
            let iz = (bits & 127) as usize;
            let hz = (bits >> 32) as u32 as i32;
            let x = hz as f64 * z.w[iz];
            if (hz.unsigned_abs() as u64) < z.k[iz] {
                return x;
            }
            if iz == 0 {
                // Tail beyond R: Marsaglia's exponential rejection.
                let u1 = ((self.bits(base.wrapping_add(j) ^ 0x5555) >> 11) as f64 + 0.5)
                    / (1u64 << 53) as f64;
                let u2 = ((self.bits(base.wrapping_add(j) ^ 0xAAAA) >> 11) as f64 + 0.5)
                    / (1u64 << 53) as f64;
                let xt = -u1.ln() / ZIG_R;
                let yt = -u2.ln();
                if yt + yt >= xt * xt {
                    return if hz > 0 { ZIG_R + xt } else { -ZIG_R - xt };
                }
                continue;
            }
            let u = ((bits >> 11) & 0x1F_FFFF) as f64 / (1u64 << 21) as f64;
            if z.f[iz] + u * (z.f[iz - 1] - z.f[iz]) < (-0.5 * x * x).exp() {
                return x;
            }
        }
        self.gaussian_pair(k ^ 0x8000_0000_0000_0000).0
    }

    /// Two independent standard normals at counter `k` (Box–Muller).
    #[inline]
    pub fn gaussian_pair(&self, k: u64) -> (f64, f64) {
        let u1 = self.uniform(k.wrapping_mul(2));
        let u2 = self.uniform(k.wrapping_mul(2).wrapping_add(1));
        let r = (-2.0 * u1.ln()).sqrt();
        let (s, c) = (std::f64::consts::TAU * u2).sin_cos();
        (r * c, r * s)
    }
}

const ZIG_R: f64 = 3.442_619_855_899;

struct Ziggurat {
    k: [u64; 128],
    w: [f64; 128],
    f: [f64; 128],
}

/// Marsaglia & Tsang (2000) tables for the normal ziggurat, 128 layers.
fn ziggurat() -> &'static Ziggurat {
    static T: std::sync::OnceLock<Ziggurat> = std::sync::OnceLock::new();
    T.get_or_init(|| {
        let m1 = 2_147_483_648.0f64; // 2^31
        let vn = 9.912_563_035_262_17e-3;
        let mut dn = ZIG_R;
        let mut tn = dn;
        let q = vn / (-0.5 * dn * dn).exp();
        let mut z = Ziggurat {
            k: [0; 128],
            w: [0.0; 128],
            f: [0.0; 128],
        };
        z.k[0] = ((dn / q) * m1) as u64;
        z.k[1] = 0;
        z.w[0] = q / m1;
        z.w[127] = dn / m1;
        z.f[0] = 1.0;
        z.f[127] = (-0.5 * dn * dn).exp();
        for i in (1..=126).rev() {
            dn = (-2.0 * (vn / dn + (-0.5 * dn * dn).exp()).ln()).sqrt();
            z.k[i + 1] = ((dn / tn) * m1) as u64;
            tn = dn;
            z.f[i] = (-0.5 * dn * dn).exp();
            z.w[i] = dn / m1;
        }
        z
    })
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
        // The pair's two members are uncorrelated and both standard normal.
        let (mut sxy, mut sy2) = (0.0, 0.0);
        for k in 0..n {
            let (a, b) = gaussian_pair(9, 1, k);
            sxy += a * b;
            sy2 += b * b;
        }
        assert!((sxy / n as f64).abs() < 0.01);
        assert!((sy2 / n as f64 - 1.0).abs() < 0.02);
        let st = Stream::new(5, 2);
        let (mut m, mut v) = (0.0, 0.0);
        for k in 0..n {
            let (a, b) = st.gaussian_pair(k);
            m += a + b;
            v += a * a + b * b;
        }
        assert!((m / (2 * n) as f64).abs() < 0.01);
        assert!((v / (2 * n) as f64 - 1.0).abs() < 0.02);
        assert_ne!(Stream::new(5, 2).uniform(0), Stream::new(5, 3).uniform(0));
        // Ziggurat normals: moments and tail mass of N(0, 1).
        let st = Stream::new(11, 4);
        let n = 2_000_000u64;
        let (mut m1, mut m2, mut m4, mut tail) = (0.0, 0.0, 0.0, 0u64);
        for k in 0..n {
            let x = st.normal(k);
            m1 += x;
            m2 += x * x;
            m4 += x * x * x * x;
            tail += (x.abs() > 3.0) as u64;
        }
        let nf = n as f64;
        assert!((m1 / nf).abs() < 3e-3, "mean {}", m1 / nf);
        assert!((m2 / nf - 1.0).abs() < 5e-3, "var {}", m2 / nf);
        assert!((m4 / nf - 3.0).abs() < 0.03, "kurtosis {}", m4 / nf);
        let p3 = tail as f64 / nf;
        assert!((p3 - 0.0026998).abs() < 3e-4, "P(|x|>3) = {p3}");
        assert_eq!(st.normal(12345), st.normal(12345));
        for k in 0..10_000 {
            let u = uniform(1, 2, k);
            assert!(u > 0.0 && u < 1.0);
        }
    }
}
