//! A dense voxel grid of densities, interpolated trilinearly, with a coarse grid of
//! majorants walked by a 3D DDA.

mod cost_model;
mod dda;
mod vol;

pub use cost_model::MajorantChoice;
pub use dda::VoxelMajorants;
pub use vol::VolError;

use super::{Aabb, Medium, SegmentUse};
use crate::Ray;
use crate::error::ParamError;
use crate::simd::{Vec3x16, contains_lanes, density_per_lane, gather_pairs};
use fearless_simd::{Bytes, Select, Simd, SimdBase, SimdFloat, SimdInt, f32x16, i32x16, mask32x16};
use glam::Vec3;
use std::fmt;

/// The majorant grid's resolution along an axis when none is asked for, clamped to the
/// voxel grid's resolution.
const DEFAULT_MAJORANT_RESOLUTION: usize = 16;

/// How far, in voxels, each majorant cell's footprint is widened on every side before the
/// voxels that influence it are gathered.
///
/// The DDA's cell boundaries and the point `origin + t * dir` a tracker looks up are both
/// rounded, so a point in a segment can land a hair outside the cell it was attributed to.
/// The widening makes the cell's bound cover such points too. It costs nothing in the usual
/// case: when the majorant resolution divides the voxel resolution the footprint's ends sit
/// at half-integer voxel coordinates, and widening them by less than half a voxel gathers
/// the same voxels.
const FOOTPRINT_PAD: f64 = 1.0 / 64.0;

/// The factor by which a majorant cell's maximum is rounded up.
///
/// Trilinear interpolation is a convex combination of the eight neighbouring samples, so in
/// exact arithmetic it never exceeds their maximum; in `f32` each of the seven lerps can
/// round past its endpoints by an ulp or two. Sixteen ulps covers the three nested levels
/// with room to spare. Cells whose samples are all equal are left exact: the lerps of equal
/// values are exact, so a constant grid keeps `majorant == control == density`.
const ROUND_UP: f32 = 1.0 + 16.0 * f32::EPSILON;

/// A dense grid of densities over an axis-aligned box, interpolated trilinearly.
///
/// # Convention
///
/// The interpolation follows Mitsuba 3's `gridvolume` (a Dr.Jit texture with linear
/// filtering and `clamp` wrapping):
///
/// - the samples are **cell-centred**: sample `(i, j, k)` of a grid of resolution
///   `(nx, ny, nz)` sits at `bounds.min + (i + 0.5, j + 0.5, k + 0.5) * extent / res`;
/// - the continuous index of a point `p` is `u = (p - bounds.min) * res / extent - 0.5`,
///   **clamped** to `[0, n - 1]` on each axis, so between the box's boundary and the outermost
///   cell centre the density is the edge sample's value;
/// - the density is the trilinear interpolation of the eight samples around the clamped
///   index, and **0 outside the box** (the boundary itself is inside).
///
/// The samples are stored x fastest, then y, then z: sample `(i, j, k)` is
/// `data[(k * ny + j) * nx + i]`, the order of Mitsuba's `.vol` files
/// ([`read_vol`](VoxelGrid::read_vol), [`write_vol`](VoxelGrid::write_vol)).
///
/// # Majorants
///
/// A coarse majorant grid over the same box (by default 16 cells per axis, or fewer when
/// the voxel grid is smaller; see [`with_majorant_resolution`](Self::with_majorant_resolution))
/// stores, for each cell, the maximum and the minimum of every sample that influences the
/// density anywhere in the cell. [`majorants`](Medium::majorants) walks the cells the ray
/// crosses and yields one [`MajorantSegment`](super::MajorantSegment) per cell, whose
/// `majorant` is the cell's maximum, `control` its minimum and `residual` their difference:
/// since the density is a convex combination of the samples it is gathered from, it lies
/// between the two, and `|density - control| <= residual`. The maximum is rounded up by
/// 16 ulps where the cell's samples differ, so that it bounds the density as computed in
/// `f32` too; a cell whose samples are all equal keeps `majorant == control` and a residual
/// of 0.
///
/// # What each estimator walks
///
/// A grid as read (`new`, `from_fn`, `read_vol`) also builds, once, the structure a cost
/// model chose for each estimator family ([`majorant_choice`](Self::majorant_choice),
/// given by [`majorants_for`](Medium::majorants_for) with the estimator's
/// [`SegmentUse`]): delta tracking gets the majorant grid whose estimate is cheapest (its
/// variance `T (1 - T)` does not depend on the bound), ratio-type trackers a grid and a
/// factor `k >= 1` on its bounds (they are unbiased at any rate, and a looser one lowers
/// their variance), the next-flight trackers the pair their variance under the bound
/// (closed forms) favours. Delta and ratio tracking walk their grid with cells coalesced
/// along the ray wherever a segment boundary costs more than the null collisions a merge
/// adds; residual ratio tracking and the next-flight trackers walk their cells as they are
/// (a merge would loosen what their variance depends on). The ray-marching estimators
/// ([`SegmentUse::Control`]) get a grid and a factor `k` on its bounds chosen by a pilot of
/// debiased ray marching's comb along fixed rays (a looser control buys more comb
/// points); the power series ([`SegmentUse::PowerSeries`]) a grid and a factor chosen by
/// the p-series CMF's exact variance and cost along the same rays, cells uncoalesced. Every structure bounds the density as the segments
/// above do, so no estimator sees a violation. [`majorants`](Medium::majorants) and any
/// grid whose resolution was set with
/// [`with_majorant_resolution`](Self::with_majorant_resolution) (or wrapped in
/// [`Loosened`](crate::Loosened) or [`Split`](crate::Split)) walk the majorant grid above,
/// one segment per cell, as set.
///
/// # Memory
///
/// The grid holds its samples once, padded with a replica of the last sample along x, and
/// along y and z where they have more than one sample: `(nx + 1) (ny + 1) (nz + 1)` values
/// for `nx, ny, nz >= 2` (5 % more than `nx ny nz` at 64^3, 0.6 % at 512^3), so that the
/// eight neighbours of every point are at fixed offsets from its first sample, for
/// [`density`](Medium::density) and the gathers of
/// [`density_lanes`](Medium::density_lanes) alike (grids of more than `i32::MAX` padded
/// samples, the gathers' limit, are looked up lane by lane). [`samples`](Self::samples)
/// gives them back as given.
///
/// ```
/// use nulltrack::{Aabb, Medium, Ray, Vec3, VoxelGrid};
///
/// // Two voxels side by side in the unit cube: 0 on the left, 1 on the right.
/// let grid = VoxelGrid::new([2, 1, 1], Aabb::unit(), vec![0.0, 1.0]).unwrap();
/// assert_eq!(grid.density(Vec3::new(0.25, 0.5, 0.5)), 0.0); // the left cell's centre
/// assert_eq!(grid.density(Vec3::new(0.5, 0.5, 0.5)), 0.5); // halfway between the centres
/// assert_eq!(grid.density(Vec3::new(0.9, 0.5, 0.5)), 1.0); // clamped past the right centre
/// assert_eq!(grid.density(Vec3::new(1.5, 0.5, 0.5)), 0.0); // outside the box
///
/// // The majorant segments of a ray cover its passage through the box.
/// let ray = Ray::new(Vec3::new(-1.0, 0.5, 0.5), Vec3::X).unwrap();
/// let segments: Vec<_> = grid.majorants(&ray, f32::INFINITY).collect();
/// assert_eq!(segments.len(), 2);
/// assert_eq!((segments[0].t_min, segments[1].t_max), (1.0, 2.0));
/// assert!(segments.iter().all(|s| s.majorant >= 1.0 && s.control == 0.0));
/// ```
#[derive(Clone)]
pub struct VoxelGrid {
    res: [usize; 3],
    bounds: Aabb,
    max_density: f32,
    /// `res / extent`, so that `density` maps a point to its continuous index with a
    /// subtraction and a multiplication.
    to_index: Vec3,
    /// `res - 1`: the upper clamp of the continuous index.
    index_max: Vec3,
    /// The samples: see [`Padded`].
    padded: Padded,
    /// The majorant grid of [`majorants`](Medium::majorants), and of every use once a
    /// resolution was set explicitly.
    majorants: MajorantGrid,
    /// For a grid as read, the structures the cost model chose for each use.
    tuned: Option<std::sync::Arc<Tuned>>,
}

/// The structures a grid as read gives the estimators ([`cost_model`]): the chosen grids
/// (by index) and their factors and coalescing, per use.
#[derive(Clone)]
struct Tuned {
    grids: Vec<MajorantGrid>,
    /// `(grid, choice)` for bound, rate, residual, control, the two next-flight uses and
    /// the power series.
    uses: [(usize, MajorantChoice); 7],
}

impl Tuned {
    /// The model's choices for `grid` (as built, not yet tuned) of samples `data`.
    fn choose(grid: &VoxelGrid, data: &[f32]) -> Tuned {
        let res = grid.res;
        let extent = grid.bounds.max() - grid.bounds.min();
        let mut sizes: Vec<[usize; 3]> = cost_model::RESOLUTIONS
            .iter()
            .map(|&m| res.map(|n| n.min(m)))
            .collect();
        sizes.dedup();
        let grids: Vec<MajorantGrid> = sizes
            .iter()
            .map(|&m| MajorantGrid::build(res, data, m, extent))
            .collect();
        let candidates: Vec<([usize; 3], cost_model::Moments)> = grids
            .iter()
            .map(|g| (g.res, cost_model::Moments::of(res, data, g)))
            .collect();
        let e = extent.as_dvec3();
        let (volume, surface) = (e.x * e.y * e.z, 2.0 * (e.x * e.y + e.y * e.z + e.z * e.x));
        let geometry = cost_model::Geometry {
            chord: 4.0 * volume / surface,
            extent: e.to_array(),
        };
        let mean = data.iter().map(|&v| v as f64).sum::<f64>() / data.len() as f64;
        let [bound, rate, residual, flight_bound, flight_rate] = [
            SegmentUse::Bound,
            SegmentUse::Rate,
            SegmentUse::Residual,
            SegmentUse::NextFlightBound,
            SegmentUse::NextFlightRate,
        ]
        .map(|u| cost_model::choose(u, &geometry, mean, &candidates));
        let control = cost_model::choose_control(grid, &grids);
        let series = cost_model::choose_series(grid, &grids);
        let uses = [
            bound,
            rate,
            residual,
            control,
            flight_bound,
            flight_rate,
            series,
        ];
        // Keep only the grids a use walks, renumbered.
        let mut kept: Vec<usize> = uses.iter().map(|(i, _)| *i).collect();
        kept.sort_unstable();
        kept.dedup();
        let uses = uses.map(|(i, c)| (kept.binary_search(&i).unwrap_or(0), c));
        let mut grids: Vec<Option<MajorantGrid>> = grids.into_iter().map(Some).collect();
        let grids = kept.iter().filter_map(|&i| grids[i].take()).collect();
        Tuned { grids, uses }
    }

    /// The grid and choice for `use_`.
    fn get(&self, use_: SegmentUse) -> Option<(&MajorantGrid, MajorantChoice)> {
        let slot = match use_ {
            SegmentUse::Bound => 0,
            // Ratio tracking's rate need not bound, but its bounds serve (the same model).
            SegmentUse::Rate | SegmentUse::AnyRate => 1,
            SegmentUse::Residual => 2,
            SegmentUse::Control => 3,
            SegmentUse::NextFlightBound => 4,
            SegmentUse::NextFlightRate => 5,
            SegmentUse::PowerSeries => 6,
        };
        let (g, c) = self.uses[slot];
        Some((&self.grids[g], c))
    }
}

/// The samples with one more along x, and along y and z where they have more than one, a
/// replica of the last: with `py = ny + (ny > 1)` and `pz = nz + (nz > 1)`, sample
/// `(i, j, k)` with `i <= nx`, `j < py`, `k < pz` is `data[(k py + j) (nx + 1) + i]` and
/// equals sample `(min(i, nx - 1), min(j, ny - 1), min(k, nz - 1))`.
///
/// Trilinear interpolation reads the upper neighbour along an axis, whose weight is 0 on
/// the last sample (the clamped index sits on it, so its fraction is 0): the replica puts
/// that same sample at the neighbour's place, so the eight neighbours are at fixed offsets
/// with no edge test, and the lerps see the same operands on every path. Along an axis of
/// one sample the index is always 0 and the neighbour's offset is 0 (`row` or `slice` 0),
/// which saves the replica: a `512 x 512 x 1` grid is stored in `513 x 512` values.
#[derive(Clone)]
struct Padded {
    data: Vec<f32>,
    /// The offset of the upper neighbour along y: `nx + 1`, or 0 when `ny == 1`.
    row: usize,
    /// The offset of the upper neighbour along z: `(nx + 1) py`, or 0 when `nz == 1`.
    slice: usize,
    /// The distances between rows and between slices in `data`, `nx + 1` and `(nx + 1) py`.
    strides: [usize; 2],
    /// Whether every offset fits the gathers' 32-bit signed offsets.
    gathers: bool,
}

impl Padded {
    /// Errors when the padded grid's size in bytes exceeds the address space.
    fn new(res: [usize; 3], data: &[f32]) -> Result<Padded, ParamError> {
        let [nx, ny, nz] = res;
        let (py, pz) = (ny + usize::from(ny > 1), nz + usize::from(nz > 1));
        let strides = [nx + 1, (nx + 1) * py];
        let len = strides[1]
            .checked_mul(pz)
            .filter(|&n| n <= isize::MAX as usize / size_of::<f32>())
            .ok_or_else(|| {
                ParamError::InvalidGrid(format!(
                    "resolution {res:?} padded to {} x {py} x {pz} overflows the address space",
                    nx + 1
                ))
            })?;
        let mut padded = Vec::with_capacity(len);
        for k in 0..pz {
            for j in 0..py {
                let start = (k.min(nz - 1) * ny + j.min(ny - 1)) * nx;
                padded.extend_from_slice(&data[start..start + nx]);
                padded.push(data[start + nx - 1]);
            }
        }
        Ok(Padded {
            data: padded,
            row: if ny > 1 { strides[0] } else { 0 },
            slice: if nz > 1 { strides[1] } else { 0 },
            strides,
            gathers: len <= i32::MAX as usize,
        })
    }

    /// The offset of sample `(i, j, k)`.
    #[inline(always)]
    fn offset(&self, i: usize, j: usize, k: usize) -> usize {
        k * self.strides[1] + j * self.strides[0] + i
    }
}

/// The coarse grid of per-cell bounds walked by [`VoxelMajorants`].
#[derive(Clone)]
struct MajorantGrid {
    res: [usize; 3],
    /// The bound on the density in each cell (x fastest), rounded up by [`ROUND_UP`].
    max: Vec<f32>,
    /// The lower bound on the density in each cell, the segments' control.
    min: Vec<f32>,
    /// The size of a cell, in world units.
    cell_size: Vec3,
    /// `1 / cell_size`.
    inv_cell_size: Vec3,
}

impl VoxelGrid {
    /// The grid of resolution `resolution = [nx, ny, nz]` over `bounds`, with the samples
    /// `data` stored x fastest (sample `(i, j, k)` is `data[(k * ny + j) * nx + i]`).
    ///
    /// Errors with [`ParamError::InvalidGrid`] when a resolution is 0 or above `i32::MAX`
    /// (the `.vol` format's limit), when the number of voxels overflows, when `data` has
    /// another length, or when a sample is NaN, infinite or negative (the message names the
    /// first such voxel); with [`ParamError::InvalidBounds`] when the box's extent is not
    /// representable.
    ///
    /// The majorant grid has the default resolution, 16 cells per axis or the voxel
    /// resolution when smaller; see [`with_majorant_resolution`](Self::with_majorant_resolution).
    pub fn new(
        resolution: [usize; 3],
        bounds: Aabb,
        data: Vec<f32>,
    ) -> Result<VoxelGrid, ParamError> {
        let len = voxel_count(resolution)?;
        if data.len() != len {
            return Err(ParamError::InvalidGrid(format!(
                "resolution {resolution:?} needs {len} voxels, got {}",
                data.len()
            )));
        }
        if let Some(index) = data.iter().position(|v| !(v.is_finite() && *v >= 0.0)) {
            let [nx, ny, _] = resolution;
            let (i, j, k) = (index % nx, index / nx % ny, index / (nx * ny));
            return Err(ParamError::InvalidGrid(format!(
                "voxel {index} (i = {i}, j = {j}, k = {k}) is {}, must be finite and >= 0",
                data[index]
            )));
        }
        let extent = bounds.max() - bounds.min();
        let res_f = Vec3::new(
            resolution[0] as f32,
            resolution[1] as f32,
            resolution[2] as f32,
        );
        let to_index = res_f / extent;
        if !(extent.is_finite() && to_index.is_finite() && to_index.cmpgt(Vec3::ZERO).all()) {
            return Err(ParamError::InvalidBounds);
        }
        let max_density = data.iter().copied().fold(0.0, f32::max);
        let majorant_res = resolution.map(|n| n.min(DEFAULT_MAJORANT_RESOLUTION));
        let majorants = MajorantGrid::build(resolution, &data, majorant_res, extent);
        let padded = Padded::new(resolution, &data)?;
        let mut grid = VoxelGrid {
            res: resolution,
            bounds,
            max_density,
            to_index,
            index_max: Vec3::from(resolution.map(last_index)),
            padded,
            majorants,
            tuned: None,
        };
        // The control's pilot looks the grid up, so the choice comes once the grid exists.
        grid.tuned = Some(std::sync::Arc::new(Tuned::choose(&grid, &data)));
        Ok(grid)
    }

    /// The grid of resolution `resolution` over `bounds` whose sample `(i, j, k)` is `f` at
    /// that sample's cell centre, `bounds.min + (i + 0.5, j + 0.5, k + 0.5) * extent / res`.
    ///
    /// `f` is called once per voxel, x fastest, then y, then z. Errors as
    /// [`new`](Self::new) does; the resolution is checked before anything is allocated.
    ///
    /// ```
    /// use nulltrack::{Aabb, Medium, Vec3, VoxelGrid};
    /// let grid = VoxelGrid::from_fn([8, 8, 8], Aabb::unit(), |p| p.x).unwrap();
    /// assert!((grid.density(Vec3::new(0.5, 0.2, 0.7)) - 0.5).abs() < 1e-6);
    /// assert!(VoxelGrid::from_fn([8, 8, 8], Aabb::unit(), |p| p.x - 0.5).is_err());
    /// ```
    pub fn from_fn(
        resolution: [usize; 3],
        bounds: Aabb,
        mut f: impl FnMut(Vec3) -> f32,
    ) -> Result<VoxelGrid, ParamError> {
        let len = voxel_count(resolution)?;
        let (min, extent) = (
            bounds.min().as_dvec3(),
            (bounds.max() - bounds.min()).as_dvec3(),
        );
        // The centres in f64 so that they are the correctly rounded cell centres.
        let centre = |axis: usize, i: usize| {
            (min[axis] + (i as f64 + 0.5) * extent[axis] / resolution[axis] as f64) as f32
        };
        let mut data = Vec::with_capacity(len);
        for k in 0..resolution[2] {
            let z = centre(2, k);
            for j in 0..resolution[1] {
                let y = centre(1, j);
                for i in 0..resolution[0] {
                    data.push(f(Vec3::new(centre(0, i), y, z)));
                }
            }
        }
        VoxelGrid::new(resolution, bounds, data)
    }

    /// The same grid with a majorant grid of resolution `resolution`.
    ///
    /// Each axis must be between 1 and the voxel resolution along that axis, otherwise
    /// [`ParamError::CountTooSmall`] or [`ParamError::CountTooLarge`]. `[1, 1, 1]` gives a single global majorant (the maximum
    /// sample) and control (the minimum); finer grids give tighter bounds, hence fewer null
    /// collisions, for more segments per ray. The default is 16 cells per axis, or the voxel
    /// resolution when smaller.
    pub fn with_majorant_resolution(self, resolution: [usize; 3]) -> Result<Self, ParamError> {
        for (m, n) in resolution.into_iter().zip(self.res) {
            crate::error::count("majorant_resolution", m as u64, 1, n as u64)?;
        }
        let extent = self.bounds.max() - self.bounds.min();
        // The samples as given, for the reductions, only while the cells are built.
        let data: Vec<f32> = self.samples().collect();
        let majorants = MajorantGrid::build(self.res, &data, resolution, extent);
        Ok(VoxelGrid {
            majorants,
            tuned: None,
            ..self
        })
    }

    /// The structure the estimators of `use_` walk: for a grid as read, the cost model's
    /// choice (the majorant grid's resolution, the factor `k` on its bounds, the coalescing
    /// tolerance; see [`MajorantChoice`]); after
    /// [`with_majorant_resolution`](Self::with_majorant_resolution), the majorant grid of
    /// [`majorants`](Medium::majorants) as it is (`k = 1`, no coalescing).
    ///
    /// The model (in `src/medium/voxel/cost_model.rs`): time per estimate
    /// `C_E + lookups + C_S segments` in lookups, with `C_E` and `C_S` measured once
    /// (`taskset -c 1 cargo run --release --example throughput -- --walk`); variance
    /// `T (1 - T)` for delta tracking, `T^2 (exp(integral mu^2 / rate) - 1)` for ratio
    /// tracking (and its residual form), evaluated on the box's mean chord with the
    /// samples' averages per candidate grid; for the control of the power series and ray
    /// marching, the variance of debiased ray marching's comb measured along 8 fixed rays.
    /// Delta tracking gets the cheapest resolution; the others the cheapest
    /// `(resolution, k)` within 10 % of the best modelled efficiency. Delta tracking, ratio
    /// tracking and the control coalesce cells along the ray where a boundary costs more
    /// than the null collisions (or comb points) a merge adds (`merge`, 0 for the others).
    ///
    /// ```
    /// use nulltrack::{Aabb, SegmentUse, VoxelGrid};
    /// let grid = VoxelGrid::from_fn([32, 32, 32], Aabb::unit(), |p| 1.0 + p.x).unwrap();
    /// let rate = grid.majorant_choice(SegmentUse::Rate);
    /// assert!(rate.k >= 1.0);
    /// let explicit = grid.with_majorant_resolution([4, 4, 4]).unwrap();
    /// let bound = explicit.majorant_choice(SegmentUse::Bound);
    /// assert_eq!((bound.resolution, bound.k, bound.merge), ([4, 4, 4], 1.0, 0.0));
    /// ```
    pub fn majorant_choice(&self, use_: SegmentUse) -> MajorantChoice {
        match self.tuned.as_ref().and_then(|t| t.get(use_)) {
            Some((_, c)) => c,
            None => MajorantChoice {
                resolution: self.majorants.res,
                k: 1.0,
                merge: 0.0,
            },
        }
    }

    /// The voxel resolution `[nx, ny, nz]`.
    pub fn resolution(&self) -> [usize; 3] {
        self.res
    }

    /// The majorant grid's resolution.
    pub fn majorant_resolution(&self) -> [usize; 3] {
        self.majorants.res
    }

    /// The box the grid spans.
    pub fn bounds(&self) -> Aabb {
        self.bounds
    }

    /// The largest sample, which bounds the density everywhere.
    pub fn max_density(&self) -> f32 {
        self.max_density
    }

    /// The samples as given to [`new`](Self::new), x fastest: the `(k * ny + j) * nx + i`-th
    /// is sample `(i, j, k)`.
    ///
    /// ```
    /// use nulltrack::{Aabb, VoxelGrid};
    /// let grid = VoxelGrid::new([2, 1, 2], Aabb::unit(), vec![0.0, 1.0, 2.0, 3.0]).unwrap();
    /// assert_eq!(grid.samples().collect::<Vec<_>>(), [0.0, 1.0, 2.0, 3.0]);
    /// ```
    pub fn samples(&self) -> impl ExactSizeIterator<Item = f32> + '_ {
        let [nx, ny, nz] = self.res;
        let p = &self.padded;
        (0..nx * ny * nz).map(move |n| p.data[p.offset(n % nx, n / nx % ny, n / (nx * ny))])
    }

    /// Sample `(i, j, k)`, which is also the density at that voxel's centre.
    ///
    /// # Panics
    ///
    /// When an index is not below the resolution along its axis.
    pub fn density_at_index(&self, i: usize, j: usize, k: usize) -> f32 {
        let [nx, ny, nz] = self.res;
        assert!(
            i < nx && j < ny && k < nz,
            "voxel index ({i}, {j}, {k}) out of range for resolution {:?}",
            self.res
        );
        self.padded.data[self.padded.offset(i, j, k)]
    }
}

impl fmt::Debug for VoxelGrid {
    /// The grid's shape, not its samples.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("VoxelGrid")
            .field("resolution", &self.res)
            .field("bounds", &self.bounds)
            .field("max_density", &self.max_density)
            .field("majorant_resolution", &self.majorants.res)
            .finish_non_exhaustive()
    }
}

impl Medium for VoxelGrid {
    type Majorants<'a> = VoxelMajorants<'a>;

    #[inline]
    fn density(&self, p: Vec3) -> f32 {
        // Also rejects NaN points.
        if !self.bounds.contains(p) {
            return 0.0;
        }
        let u = ((p - self.bounds.min()) * self.to_index - Vec3::splat(0.5))
            .max(Vec3::ZERO)
            .min(self.index_max);
        // `u >= 0`, so truncation is the floor.
        let (i, j, k) = (u.x as usize, u.y as usize, u.z as usize);
        let f = u - Vec3::new(i as f32, j as f32, k as f32);
        // The neighbours at fixed offsets in the padded samples (see `Padded`).
        let p = &self.padded;
        let (dx, dy, dz) = (1, p.row, p.slice);
        let base = p.offset(i, j, k);
        let d = &p.data;
        let lerp = |a: f32, b: f32, t: f32| a + (b - a) * t;
        let c00 = lerp(d[base], d[base + dx], f.x);
        let c10 = lerp(d[base + dy], d[base + dy + dx], f.x);
        let c01 = lerp(d[base + dz], d[base + dz + dx], f.x);
        let c11 = lerp(d[base + dz + dy], d[base + dz + dy + dx], f.x);
        lerp(lerp(c00, c10, f.y), lerp(c01, c11, f.y), f.z)
    }

    /// Bitwise the scalar `density`: the same clamped continuous index and the same seven
    /// lerps in the same order, with the eight samples fetched by hardware gathers on
    /// AVX-512 and AVX2 (lane by lane on the other instruction sets) from the padded copy
    /// of the samples, where every neighbour is at a fixed offset.
    #[inline(always)]
    fn density_lanes<S: Simd>(&self, p: &Vec3x16<S>, active: mask32x16<S>) -> f32x16<S> {
        let simd = p.x.simd;
        let padded = &self.padded;
        if !padded.gathers {
            return density_per_lane(p, active, |q| self.density(q));
        }
        let (min, max) = (self.bounds.min(), self.bounds.max());
        let zero = f32x16::splat(simd, 0.0);
        // Nested functions rather than closures: a closure is not always inlined, and SIMD
        // code in a function that is not inlined into the dispatched walk loses its target
        // features.
        /// The clamped continuous index along an axis, as `Vec3::max` and `Vec3::min` do
        /// it (`if u > 0 { u } else { 0 }`, which also maps NaN to 0). On x86 `max` and
        /// `min` are `maxps` and `minps`, which are exactly these selections; elsewhere
        /// they may differ for NaN (a point outside the box, whose density is 0 whatever
        /// its index) and signed zeros. The gathers clamp the offsets whatever the index.
        #[inline(always)]
        fn index<S: Simd>(x: f32x16<S>, lo: f32, scale: f32, top: f32) -> f32x16<S> {
            let u = (x - lo) * scale - 0.5;
            #[cfg(target_arch = "x86_64")]
            {
                u.max(0.0).min(top)
            }
            #[cfg(not(target_arch = "x86_64"))]
            {
                let u = u.simd_gt(0.0).select(u, f32x16::splat(x.simd, 0.0));
                u.simd_lt(top).select(u, f32x16::splat(x.simd, top))
            }
        }
        #[inline(always)]
        fn lerp<S: Simd>(a: f32x16<S>, b: f32x16<S>, t: f32x16<S>) -> f32x16<S> {
            a + (b - a) * t
        }
        let ux = index(p.x, min.x, self.to_index.x, self.index_max.x);
        let uy = index(p.y, min.y, self.to_index.y, self.index_max.y);
        let uz = index(p.z, min.z, self.to_index.z, self.index_max.z);
        let (i, j, k): (i32x16<S>, i32x16<S>, i32x16<S>) = (ux.to_int(), uy.to_int(), uz.to_int());
        let (fi, fj, fk) = (
            i.to_float::<f32x16<S>>(),
            j.to_float::<f32x16<S>>(),
            k.to_float::<f32x16<S>>(),
        );
        let (fx, fy, fz) = (ux - fi, uy - fj, uz - fk);
        // The first sample's offset, `i + j (nx + 1) + k (nx + 1) (ny + 1)`. Below 2^24 it
        // is computed in `f32` from the floors just converted for the fractions, where
        // every product and sum is an exact integer: two `mul_add`s and a conversion
        // instead of two 32-bit integer products, which take two micro-operations each.
        let [row, slice] = padded.strides;
        let base: i32x16<S> = if padded.data.len() <= 1 << 24 {
            fk.mul_add(slice as f32, fj.mul_add(row as f32, fi))
                .to_int()
        } else {
            // The padded grid has at most `i32::MAX` samples, so the strides fit.
            i + j * row as i32 + k * slice as i32
        };
        let [(a00, b00), (a10, b10), (a01, b01), (a11, b11)] = gather_pairs(
            &padded.data,
            base.bitcast(),
            [0, padded.row, padded.slice, padded.row + padded.slice],
        );
        let c00 = lerp(a00, b00, fx);
        let c10 = lerp(a10, b10, fx);
        let c01 = lerp(a01, b01, fx);
        let c11 = lerp(a11, b11, fx);
        let v = lerp(lerp(c00, c10, fy), lerp(c01, c11, fy), fz);
        contains_lanes(min, max, p).select(v, zero)
    }

    #[inline]
    fn majorants(&self, ray: &Ray, t_max: f32) -> Self::Majorants<'_> {
        VoxelMajorants::new(self, ray, t_max)
    }

    /// The structure the cost model chose for `use_` ([`majorant_choice`](Self::majorant_choice)).
    #[inline]
    fn majorants_for(&self, ray: &Ray, t_max: f32, use_: SegmentUse) -> Self::Majorants<'_> {
        match self.tuned.as_ref().and_then(|t| t.get(use_)) {
            Some((grid, c)) => VoxelMajorants::with(
                self,
                grid,
                ray,
                t_max,
                c.k,
                c.merge,
                use_ == SegmentUse::Residual,
            ),
            None => VoxelMajorants::new(self, ray, t_max),
        }
    }
}

/// The largest `f32` at most `n - 1`, the upper clamp of the continuous index along an axis
/// of `n` samples: `(n - 1) as f32` rounds up above 2^24, and an index of `n` would read
/// past the axis (the next row's first sample, or past the end of the samples).
fn last_index(n: usize) -> f32 {
    let top = (n - 1) as f32;
    if top as usize > n - 1 {
        top.next_down()
    } else {
        top
    }
}

impl MajorantGrid {
    /// The majorant grid of resolution `res` of the voxels `data` of resolution `voxel_res`
    /// over a box of extent `extent`.
    ///
    /// A cell's bounds are the maximum and minimum over a box of voxels, so they separate
    /// into three one-dimensional reductions, one axis after the other.
    fn build(voxel_res: [usize; 3], data: &[f32], res: [usize; 3], extent: Vec3) -> MajorantGrid {
        let ranges = [0, 1, 2].map(|axis| support_ranges(voxel_res[axis], res[axis]));
        let reduce = |op: fn(f32, f32) -> f32| {
            let mut values = reduce_axis(data, voxel_res, 0, &ranges[0], op);
            let mut dims = [res[0], voxel_res[1], voxel_res[2]];
            for axis in 1..3 {
                values = reduce_axis(&values, dims, axis, &ranges[axis], op);
                dims[axis] = res[axis];
            }
            values
        };
        let min = reduce(f32::min);
        let max = reduce(f32::max)
            .into_iter()
            .zip(&min)
            .map(|(hi, &lo)| {
                if hi > lo {
                    (hi * ROUND_UP).min(f32::MAX)
                } else {
                    hi
                }
            })
            .collect();
        let res_f = Vec3::new(res[0] as f32, res[1] as f32, res[2] as f32);
        MajorantGrid {
            res,
            max,
            min,
            cell_size: extent / res_f,
            inv_cell_size: res_f / extent,
        }
    }
}

/// For each of the `m` majorant cells along an axis of `n` voxels, the inclusive range of
/// voxels whose samples can influence the density somewhere in the cell.
///
/// Majorant cell `c` spans the continuous voxel index `u` in
/// `[c * n / m - 0.5, (c + 1) * n / m - 0.5]` (widened by [`FOOTPRINT_PAD`]); a point at
/// index `u` blends samples `floor(u)` and `floor(u) + 1`, after clamping `u` to `[0, n - 1]`.
/// Clamping commutes with the floor, so clamping the range's ends to `[0, n - 1]` accounts
/// for it.
fn support_ranges(n: usize, m: usize) -> Vec<(usize, usize)> {
    let last = (n - 1) as f64;
    let scale = n as f64 / m as f64;
    (0..m)
        .map(|c| {
            let lo = c as f64 * scale - 0.5 - FOOTPRINT_PAD;
            let hi = (c + 1) as f64 * scale - 0.5 + FOOTPRINT_PAD;
            let lo = lo.floor().clamp(0.0, last) as usize;
            let hi = (hi.floor() + 1.0).clamp(0.0, last) as usize;
            (lo, hi)
        })
        .collect()
}

/// Reduce `src` (dimensions `dims`, x fastest) with `op` along `axis`, over each of the
/// voxel ranges in `ranges`: the result has `ranges.len()` entries along `axis`.
fn reduce_axis(
    src: &[f32],
    dims: [usize; 3],
    axis: usize,
    ranges: &[(usize, usize)],
    op: fn(f32, f32) -> f32,
) -> Vec<f32> {
    let stride = [1, dims[0], dims[0] * dims[1]];
    let mut out_dims = dims;
    out_dims[axis] = ranges.len();
    let mut out = Vec::with_capacity(out_dims.iter().product());
    for z in 0..out_dims[2] {
        for y in 0..out_dims[1] {
            for x in 0..out_dims[0] {
                let mut at = [x, y, z];
                let (lo, hi) = ranges[at[axis]];
                at[axis] = lo;
                let first = at[0] + at[1] * stride[1] + at[2] * stride[2];
                let value = (1..=hi - lo)
                    .map(|s| src[first + s * stride[axis]])
                    .fold(src[first], op);
                out.push(value);
            }
        }
    }
    out
}

/// The number of voxels of a grid of resolution `res`, checked: every axis in
/// `1..=i32::MAX`, and the samples' byte size representable.
fn voxel_count(res: [usize; 3]) -> Result<usize, ParamError> {
    for (axis, n) in ["x", "y", "z"].into_iter().zip(res) {
        if n == 0 || n > i32::MAX as usize {
            return Err(ParamError::InvalidGrid(format!(
                "resolution along {axis} is {n}, must be between 1 and {}",
                i32::MAX
            )));
        }
    }
    res[0]
        .checked_mul(res[1])
        .and_then(|n| n.checked_mul(res[2]))
        .filter(|n| {
            n.checked_mul(size_of::<f32>())
                .is_some_and(|bytes| bytes <= isize::MAX as usize)
        })
        .ok_or_else(|| ParamError::InvalidGrid(format!("resolution {res:?} has too many voxels")))
}
