use super::{ChromaticMedium, ChromaticSegment};
use crate::Ray;
use crate::medium::{MajorantSegment, Medium, SegmentUse};
use crate::simd::Vec3x16;
use fearless_simd::{Simd, SimdBase, f32x16, mask32x16};
use glam::Vec3;

/// `N` monochrome media as the `N` channels of one chromatic medium: channel `c`'s density
/// and bounds are `channels[c]`'s.
///
/// Its segments merge the channels' own: a new segment starts wherever some channel's
/// does, and a channel with no segment over a piece is vacuum there (bound, control and
/// residual 0). Each lookup asks every channel once. Use it for channels of different
/// shapes (a different procedural field per channel; [`ChromaticVdbGrid`](crate::ChromaticVdbGrid)
/// merges its three component trees' walks with it); a medium that computes its channels together, such as
/// [`ChromaticProcedural`](super::ChromaticProcedural) with a [`Tinted`](super::Tinted)
/// field, shares the work between them instead.
///
/// ```
/// use nulltrack::medium::{ChannelStack, ChromaticMedium};
/// use nulltrack::{Aabb, Procedural, Ray, Vec3};
/// // Density 1 in the unit cube, density 2 in the cube from 0.5 to 2.
/// let a = Procedural::ramp(1.0, Vec3::ZERO, Aabb::unit()).unwrap();
/// let b = Procedural::ramp(2.0, Vec3::ZERO, Aabb::new(Vec3::splat(0.5), Vec3::splat(2.0)).unwrap())
///     .unwrap();
/// let stack = ChannelStack::new([a, b]);
/// let ray = Ray::new(Vec3::new(0.0, 0.75, 0.75), Vec3::X).unwrap();
/// let segs: Vec<_> = stack.majorants(&ray, 10.0).collect();
/// // [0, 0.5): only the first; [0.5, 1): both; [1, 2): only the second.
/// assert_eq!(segs.len(), 3);
/// assert_eq!(segs[1].bounds, [1.0, 2.0]);
/// assert_eq!(segs[2].bounds, [0.0, 2.0]);
/// ```
#[derive(Clone, Debug)]
pub struct ChannelStack<M, const N: usize> {
    channels: [M; N],
}

impl<M: Medium, const N: usize> ChannelStack<M, N> {
    /// The chromatic medium whose channel `c` is `channels[c]`.
    pub fn new(channels: [M; N]) -> ChannelStack<M, N> {
        ChannelStack { channels }
    }

    /// The channels.
    pub fn channels(&self) -> &[M; N] {
        &self.channels
    }
}

/// The merged segments of a [`ChannelStack`] (see there).
///
/// Each step uses only the channels' own boundaries (no arithmetic on `t`), so the merged
/// boundaries are exactly theirs. A channel's segment that is not valid or starts before
/// its previous one ended makes the walk yield one invalid segment (the estimators then
/// report [`Status::InvalidMedium`](crate::Status)) and end. The walk ends after at most
/// twice as many steps as the channels have segments.
pub struct StackMajorants<I, const N: usize> {
    walks: [I; N],
    /// Each channel's current segment (`None` once its walk is over).
    current: [Option<MajorantSegment>; N],
    /// Where each channel's last segment ended.
    ended: [f32; N],
    /// The start of the next merged segment: every channel's segments before it are used.
    t: f32,
    done: bool,
}

impl<I: Iterator<Item = MajorantSegment>, const N: usize> StackMajorants<I, N> {
    fn new(mut walks: [I; N]) -> StackMajorants<I, N> {
        let current = core::array::from_fn(|c| walks[c].next());
        StackMajorants {
            walks,
            current,
            ended: [f32::NEG_INFINITY; N],
            t: f32::NEG_INFINITY,
            done: false,
        }
    }

    /// The invalid segment that ends the walk.
    fn fail(&mut self) -> Option<ChromaticSegment<N>> {
        self.done = true;
        Some(ChromaticSegment::new(f32::NAN, f32::NAN, [f32::NAN; N]))
    }
}

impl<I: Iterator<Item = MajorantSegment>, const N: usize> Iterator for StackMajorants<I, N> {
    type Item = ChromaticSegment<N>;

    fn next(&mut self) -> Option<ChromaticSegment<N>> {
        loop {
            if self.done {
                return None;
            }
            // Drop every channel's segments that end by `t`, checking each new one.
            for c in 0..N {
                while let Some(s) = self.current[c] {
                    if !s.is_valid() || s.t_min < self.ended[c] {
                        return self.fail();
                    }
                    if s.t_max > self.t {
                        break;
                    }
                    self.ended[c] = s.t_max;
                    self.current[c] = self.walks[c].next();
                }
            }
            // The next piece starts where the first channel covers something at or after `t`
            // and ends at the next boundary of any channel.
            let Some(start) = self
                .current
                .iter()
                .flatten()
                .map(|s| s.t_min.max(self.t))
                .reduce(f32::min)
            else {
                self.done = true;
                return None;
            };
            let end = self
                .current
                .iter()
                .flatten()
                .map(|s| if s.t_min > start { s.t_min } else { s.t_max })
                .fold(f32::INFINITY, f32::min);
            self.t = end;
            if end > start {
                let channels = core::array::from_fn(|c| match self.current[c] {
                    Some(s) if s.t_min <= start => s,
                    _ => MajorantSegment::new(start, end, 0.0),
                });
                return Some(ChromaticSegment::from_channels(start, end, channels));
            }
        }
    }
}

impl<M: Medium, const N: usize> ChromaticMedium<N> for ChannelStack<M, N> {
    type Majorants<'a>
        = StackMajorants<M::Majorants<'a>, N>
    where
        Self: 'a;

    #[inline(always)]
    fn densities(&self, p: Vec3) -> [f32; N] {
        core::array::from_fn(|c| self.channels[c].density(p))
    }

    /// Each channel's lane lookup.
    #[inline(always)]
    fn densities_lanes<S: Simd>(&self, p: &Vec3x16<S>, active: mask32x16<S>) -> [f32x16<S>; N] {
        // A loop, not `from_fn`: it must inline into the walk.
        let mut out = [f32x16::splat(p.x.simd, 0.0); N];
        for (o, m) in out.iter_mut().zip(&self.channels) {
            *o = m.density_lanes(p, active);
        }
        out
    }

    fn majorants(&self, ray: &Ray, t_max: f32) -> Self::Majorants<'_> {
        StackMajorants::new(core::array::from_fn(|c| {
            self.channels[c].majorants(ray, t_max)
        }))
    }

    fn majorants_for(&self, ray: &Ray, t_max: f32, use_: SegmentUse) -> Self::Majorants<'_> {
        StackMajorants::new(core::array::from_fn(|c| {
            self.channels[c].majorants_for(ray, t_max, use_)
        }))
    }

    fn optical_depths(&self, ray: &Ray, t_max: f32) -> Option<[f64; N]> {
        let mut out = [0.0; N];
        for (o, m) in out.iter_mut().zip(&self.channels) {
            *o = m.optical_depth(ray, t_max)?;
        }
        Some(out)
    }
}
