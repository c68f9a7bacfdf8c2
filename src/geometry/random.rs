//! Counter-based random numbers keyed by `(seed, stream, index)`.
//!
//! Every random draw in meltpoint (packing, node jitter, later ray placement) is a pure
//! function of its key, so results never depend on evaluation order, thread count or rank
//! count, and a restart reproduces an uninterrupted run. The hash is three rounds of the
//! SplitMix64 finalizer (Steele, Lea & Flood 2014), one per key word, each word offset by the
//! golden-ratio increment so that zero keys do not collapse.

const GOLDEN: u64 = 0x9E37_79B9_7F4A_7C15;

/// SplitMix64 finalizer: a bijective avalanche mix of 64 bits.
#[inline]
pub fn mix64(mut z: u64) -> u64 {
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// 64 random bits for the key `(seed, stream, index)`.
#[inline]
pub fn hash(seed: u64, stream: u64, index: u64) -> u64 {
    let h = mix64(seed.wrapping_add(GOLDEN));
    let h = mix64(h ^ stream.wrapping_add(GOLDEN.wrapping_mul(2)));
    mix64(h ^ index.wrapping_add(GOLDEN.wrapping_mul(3)))
}

/// Uniform number in `[0, 1)` with 53 random bits for the key `(seed, stream, index)`.
#[inline]
pub fn uniform(seed: u64, stream: u64, index: u64) -> f64 {
    (hash(seed, stream, index) >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
}

/// Standard normal number for the key (Box–Muller on the two draws `2·index`, `2·index + 1`).
pub fn normal(seed: u64, stream: u64, index: u64) -> f64 {
    let u1 = 1.0 - uniform(seed, stream, 2 * index); // (0, 1]
    let u2 = uniform(seed, stream, 2 * index + 1);
    (-2.0 * u1.ln()).sqrt() * (2.0 * std::f64::consts::PI * u2).cos()
}

/// Stream numbers used by the geometry module (documented so that other modules avoid them).
pub mod streams {
    /// Particle diameters of a rain-deposition packing.
    pub const PACKING_DIAMETER: u64 = 0x5041_434B_0001;
    /// Drop positions (x, y) of a rain-deposition packing.
    pub const PACKING_DROP: u64 = 0x5041_434B_0002;
    /// Roll directions when a particle lands exactly on top of another one.
    pub const PACKING_ROLL: u64 = 0x5041_434B_0003;
    /// Shaking displacements of the built-in settling of a packed bed.
    pub const SETTLE_SHAKE: u64 = 0x5041_434B_0004;
    /// Initial (loose lattice) jitter of a bed handed to the DEM engine.
    pub const DEM_START: u64 = 0x5041_434B_0005;
    /// Node jitter of a distorted mesh.
    pub const NODE_JITTER: u64 = 0x4A49_5454_0001;
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn uniform_is_keyed_and_well_spread() {
        assert_eq!(uniform(1, 2, 3).to_bits(), uniform(1, 2, 3).to_bits());
        assert_ne!(uniform(1, 2, 3), uniform(2, 2, 3));
        assert_ne!(uniform(1, 2, 3), uniform(1, 3, 3));
        assert_ne!(uniform(1, 2, 3), uniform(1, 2, 4));
        let n = 100_000u64;
        let (mut s, mut s2) = (0.0, 0.0);
        for i in 0..n {
            let u = uniform(7, 0, i);
            assert!((0.0..1.0).contains(&u));
            s += u;
            s2 += u * u;
        }
        let mean = s / n as f64;
        let var = s2 / n as f64 - mean * mean;
        assert!((mean - 0.5).abs() < 5e-3, "mean {mean}");
        assert!((var - 1.0 / 12.0).abs() < 2e-3, "var {var}");
    }

    #[test]
    fn normal_has_unit_variance() {
        let n = 50_000u64;
        let (mut s, mut s2) = (0.0, 0.0);
        for i in 0..n {
            let z = normal(3, 1, i);
            s += z;
            s2 += z * z;
        }
        let mean = s / n as f64;
        assert!(mean.abs() < 2e-2, "mean {mean}");
        assert!((s2 / n as f64 - 1.0).abs() < 3e-2);
    }
}
