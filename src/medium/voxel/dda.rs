//! The walk of a ray through the majorant grid: a 3D DDA (Amanatides and Woo 1987), as in
//! pbrt-v4's `DDAMajorantIterator`.

use super::{MajorantGrid, VoxelGrid};
use crate::Ray;
use crate::medium::MajorantSegment;
use glam::Vec3;
use std::fmt;
use std::iter::FusedIterator;

/// The majorant segments of a [`VoxelGrid`] along a ray: one per majorant cell the ray
/// crosses, in increasing `t`, contiguous, over the ray's passage through the grid's box
/// clipped to `[0, t_max]`.
///
/// Each segment carries its cell's maximum as `majorant`, its minimum as `control`, and
/// their difference as `residual`. Cells the ray only grazes (segments of zero length) are
/// skipped. The walk allocates nothing and ends after at most `nx + ny + nz` segments of a
/// majorant grid of resolution `(nx, ny, nz)`.
///
/// A grid as read ([`VoxelGrid::majorants_for`](crate::Medium::majorants_for)) may walk
/// another of its majorant grids, scale the bounds by a factor `k >= 1` (ratio tracking's
/// rate), and coalesce consecutive cells into one segment: the next cell joins the current
/// segment while the majorant optical depth the merge adds (the merged maximum over the
/// whole segment, less the cells' own, at the rate: the bound times `k`) is at most `merge`
/// per boundary removed, `merge` being what a segment costs in lookups. A merged segment's majorant is the maximum of its
/// cells' and its control their minimum, so it bounds the density wherever they do.
#[derive(Clone)]
pub struct VoxelMajorants<'a> {
    grid: &'a MajorantGrid,
    /// The current cell.
    cell: [usize; 3],
    /// Whether the ray moves towards increasing cell indices on each axis.
    forward: [bool; 3],
    /// Where the ray leaves the current cell through its face across each axis; infinite
    /// along axes the ray does not move along, and once the current cell is the last one
    /// the ray can reach along that axis.
    next_crossing: [f32; 3],
    origin: Vec3,
    /// `1 / dir`, or 0 along axes the ray does not move along.
    inv_dir: Vec3,
    grid_min: Vec3,
    /// The start of the next segment.
    t: f32,
    /// The end of the last segment.
    t_end: f32,
    /// A bound on the steps left: the walk ends by construction before it runs out, and it
    /// makes termination independent of the arithmetic.
    steps_left: usize,
    done: bool,
    /// The factor on the bounds (1 for [`majorants`](crate::Medium::majorants)).
    k: f32,
    /// The optical depth of the rate a merge may add per boundary it removes (0: no merge).
    merge: f32,
    /// Whether the merge cost is counted in the residual's depth (residual ratio tracking's
    /// rate) rather than the majorant's.
    residual_rate: bool,
    /// A cell read ahead by a merge that did not take it: `(t_min, t_max, cell index)`.
    pending: Option<(f32, f32, usize)>,
}

impl<'a> VoxelMajorants<'a> {
    /// The walk of `ray` over `[0, t_max]` through `grid`; empty when the ray misses the box
    /// or `t_max` is NaN or negative.
    pub(super) fn new(grid: &'a VoxelGrid, ray: &Ray, t_max: f32) -> VoxelMajorants<'a> {
        Self::with(grid, &grid.majorants, ray, t_max, 1.0, 0.0, false)
    }

    /// The walk of `ray` over `[0, t_max]` through `majorants` (one of `grid`'s), bounds
    /// scaled by `k`, cells coalesced at `merge` ([`VoxelMajorants`]).
    pub(super) fn with(
        grid: &VoxelGrid,
        majorants: &'a MajorantGrid,
        ray: &Ray,
        t_max: f32,
        k: f32,
        merge: f32,
        residual_rate: bool,
    ) -> VoxelMajorants<'a> {
        let mut walk = VoxelMajorants {
            k,
            merge,
            residual_rate,
            pending: None,
            grid: majorants,
            cell: [0; 3],
            forward: [true; 3],
            next_crossing: [f32::INFINITY; 3],
            origin: ray.origin(),
            inv_dir: Vec3::ZERO,
            grid_min: grid.bounds.min(),
            t: 0.0,
            t_end: 0.0,
            steps_left: 0,
            done: true,
        };
        // `Aabb::clip` would read a NaN `t_max` as infinite.
        if t_max.is_nan() || t_max < 0.0 {
            return walk;
        }
        let Some((t0, t1)) = grid.bounds.clip(ray, t_max) else {
            return walk;
        };
        let dir = ray.dir();
        let entry = (ray.at(t0) - walk.grid_min) * majorants.inv_cell_size;
        for axis in 0..3 {
            let last = majorants.res[axis] - 1;
            // The entry point can round to just outside the box: clamp.
            walk.cell[axis] = (entry[axis].floor().max(0.0) as usize).min(last);
            walk.forward[axis] = dir[axis] > 0.0;
            let inv = 1.0 / dir[axis];
            // A direction component so small that its inverse overflows moves the ray by
            // less than an ulp across the box: the ray is parallel to that axis.
            walk.inv_dir[axis] = if inv.is_finite() { inv } else { 0.0 };
        }
        walk.t = t0;
        walk.t_end = t1;
        walk.done = false;
        walk.steps_left = majorants.res.iter().sum::<usize>() + 3;
        for axis in 0..3 {
            walk.next_crossing[axis] = walk.crossing(axis);
        }
        walk
    }

    /// Where the ray leaves the current cell across `axis`, never before `self.t`.
    #[inline(always)]
    fn crossing(&self, axis: usize) -> f32 {
        let c = self.cell[axis];
        let face = match (self.forward[axis], self.inv_dir[axis] == 0.0) {
            (_, true) => return f32::INFINITY,
            (true, false) if c + 1 == self.grid.res[axis] => return f32::INFINITY,
            (false, false) if c == 0 => return f32::INFINITY,
            (true, false) => c + 1,
            (false, false) => c,
        };
        // From the face's position rather than by accumulating cell widths in `t`, so that
        // rounding does not drift along long walks.
        let plane = self.grid_min[axis] + face as f32 * self.grid.cell_size[axis];
        ((plane - self.origin[axis]) * self.inv_dir[axis]).max(self.t)
    }
}

impl VoxelMajorants<'_> {
    /// The next cell the ray crosses over a non-empty length: `(t_min, t_max, index)`.
    #[inline(always)]
    fn cell(&mut self) -> Option<(f32, f32, usize)> {
        while !self.done {
            let [x, y, z] = self.next_crossing;
            let axis = if x <= y && x <= z {
                0
            } else if y <= z {
                1
            } else {
                2
            };
            let [nx, ny, _] = self.grid.res;
            let index = (self.cell[2] * ny + self.cell[1]) * nx + self.cell[0];
            let start = self.t;
            let end = if self.next_crossing[axis] >= self.t_end || self.steps_left == 0 {
                self.done = true;
                self.t_end
            } else {
                let end = self.next_crossing[axis];
                self.t = end;
                self.steps_left -= 1;
                // `crossing` is infinite at the last cell along the direction of travel, so
                // the cell index stays in range.
                if self.forward[axis] {
                    self.cell[axis] += 1;
                } else {
                    self.cell[axis] -= 1;
                }
                self.next_crossing[axis] = self.crossing(axis);
                end
            };
            if end > start {
                return Some((start, end, index));
            }
        }
        None
    }

    /// The collision rate of a (merged) cell of bounds `hi` and `lo`: what a walk at the
    /// segment's rate pays in lookups per unit length.
    #[inline(always)]
    fn rate(&self, hi: f32, lo: f32) -> f32 {
        self.k * if self.residual_rate { hi - lo } else { hi }
    }
}

impl Iterator for VoxelMajorants<'_> {
    type Item = MajorantSegment;

    #[inline]
    fn next(&mut self) -> Option<MajorantSegment> {
        let (t_min, mut t_max, i) = match self.pending.take() {
            Some(cell) => cell,
            None => self.cell()?,
        };
        let (mut hi, mut lo) = (self.grid.max[i], self.grid.min[i]);
        if self.merge > 0.0 {
            // The depth of the cells' own rates so far, and the boundaries removed.
            let mut own = self.rate(hi, lo) * (t_max - t_min);
            let mut removed = 0.0f32;
            while let Some((s0, s1, j)) = self.cell() {
                let (h, l) = (hi.max(self.grid.max[j]), lo.min(self.grid.min[j]));
                let with = own + self.rate(self.grid.max[j], self.grid.min[j]) * (s1 - s0);
                let extra = self.rate(h, l) * (s1 - t_min) - with;
                // `!(extra > ...)` would take NaN; a NaN extra (an infinite segment) never
                // merges.
                if extra <= self.merge * (removed + 1.0) {
                    (hi, lo, own, t_max) = (h, l, with, s1);
                    removed += 1.0;
                } else {
                    self.pending = Some((s0, s1, j));
                    break;
                }
            }
        }
        let majorant = hi * self.k;
        Some(MajorantSegment {
            t_min,
            t_max,
            majorant,
            control: lo,
            residual: if self.k == 1.0 {
                majorant - lo
            } else {
                (hi - lo) * self.k
            },
        })
    }

    fn size_hint(&self) -> (usize, Option<usize>) {
        let pending = usize::from(self.pending.is_some());
        if self.done {
            (pending, Some(pending))
        } else {
            (pending, Some(self.steps_left + 1 + pending))
        }
    }
}

impl FusedIterator for VoxelMajorants<'_> {}

impl fmt::Debug for VoxelMajorants<'_> {
    /// The walk's state, not the grid's samples.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("VoxelMajorants")
            .field("cell", &self.cell)
            .field("t", &self.t)
            .field("t_end", &self.t_end)
            .field("done", &self.done)
            .field("k", &self.k)
            .field("merge", &self.merge)
            .finish_non_exhaustive()
    }
}
