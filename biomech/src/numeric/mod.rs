//! Numeric building blocks shared by the stages: the zero-phase Butterworth low-pass
//! ([`filter`]), cubic splines ([`spline`]) and the statistics ([`stats`]).

pub mod filter;
pub mod spline;
pub mod stats;

/// The SplitMix64 finalizer: a well-mixed 64-bit function of `x`.
pub fn mix64(mut x: u64) -> u64 {
    x = (x ^ (x >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    x = (x ^ (x >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    x ^ (x >> 31)
}

/// SplitMix64's step: the golden-ratio increment, then [`mix64`] (seeds from seeds).
pub fn splitmix64(x: u64) -> u64 {
    mix64(x.wrapping_add(GOLDEN_GAMMA))
}

/// SplitMix64's increment, ⌊2⁶⁴/φ⌋.
pub const GOLDEN_GAMMA: u64 = 0x9E37_79B9_7F4A_7C15;

/// An angle difference brought into [−π, π).
pub fn wrap_angle(a: f64) -> f64 {
    (a + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU) - std::f64::consts::PI
}
