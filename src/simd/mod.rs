//! The arithmetic the estimators are written in, so that one algorithm source serves the
//! scalar path and the SIMD lanes (as in Mitsuba 3): the estimators' collision steps are
//! generic over [`Real`], with masks instead of branches.
//!
//! [`Real`] is implemented for `f32` (the scalar path) and for `fearless_simd`'s `f32x16`
//! (16 lanes, one vector on AVX-512, two on AVX2, four on SSE2), which the batch API runs
//! with run-time dispatch ([`batch`](crate::batch)). This module also holds what the lanes
//! need: vectorised [`math`] (`ln`, `exp`, `sin` with stated error bounds), the
//! per-estimate random streams ([`EstimateRng`]) and points in lanes ([`Vec3x16`], the
//! argument of [`Medium::density_lanes`](crate::Medium::density_lanes)).

mod channels;
mod gather;
pub mod math;
mod real;
mod rng;
mod vec3x16;

pub use fearless_simd;
pub use rng::EstimateRng;
pub use vec3x16::{Vec3x16, density_per_lane};

pub use real::{Mask, Real};
pub(crate) use rng::{LaneRng, Word, ray_key, seed_key, stream_state, survival, uniform};

pub(crate) use channels::{ChannelMask, Channels};
pub(crate) use gather::{gather, gather_pairs};
pub(crate) use real::{Lanewise, lanewise, settle};
pub(crate) use vec3x16::contains_lanes;
