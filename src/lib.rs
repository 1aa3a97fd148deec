//! # nulltrack
//!
//! Transmittance through participating media, estimated with null-collision trackers:
//! delta tracking, ratio tracking, ratio tracking that switches to delta tracking, residual
//! ratio tracking, and next-flight delta and ratio tracking, all walking one [`Medium`]
//! trait's majorant segments through one shared driver; power series and ray marching
//! beside them. [`AnyEstimator`] holds any of them, chosen at run time by its name.
//! Chromatic media ([`ChromaticMedium`](medium::ChromaticMedium), `N` densities per lookup)
//! get every channel's transmittance from one walk ([`ChromaticEstimator`]).
//!
//! ```
//! use nulltrack::{Procedural, RatioTracking, Ray, TransmittanceEstimator, Vec3, reference};
//! use rand::SeedableRng;
//!
//! let medium = Procedural::sin2(0.5, 2.5, 5.0, 3.0).unwrap();
//! let ray = Ray::new(Vec3::ZERO, Vec3::X).unwrap();
//! let mut rng = rand_pcg::Pcg64::seed_from_u64(1);
//! let n = 10_000;
//! let mean = (0..n)
//!     .map(|_| RatioTracking::default().estimate(&medium, &ray, 1.0, &mut rng).value as f64)
//!     .sum::<f64>() / n as f64;
//! let exact = reference::transmittance(&medium, &ray, 1.0, 1e-9).unwrap();
//! assert!((mean - exact).abs() < 0.01);
//! ```
#![deny(missing_docs)]

pub mod batch;
pub mod error;
pub mod medium;
mod ray;
pub mod reference;
pub mod simd;
pub mod track;

pub use batch::{BatchError, Stats, estimate_batch, estimate_stats};
pub use error::{InputError, ParamError};
pub use glam::Vec3;
pub use medium::{
    Aabb, ChromaticVdbGrid, Homogeneous, Loosened, MajorantSegment, Medium, Procedural, SegmentUse,
    Split, VdbError, VdbGrid, VdbMajorantKind, VdbRate, VdbRateLevel, VolError, VoxelGrid,
};
pub use ray::Ray;
pub use track::{
    AnyEstimator, DebiasedRayMarching, DeltaTracking, Estimate, NextFlightDeltaTracking,
    NextFlightRatioTracking, PowerSeriesCmf, PowerSeriesCumulative, RatioDeltaTracking,
    RatioTracking, ResidualRatioTracking, Status, TransmittanceEstimator, UnbiasedRayMarching,
    UnknownEstimator,
};
pub use track::{ChromaticEstimate, ChromaticEstimator, SpectralNorm, SpectralTracking};

/// The README's Rust examples, compiled and run as doc tests, so that the quick start and
/// the batch example cannot drift from the API.
#[cfg(doctest)]
#[doc = include_str!("../README.md")]
pub struct ReadmeDoctests;
