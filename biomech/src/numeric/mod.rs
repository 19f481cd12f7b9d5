//! Numeric building blocks shared by the stages: the zero-phase Butterworth low-pass
//! ([`filter`]), cubic splines ([`spline`]) and the statistics ([`stats`]).

pub mod filter;
pub mod spline;
pub mod stats;
