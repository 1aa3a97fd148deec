//! [`Channels`]: `N` colour channels as the lanes of a [`Real`], so that the trackers'
//! collision rules, written once over `Real`, run on every channel of a chromatic walk.
//!
//! Each operation is the `f32` operation channel by channel (`exp` is `f32::exp`), so a
//! channel computes bitwise what the scalar walk computes on the same inputs.

use super::{Mask, Real};
use std::ops::{Add, BitAnd, BitOr, Div, Mul, Neg, Not, Sub};

/// `N` numbers, one per channel.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct Channels<const N: usize>(pub [f32; N]);

/// `N` booleans, one per channel.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) struct ChannelMask<const N: usize>(pub [bool; N]);

macro_rules! channelwise {
    ($ty:ident, $trait:ident, $f:ident, $op:tt) => {
        impl<const N: usize> $trait for $ty<N> {
            type Output = $ty<N>;
            #[inline(always)]
            fn $f(self, o: $ty<N>) -> $ty<N> {
                $ty(core::array::from_fn(|c| self.0[c] $op o.0[c]))
            }
        }
    };
}
channelwise!(Channels, Add, add, +);
channelwise!(Channels, Sub, sub, -);
channelwise!(Channels, Mul, mul, *);
channelwise!(Channels, Div, div, /);
channelwise!(ChannelMask, BitAnd, bitand, &);
channelwise!(ChannelMask, BitOr, bitor, |);

impl<const N: usize> Neg for Channels<N> {
    type Output = Channels<N>;
    #[inline(always)]
    fn neg(self) -> Channels<N> {
        Channels(self.0.map(|x| -x))
    }
}

impl<const N: usize> Not for ChannelMask<N> {
    type Output = ChannelMask<N>;
    #[inline(always)]
    fn not(self) -> ChannelMask<N> {
        ChannelMask(self.0.map(|b| !b))
    }
}

impl<const N: usize> Mask for ChannelMask<N> {
    #[inline(always)]
    fn any(self) -> bool {
        self.0.iter().any(|&b| b)
    }
    #[inline(always)]
    fn select(mask: Self, a: Self, b: Self) -> Self {
        ChannelMask(core::array::from_fn(|c| {
            if mask.0[c] { a.0[c] } else { b.0[c] }
        }))
    }
}

impl<const N: usize> Real for Channels<N> {
    type Mask = ChannelMask<N>;
    #[inline(always)]
    fn splat_like(self, x: f32) -> Self {
        Channels([x; N])
    }
    #[inline(always)]
    fn exp(self) -> Self {
        Channels(self.0.map(f32::exp))
    }
    #[inline(always)]
    fn abs(self) -> Self {
        Channels(self.0.map(f32::abs))
    }
    #[inline(always)]
    fn lt(self, other: Self) -> ChannelMask<N> {
        ChannelMask(core::array::from_fn(|c| self.0[c] < other.0[c]))
    }
    #[inline(always)]
    fn eq(self, other: Self) -> ChannelMask<N> {
        ChannelMask(core::array::from_fn(|c| self.0[c] == other.0[c]))
    }
    #[inline(always)]
    fn select(mask: ChannelMask<N>, a: Self, b: Self) -> Self {
        Channels(core::array::from_fn(|c| {
            if mask.0[c] { a.0[c] } else { b.0[c] }
        }))
    }
    #[inline(always)]
    fn mask_like(self, x: bool) -> ChannelMask<N> {
        ChannelMask([x; N])
    }
}
