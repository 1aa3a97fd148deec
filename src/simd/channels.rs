//! [`Channels`]: `N` colour channels as the lanes of a [`Real`], so that the trackers'
//! collision rules, written once over `Real`, run on every channel of a chromatic walk.
//!
//! `Channels<N>` holds one `f32` per channel (the scalar chromatic walk); `Channels<N, V>`
//! one `V` per channel for any `V: Real`, `f32x16` in the chromatic lane walk: 16 walks
//! of `N` channels each, channel `c` of lane `l` in `self.0[c][l]`.
//!
//! Every operation is a plain loop over the channels, never `array::map` or `from_fn`: on
//! the lanes each must inline into the walk compiled for its instruction set, and those
//! two are left out of line for arrays of vectors (a call out of line loses the target
//! features, and every vector operation in it becomes a call).
//!
//! Each operation is `V`'s operation channel by channel (for `f32`, `exp` is `f32::exp`), so
//! a channel computes bitwise what the walk of `V` computes on the same inputs: the scalar
//! chromatic walk's channel what the scalar walk computes, the chromatic lane walk's
//! channel what the monochrome lane walk computes.

// Index loops over the channels: the plainest code to inline (see above).
#![allow(clippy::needless_range_loop)]

use super::{Lanewise, Mask, Real};
use std::ops::{Add, BitAnd, BitOr, Div, Mul, Neg, Not, Sub};

/// `N` numbers, one per channel, each a `V` (by default one `f32`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct Channels<const N: usize, V = f32>(pub [V; N]);

/// `N` masks, one per channel, each a `K` (by default one `bool`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) struct ChannelMask<const N: usize, K = bool>(pub [K; N]);

macro_rules! channelwise {
    ($ty:ident, $trait:ident, $f:ident, $op:tt) => {
        impl<const N: usize, V: Copy + $trait<Output = V>> $trait for $ty<N, V> {
            type Output = $ty<N, V>;
            #[inline(always)]
            fn $f(self, o: $ty<N, V>) -> $ty<N, V> {
                let mut out = self.0;
                for c in 0..N {
                    out[c] = self.0[c] $op o.0[c];
                }
                $ty(out)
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

impl<const N: usize, V: Copy + Neg<Output = V>> Neg for Channels<N, V> {
    type Output = Channels<N, V>;
    #[inline(always)]
    fn neg(self) -> Channels<N, V> {
        let mut out = self.0;
        for x in &mut out {
            *x = -*x;
        }
        Channels(out)
    }
}

impl<const N: usize, K: Copy + Not<Output = K>> Not for ChannelMask<N, K> {
    type Output = ChannelMask<N, K>;
    #[inline(always)]
    fn not(self) -> ChannelMask<N, K> {
        let mut out = self.0;
        for b in &mut out {
            *b = !*b;
        }
        ChannelMask(out)
    }
}

impl<const N: usize, K: Mask> Mask for ChannelMask<N, K> {
    #[inline(always)]
    fn any(self) -> bool {
        let mut any = false;
        for b in self.0 {
            any |= b.any();
        }
        any
    }
    #[inline(always)]
    fn select(mask: Self, a: Self, b: Self) -> Self {
        let mut out = b.0;
        for c in 0..N {
            out[c] = K::select(mask.0[c], a.0[c], b.0[c]);
        }
        ChannelMask(out)
    }
}

impl<const N: usize, K: Copy> ChannelMask<N, K> {
    /// `k` in every channel.
    #[inline(always)]
    pub(crate) fn splat(k: K) -> ChannelMask<N, K> {
        ChannelMask([k; N])
    }
}

impl<const N: usize, K: Mask> ChannelMask<N, K> {
    /// Per lane, whether some channel is set (`false` for no channel, for which `zero` is
    /// the mask with no lane set).
    #[inline(always)]
    pub(crate) fn any_channel(self, zero: K) -> K {
        let mut any = zero;
        for b in self.0 {
            any = any | b;
        }
        any
    }

    /// Per channel, `self & k`.
    #[inline(always)]
    pub(crate) fn and(self, k: K) -> ChannelMask<N, K> {
        let mut out = self.0;
        for b in &mut out {
            *b = *b & k;
        }
        ChannelMask(out)
    }

    /// Per channel, `self | k`.
    #[inline(always)]
    pub(crate) fn or(self, k: K) -> ChannelMask<N, K> {
        let mut out = self.0;
        for b in &mut out {
            *b = *b | k;
        }
        ChannelMask(out)
    }
}

impl<const N: usize, V: Copy> Channels<N, V> {
    /// `v` in every channel.
    #[inline(always)]
    pub(crate) fn splat(v: V) -> Channels<N, V> {
        Channels([v; N])
    }
}

impl<const N: usize, V: Real> Channels<N, V> {
    /// A mask per channel, every one clear: the array the comparisons fill.
    #[inline(always)]
    fn clear(self) -> [V::Mask; N] {
        match self.0.first() {
            Some(&x) => [x.mask_like(false); N],
            // No channel: nothing to fill, and `from_fn` calls nothing.
            None => core::array::from_fn(|_| unreachable!("no channel to fill")),
        }
    }
}

impl<const N: usize, V: Real> Real for Channels<N, V> {
    type Mask = ChannelMask<N, V::Mask>;
    #[inline(always)]
    fn splat_like(self, x: f32) -> Self {
        let mut out = self.0;
        for v in &mut out {
            *v = v.splat_like(x);
        }
        Channels(out)
    }
    #[inline(always)]
    fn exp(self) -> Self {
        let mut out = self.0;
        for v in &mut out {
            *v = v.exp();
        }
        Channels(out)
    }
    #[inline(always)]
    fn abs(self) -> Self {
        let mut out = self.0;
        for v in &mut out {
            *v = v.abs();
        }
        Channels(out)
    }
    #[inline(always)]
    fn lt(self, other: Self) -> Self::Mask {
        let mut out = self.clear();
        for c in 0..N {
            out[c] = self.0[c].lt(other.0[c]);
        }
        ChannelMask(out)
    }
    #[inline(always)]
    fn eq(self, other: Self) -> Self::Mask {
        let mut out = self.clear();
        for c in 0..N {
            out[c] = self.0[c].eq(other.0[c]);
        }
        ChannelMask(out)
    }
    #[inline(always)]
    fn select(mask: Self::Mask, a: Self, b: Self) -> Self {
        let mut out = b.0;
        for c in 0..N {
            out[c] = V::select(mask.0[c], a.0[c], b.0[c]);
        }
        Channels(out)
    }
    #[inline(always)]
    fn mask_like(self, x: bool) -> Self::Mask {
        let mut out = self.clear();
        for (k, v) in out.iter_mut().zip(self.0) {
            *k = v.mask_like(x);
        }
        ChannelMask(out)
    }
}

/// Channels as a walk's whole state (spectral tracking's weights), merged lane by lane.
impl<const N: usize, V: Real> Lanewise<Channels<N, V>> for Channels<N, V> {
    #[inline(always)]
    fn select(mask: ChannelMask<N, V::Mask>, a: &Self, b: &Self) -> Self {
        Real::select(mask, *a, *b)
    }
}
