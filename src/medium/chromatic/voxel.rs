use super::{ChannelStack, ChromaticMedium, StackMajorants};
use crate::Ray;
use crate::error::ParamError;
use crate::medium::{Aabb, Medium, SegmentUse, VoxelGrid, VoxelMajorants};
use crate::simd::Vec3x16;
use fearless_simd::{Simd, f32x16, mask32x16};
use glam::Vec3;

/// A dense grid of `N` densities per voxel over an axis-aligned box, each channel
/// interpolated trilinearly as [`VoxelGrid`] does (the same cell-centred convention,
/// clamping and bounds), with a majorant grid per channel.
///
/// Channel `c` is a [`VoxelGrid`] of its own ([`channel`](Self::channel)), so its
/// densities are bitwise those of the monochrome grid of the same samples, and its bounds
/// are that grid's majorant cells; the segments merge the channels' DDA walks as
/// [`ChannelStack`] does (with equal majorant resolutions the channels' cells coincide and
/// each cell is one segment). A lookup interpolates each channel: `N` times the arithmetic
/// of a monochrome lookup, one walk instead of `N`.
///
/// The samples are given interleaved, channel fastest (`data[v][c]` is channel `c` of voxel
/// `v = (k * ny + j) * nx + i`), the order of Mitsuba 3's multi-channel `.vol` files
/// ([`read_vol`](Self::read_vol), [`write_vol`](Self::write_vol)).
///
/// ```
/// use nulltrack::medium::{ChromaticMedium, ChromaticVoxelGrid};
/// use nulltrack::{Aabb, Vec3};
/// let rgb = ChromaticVoxelGrid::new([2, 1, 1], Aabb::unit(), vec![[0.0, 1.0, 2.0], [1.0, 1.0, 4.0]])
///     .unwrap();
/// assert_eq!(rgb.densities(Vec3::new(0.5, 0.5, 0.5)), [0.5, 1.0, 3.0]);
/// ```
#[derive(Clone, Debug)]
pub struct ChromaticVoxelGrid<const N: usize> {
    stack: ChannelStack<VoxelGrid, N>,
}

impl<const N: usize> ChromaticVoxelGrid<N> {
    /// The grid of resolution `resolution` over `bounds` with the interleaved samples `data`
    /// (one `[f32; N]` per voxel, x fastest). Errors as [`VoxelGrid::new`] does, for the
    /// first channel that is wrong.
    pub fn new(
        resolution: [usize; 3],
        bounds: Aabb,
        data: Vec<[f32; N]>,
    ) -> Result<ChromaticVoxelGrid<N>, ParamError> {
        let mut channels: [Option<VoxelGrid>; N] = [const { None }; N];
        for (c, slot) in channels.iter_mut().enumerate() {
            *slot = Some(VoxelGrid::new(
                resolution,
                bounds,
                data.iter().map(|v| v[c]).collect(),
            )?);
        }
        Self::from_channels(channels.map(|g| g.expect("every channel is built")))
    }

    /// The grid whose sample `(i, j, k)` is `f` at that voxel's centre, as
    /// [`VoxelGrid::from_fn`] (`f` called once per voxel, x fastest).
    pub fn from_fn(
        resolution: [usize; 3],
        bounds: Aabb,
        mut f: impl FnMut(Vec3) -> [f32; N],
    ) -> Result<ChromaticVoxelGrid<N>, ParamError> {
        if N == 0 {
            return Err(ParamError::InvalidGrid("a grid of 0 channels".into()));
        }
        // Channel 0 through `VoxelGrid::from_fn` (which checks the resolution before
        // allocating and computes the centres), the others kept as it calls `f`.
        let mut rest: Vec<Vec<f32>> = vec![Vec::new(); N - 1];
        let first = VoxelGrid::from_fn(resolution, bounds, |p| {
            let v = f(p);
            for (r, x) in rest.iter_mut().zip(&v[1..]) {
                r.push(*x);
            }
            v[0]
        })?;
        let mut rest = rest.into_iter();
        let mut first = Some(first);
        let mut channels: [Option<VoxelGrid>; N] = [const { None }; N];
        for (c, slot) in channels.iter_mut().enumerate() {
            *slot = Some(if c == 0 {
                first.take().expect("channel 0 once")
            } else {
                VoxelGrid::new(resolution, bounds, rest.next().expect("one per channel"))?
            });
        }
        Self::from_channels(channels.map(|g| g.expect("every channel is built")))
    }

    /// The grid whose channel `c` is `channels[c]`. Errors with
    /// [`ParamError::InvalidGrid`] when the channels differ in resolution or bounds (their
    /// majorant resolutions may differ), or when `N` is 0.
    pub fn from_channels(channels: [VoxelGrid; N]) -> Result<ChromaticVoxelGrid<N>, ParamError> {
        let Some(first) = channels.first() else {
            return Err(ParamError::InvalidGrid("a grid of 0 channels".into()));
        };
        if let Some((c, g)) = channels
            .iter()
            .enumerate()
            .find(|(_, g)| g.resolution() != first.resolution() || g.bounds() != first.bounds())
        {
            return Err(ParamError::InvalidGrid(format!(
                "channel {c} is {:?} over {:?}, channel 0 {:?} over {:?}",
                g.resolution(),
                g.bounds(),
                first.resolution(),
                first.bounds()
            )));
        }
        Ok(ChromaticVoxelGrid {
            stack: ChannelStack::new(channels),
        })
    }

    /// The same grid with every channel's majorant grid at resolution `resolution` (see
    /// [`VoxelGrid::with_majorant_resolution`]).
    pub fn with_majorant_resolution(self, resolution: [usize; 3]) -> Result<Self, ParamError> {
        let mut channels: [Option<VoxelGrid>; N] = [const { None }; N];
        for (slot, g) in channels.iter_mut().zip(self.stack.channels().iter()) {
            *slot = Some(g.clone().with_majorant_resolution(resolution)?);
        }
        Self::from_channels(channels.map(|g| g.expect("every channel is built")))
    }

    /// Channel `c` as a monochrome grid.
    ///
    /// # Panics
    ///
    /// When `c >= N`.
    pub fn channel(&self, c: usize) -> &VoxelGrid {
        &self.stack.channels()[c]
    }

    /// The voxel resolution `[nx, ny, nz]`.
    pub fn resolution(&self) -> [usize; 3] {
        self.channel(0).resolution()
    }

    /// The box the grid spans.
    pub fn bounds(&self) -> Aabb {
        self.channel(0).bounds()
    }

    /// The samples interleaved, channel fastest, voxels x fastest.
    pub fn samples(&self) -> impl Iterator<Item = [f32; N]> + '_ {
        let mut walks: Vec<_> = self.stack.channels().iter().map(|g| g.samples()).collect();
        let n = self.channel(0).samples().len();
        (0..n).map(move |_| core::array::from_fn(|c| walks[c].next().expect("equal lengths")))
    }
}

impl<const N: usize> ChromaticMedium<N> for ChromaticVoxelGrid<N> {
    type Majorants<'a> = StackMajorants<VoxelMajorants<'a>, N>;

    #[inline]
    fn densities(&self, p: Vec3) -> [f32; N] {
        core::array::from_fn(|c| self.stack.channels()[c].density(p))
    }

    /// Each channel grid's lane lookup ([`VoxelGrid`]'s, with its gathers).
    #[inline(always)]
    fn densities_lanes<S: Simd>(&self, p: &Vec3x16<S>, active: mask32x16<S>) -> [f32x16<S>; N] {
        self.stack.densities_lanes(p, active)
    }

    #[inline]
    fn majorants(&self, ray: &Ray, t_max: f32) -> Self::Majorants<'_> {
        self.stack.majorants(ray, t_max)
    }

    #[inline]
    fn majorants_for(&self, ray: &Ray, t_max: f32, use_: SegmentUse) -> Self::Majorants<'_> {
        self.stack.majorants_for(ray, t_max, use_)
    }
}
