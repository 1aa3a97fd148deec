//! Value stability: what fixed seeds give, bit for bit.
//!
//! Every estimator's `Default` (the list of [`AnyEstimator::all`]), on three media (a homogeneous slab, the procedural
//! `a + b sin^2(c x)`, and a voxel grid with a coarser majorant grid), through every entry
//! point: scalar [`TransmittanceEstimator::estimate`] on a `Pcg64`,
//! [`TransmittanceEstimator::estimate_curve`], `batch::estimate_batch` (SIMD lanes at the
//! CPU's best level), the same lanes at `Level::baseline()` (SSE2 on x86-64; fearless_simd's
//! scalar `Level::fallback` needs a feature this crate does not enable), the batch API's
//! scalar engine, and `batch::estimate_stats` at the best level. Each line of [`PINNED`]
//! holds the exact `f32` bit patterns of the values and the lookup counts (for the stats:
//! the `f64` bits of the mean and of the mean lookups).
//!
//! Like rand_distr's `tests/value_stability.rs`, this is the guard of refactors: a change
//! that moves a walk's arithmetic (the order of a sum, an `exp` for a product, a lookup
//! more or less) changes a line here. Such a change must be intended, and its commit must
//! say why the values moved.
//!
//! The values belong to x86-64 Linux: the scalar walks call the platform's `f32::ln`,
//! `exp` and `sin`, and the lane walks the crate's own vector math with fused multiply-adds
//! on AVX2 and AVX-512 (which agree bit for bit). On a CPU without AVX2 the best level runs
//! the SSE2 walk, so the best-level lines are compared with the SSE2 lines. Elsewhere the
//! test says it has nothing to compare and passes.
//!
//! To regenerate (only for an intended change): run
//! `cargo test --release --test value_stability`; on a mismatch the failure prints the
//! lines that differ and then the whole table as it is now, ready to paste over [`PINNED`].
//! The table was generated from main at 137d217, known-good, and holds unchanged at 7aed4ca;
//! the power-series-cmf lines on sin2 and the voxel grid were regenerated when the CMF took
//! the authors' sure terms `0..=Q+1` (branch parity, 60dc57c), which changes its walks
//! wherever the control is above the density.

use fearless_simd::Level;
use nulltrack::batch::{self, Engine};
use nulltrack::{
    Aabb, AnyEstimator, Estimate, Homogeneous, Medium, Procedural, Ray, TransmittanceEstimator,
    Vec3, VoxelGrid,
};
use rand::SeedableRng;
use rand_pcg::Pcg64;
use std::fmt::Write;

/// Scalar estimates per case.
const SCALAR: usize = 4;
/// Rays per batch: a full group of 16 lanes and a partial one.
const RAYS: usize = 19;
/// Samples of the stats call: two lane groups and a partial one.
const STATS: u64 = 40;

fn homogeneous() -> Homogeneous {
    Homogeneous::new(0.6).unwrap()
}

fn sin2() -> Procedural<nulltrack::medium::Sin2> {
    Procedural::sin2(0.4, 2.1, 4.0, 2.6).unwrap()
}

/// An 8^3 grid over the unit box with a 4^3 majorant grid; its samples are polynomials (no
/// libm call), so they are the same everywhere.
fn voxel() -> VoxelGrid {
    VoxelGrid::from_fn([8, 8, 8], Aabb::unit(), |p| {
        0.2 + 12.0 * p.x * (1.0 - p.x) * (p.y + p.z * p.z)
    })
    .unwrap()
    .with_majorant_resolution([4, 4, 4])
    .unwrap()
}

/// The one ray of the scalar, curve and stats cases, and its length.
fn main_ray(medium: &str) -> (Ray, f32) {
    match medium {
        "voxel" => (
            Ray::new(Vec3::new(-0.1, 0.3, 0.6), Vec3::new(1.0, 0.2, 0.1)).unwrap(),
            1.2,
        ),
        _ => (Ray::new(Vec3::ZERO, Vec3::X).unwrap(), 1.5),
    }
}

/// Ray `i` of a batch, and its length: origins and directions that differ per ray.
fn batch_ray(medium: &str, i: usize) -> (Ray, f32) {
    let s = i as f32 / RAYS as f32;
    match medium {
        "voxel" => (
            Ray::new(
                Vec3::new(-0.05, 0.1 + 0.8 * s, 0.9 - 0.7 * s),
                Vec3::new(1.0, 0.1 - 0.2 * s, 0.05),
            )
            .unwrap(),
            0.4 + 0.9 * s,
        ),
        _ => (
            Ray::new(Vec3::new(0.3 * s, 0.0, 0.0), Vec3::new(1.0, s, 0.5)).unwrap(),
            0.2 + 2.0 * s,
        ),
    }
}

fn pairs(estimates: &[Estimate]) -> String {
    let mut s = String::new();
    for e in estimates {
        write!(s, " {:08x}:{}", e.value.to_bits(), e.lookups).unwrap();
    }
    s
}

/// The table's lines for one estimator on one medium.
fn lines<E: TransmittanceEstimator, M: Medium>(
    name: &str,
    e: &E,
    mname: &str,
    m: &M,
    best_is_sse2: bool,
) -> Vec<String> {
    let key = |path: &str| format!("{name} {mname} {path}");
    let (ray, t_max) = main_ray(mname);
    let mut rng = Pcg64::seed_from_u64(7);
    let scalar: Vec<Estimate> = (0..SCALAR)
        .map(|_| e.estimate(m, &ray, t_max, &mut rng))
        .collect();

    let distances = [0.0, 0.3 * t_max, 0.7 * t_max, t_max];
    let mut out = [0.0f32; 4];
    let mut rng = Pcg64::seed_from_u64(11);
    let c = e.estimate_curve(m, &ray, t_max, &distances, &mut out, &mut rng);
    let mut curve = pairs(&[c]);
    for v in out {
        write!(curve, " {:08x}", v.to_bits()).unwrap();
    }

    let (rays, ts): (Vec<Ray>, Vec<f32>) = (0..RAYS).map(|i| batch_ray(mname, i)).unzip();
    let with = |engine| batch::estimate_batch_with(engine, e, m, &rays, &ts, 5).unwrap();
    let best = batch::estimate_batch(e, m, &rays, &ts, 5).unwrap();
    let sse2 = with(Engine::Lanes(Level::baseline()));
    let scalar_engine = with(Engine::Scalar);
    let stats = batch::estimate_stats(e, m, &ray, t_max, STATS, 9).unwrap();

    let best_key = if best_is_sse2 {
        "lanes-sse2"
    } else {
        "lanes-best"
    };
    vec![
        format!("{}{}", key("scalar"), pairs(&scalar)),
        format!("{}{}", key("curve"), curve),
        format!("{}{}", key(best_key), pairs(&best)),
        format!("{}{}", key("lanes-sse2"), pairs(&sse2)),
        format!("{}{}", key("batch-scalar"), pairs(&scalar_engine)),
        format!(
            "{} {:016x} {:016x}",
            key(if best_is_sse2 {
                "stats-sse2"
            } else {
                "stats-best"
            }),
            stats.mean.to_bits(),
            stats.mean_lookups.to_bits()
        ),
    ]
}

fn lines_on_every_medium<E: TransmittanceEstimator>(
    name: &str,
    e: &E,
    best_is_sse2: bool,
) -> Vec<String> {
    let mut v = lines(name, e, "homogeneous", &homogeneous(), best_is_sse2);
    v.extend(lines(name, e, "sin2", &sin2(), best_is_sse2));
    v.extend(lines(name, e, "voxel", &voxel(), best_is_sse2));
    v
}

/// The whole table as it is now: every estimator of [`AnyEstimator::all`], by its name. The
/// enum dispatches to the concrete estimator's own code, so these are the concrete
/// estimators' values.
fn current(best_is_sse2: bool) -> Vec<String> {
    AnyEstimator::all()
        .iter()
        .flat_map(|e| lines_on_every_medium(e.name(), e, best_is_sse2))
        .collect()
}

#[test]
fn fixed_seeds_give_the_pinned_values() {
    if !cfg!(all(target_arch = "x86_64", target_os = "linux")) {
        eprintln!("the pinned values are those of x86-64 Linux: nothing to compare here");
        return;
    }
    // AVX2 and AVX-512 compute the same walks; without AVX2 the best level is the SSE2 walk,
    // whose lines stand in for the best level's.
    let best_is_sse2 = Level::new().as_avx2().is_none();
    let now = current(best_is_sse2);
    let pinned: Vec<String> = PINNED
        .lines()
        .map(str::trim)
        .filter(|l| !l.is_empty())
        .map(|l| {
            if best_is_sse2 {
                l.replace(" lanes-best", " lanes-sse2")
                    .replace(" stats-best", " stats-sse2")
            } else {
                l.to_string()
            }
        })
        .collect();
    if now != pinned {
        let mut msg = String::from("values moved:\n");
        for (i, line) in now.iter().enumerate() {
            match pinned.get(i) {
                Some(p) if p == line => {}
                Some(p) => writeln!(msg, "  pinned {p}\n  now    {line}").unwrap(),
                None => writeln!(msg, "  new    {line}").unwrap(),
            }
        }
        for p in pinned.iter().skip(now.len()) {
            writeln!(msg, "  gone   {p}").unwrap();
        }
        writeln!(
            msg,
            "\nthe table now (paste over PINNED only for an intended change):"
        )
        .unwrap();
        for line in current(false) {
            writeln!(msg, "{line}").unwrap();
        }
        panic!("{msg}");
    }
}

/// One line per estimator, medium and entry point: the key, then `value-bits:lookups` per
/// estimate (for `curve`, the returned estimate then the curve's values at 0, 0.3, 0.7 and
/// 1 times `t_max`; for `stats`, the `f64` bits of the mean and of the mean lookups).
#[rustfmt::skip]
const PINNED: &str = "
delta homogeneous scalar 3f800000:0 00000000:1 00000000:1 3f800000:0
delta homogeneous curve 3f800000:0 3f800000 3f800000 3f800000 3f800000
delta homogeneous lanes-best 3f800000:0 3f800000:0 00000000:1 00000000:1 00000000:1 00000000:1 00000000:1 00000000:1 00000000:1 3f800000:0 00000000:1 00000000:1 3f800000:0 3f800000:0 00000000:1 00000000:1 3f800000:0 00000000:1 00000000:1
delta homogeneous lanes-sse2 3f800000:0 3f800000:0 00000000:1 00000000:1 00000000:1 00000000:1 00000000:1 00000000:1 00000000:1 3f800000:0 00000000:1 00000000:1 3f800000:0 3f800000:0 00000000:1 00000000:1 3f800000:0 00000000:1 00000000:1
delta homogeneous batch-scalar 3f800000:0 3f800000:0 00000000:1 00000000:1 00000000:1 00000000:1 00000000:1 00000000:1 00000000:1 3f800000:0 00000000:1 00000000:1 3f800000:0 3f800000:0 00000000:1 00000000:1 3f800000:0 00000000:1 00000000:1
delta homogeneous stats-best 3fd8000000000000 3fe4000000000000
delta sin2 scalar 00000000:1 00000000:1 00000000:2 00000000:5
delta sin2 curve 00000000:1 3f800000 3f800000 00000000 00000000
delta sin2 lanes-best 3f800000:0 3f800000:0 3f800000:1 00000000:1 00000000:2 00000000:1 00000000:1 00000000:3 00000000:1 00000000:1 00000000:1 00000000:2 00000000:1 00000000:2 00000000:1 00000000:1 00000000:2 00000000:1 00000000:2
delta sin2 lanes-sse2 3f800000:0 3f800000:0 3f800000:1 00000000:1 00000000:2 00000000:1 00000000:1 00000000:3 00000000:1 00000000:1 00000000:1 00000000:2 00000000:1 00000000:2 00000000:1 00000000:1 00000000:2 00000000:1 00000000:2
delta sin2 batch-scalar 3f800000:0 3f800000:0 3f800000:1 00000000:1 00000000:2 00000000:1 00000000:1 00000000:3 00000000:1 00000000:1 00000000:1 00000000:2 00000000:1 00000000:2 00000000:1 00000000:1 00000000:2 00000000:1 00000000:2
delta sin2 stats-best 3fc3333333333333 3ffecccccccccccd
delta voxel scalar 00000000:1 00000000:1 00000000:1 00000000:1
delta voxel curve 00000000:3 3f800000 3f800000 00000000 00000000
delta voxel lanes-best 3f800000:0 00000000:1 00000000:2 00000000:1 00000000:4 00000000:2 00000000:2 00000000:3 00000000:2 3f800000:1 00000000:2 3f800000:2 00000000:1 3f800000:2 00000000:5 00000000:1 00000000:1 00000000:1 00000000:2
delta voxel lanes-sse2 3f800000:0 00000000:1 00000000:2 00000000:1 00000000:4 00000000:2 00000000:2 00000000:3 00000000:2 3f800000:1 00000000:2 3f800000:2 00000000:1 3f800000:2 00000000:5 00000000:1 00000000:1 00000000:1 00000000:2
delta voxel batch-scalar 3f800000:0 00000000:1 00000000:2 00000000:1 00000000:4 00000000:2 00000000:2 00000000:3 00000000:2 3f800000:1 00000000:2 3f800000:2 00000000:1 3f800000:2 00000000:5 00000000:1 00000000:1 00000000:1 00000000:2
delta voxel stats-best 3fd4cccccccccccd 3ffecccccccccccd
ratio homogeneous scalar 3f800000:0 00000000:1 00000000:1 00000000:1
ratio homogeneous curve 3f800000:0 3f800000 3f800000 3f800000 3f800000
ratio homogeneous lanes-best 3f800000:0 3f800000:0 00000000:1 00000000:1 00000000:1 00000000:1 00000000:1 00000000:1 00000000:1 3f800000:0 00000000:1 00000000:1 3f800000:0 3f800000:0 00000000:1 00000000:1 3f800000:0 00000000:1 00000000:1
ratio homogeneous lanes-sse2 3f800000:0 3f800000:0 00000000:1 00000000:1 00000000:1 00000000:1 00000000:1 00000000:1 00000000:1 3f800000:0 00000000:1 00000000:1 3f800000:0 3f800000:0 00000000:1 00000000:1 3f800000:0 00000000:1 00000000:1
ratio homogeneous batch-scalar 3f800000:0 3f800000:0 00000000:1 00000000:1 00000000:1 00000000:1 00000000:1 00000000:1 00000000:1 3f800000:0 00000000:1 00000000:1 3f800000:0 3f800000:0 00000000:1 00000000:1 3f800000:0 00000000:1 00000000:1
ratio homogeneous stats-best 3fd8000000000000 3fe4000000000000
ratio sin2 scalar 3da00b9a:5 37718c1d:7 3ecb7883:2 3b8690e1:6
ratio sin2 curve 3e13e7d0:2 3f800000 3f800000 3e13e7d0 3e13e7d0
ratio sin2 lanes-best 3f800000:0 3f800000:0 3f4f8d06:1 3e025187:3 3bb73834:3 3b483b3e:4 3d13323a:2 3cfb9b1b:3 3c3e7158:4 3da1d3ab:2 369ed06e:8 3a4257a6:4 3e99cc73:3 3e1edf40:2 3b166e20:4 37542b72:7 3a885c80:4 37248382:7 3d980946:3
ratio sin2 lanes-sse2 3f800000:0 3f800000:0 3f4f8d06:1 3e025187:3 3bb73817:3 3b483b3e:4 3d13323a:2 3cfb9b1b:3 3c3e7158:4 3da1d399:2 369ed06e:8 3a4257a6:4 3e99cc73:3 3e1edf40:2 3b166e20:4 37542b72:7 3a885c80:4 3724839b:7 3d980946:3
ratio sin2 batch-scalar 3f800000:0 3f800000:0 3f4f8d06:1 3e025187:3 3bb73834:3 3b483b3e:4 3d13323a:2 3cfb9b1b:3 3c3e7155:4 3da1d399:2 369ed05f:8 3a4257b9:4 3e99cc73:3 3e1edf41:2 3b166e0d:4 37542b7d:7 3a885c80:4 37248394:7 3d980946:3
ratio sin2 stats-best 3fc08e4b2d115ccd 401019999999999a
ratio voxel scalar 3ae47ac7:7 3ee24627:3 3b6c29f8:6 3f4a5804:1
ratio voxel curve 3de2922b:3 3f800000 3f800000 3e14929e 3de2922b
ratio voxel lanes-best 3f800000:0 3eb848f0:1 3f3fef0a:1 3dcec451:4 3d880c67:4 3db38eba:3 3f154048:1 3d0f9ef9:4 3e6db6b5:2 3db3fa91:2 3c80e8a3:8 3ed50ca4:1 3e5aec0c:2 3f2edd7e:1 3e4f0a32:2 3c95ade2:4 3db9d60b:2 3c97e682:6 3e7ebe74:2
ratio voxel lanes-sse2 3f800000:0 3eb848f0:1 3f3fef0a:1 3dcec451:4 3d880c67:4 3db38eba:3 3f154048:1 3d0f9ef9:4 3e6db6b5:2 3db3fa91:2 3c80e8a3:8 3ed50ca4:1 3e5aec0c:2 3f2edd7e:1 3e4f0a32:2 3c95ade2:4 3db9d60b:2 3c97e682:6 3e7ebe74:2
ratio voxel batch-scalar 3f800000:0 3eb848f0:1 3f3fef0a:1 3dcec451:4 3d880c67:4 3db38eba:3 3f154048:1 3d0f9ef9:4 3e6db6b5:2 3db3fa91:2 3c80e8a3:8 3ed50ca4:1 3e5aec0f:2 3f2edd7e:1 3e4f0a32:2 3c95ade2:4 3db9d60b:2 3c97e682:6 3e7ebe71:2
ratio voxel stats-best 3fc9794f4d793333 400c99999999999a
ratio-delta homogeneous scalar 3f800000:0 00000000:1 00000000:1 3f800000:0
ratio-delta homogeneous curve 3f800000:0 3f800000 3f800000 3f800000 3f800000
ratio-delta homogeneous lanes-best 3f800000:0 3f800000:0 00000000:1 00000000:1 00000000:1 00000000:1 00000000:1 00000000:1 00000000:1 3f800000:0 00000000:1 00000000:1 3f800000:0 3f800000:0 00000000:1 00000000:1 3f800000:0 00000000:1 00000000:1
ratio-delta homogeneous lanes-sse2 3f800000:0 3f800000:0 00000000:1 00000000:1 00000000:1 00000000:1 00000000:1 00000000:1 00000000:1 3f800000:0 00000000:1 00000000:1 3f800000:0 3f800000:0 00000000:1 00000000:1 3f800000:0 00000000:1 00000000:1
ratio-delta homogeneous batch-scalar 3f800000:0 3f800000:0 00000000:1 00000000:1 00000000:1 00000000:1 00000000:1 00000000:1 00000000:1 3f800000:0 00000000:1 00000000:1 3f800000:0 3f800000:0 00000000:1 00000000:1 3f800000:0 00000000:1 00000000:1
ratio-delta homogeneous stats-best 3fd8000000000000 3fe4000000000000
ratio-delta sin2 scalar 00000000:5 00000000:5 00000000:3 3e11b3c0:3
ratio-delta sin2 curve 3e99ecfc:2 3f800000 3f800000 3ec5c244 3e99ecfc
ratio-delta sin2 lanes-best 3f800000:0 3f800000:0 3f4f8d06:1 3e8541c6:3 00000000:4 3d8618d9:2 3e203dd4:2 00000000:4 3da9c87e:3 3dd88018:1 00000000:4 3e3eb761:2 3dd8c1a1:3 3cd40a26:2 3e4e35af:2 00000000:2 3d73e188:3 00000000:3 3cbfd38f:4
ratio-delta sin2 lanes-sse2 3f800000:0 3f800000:0 3f4f8d06:1 3e8541c6:3 00000000:4 3d8618d9:2 3e203dd4:2 00000000:4 3da9c87e:3 3dd88000:1 00000000:4 3e3eb761:2 3dd8c1a1:3 3cd40a56:2 3e4e35af:2 00000000:2 3d73e188:3 00000000:3 3cbfd38f:4
ratio-delta sin2 batch-scalar 3f800000:0 3f800000:0 3f4f8d06:1 3e8541c6:3 00000000:4 3d8618d9:2 3e203dd4:2 00000000:4 3da9c878:3 3dd88000:1 00000000:4 3e3eb761:2 3dd8c1a1:3 3cd40a28:2 3e4e35b0:2 00000000:2 3d73e16a:3 00000000:3 3cbfd38f:4
ratio-delta sin2 stats-best 3fb5c8db1919999a 400b666666666666
ratio-delta voxel scalar 3d707b8d:5 3da3056d:2 3d8fa958:4 00000000:5
ratio-delta voxel curve 3d4507e9:5 3f800000 3f800000 3d4507e9 3d4507e9
ratio-delta voxel lanes-best 3f800000:0 3d9c76b1:2 3e6822d5:2 3d7ba104:5 3d6c59dd:5 3da5d01b:3 00000000:4 3d888648:4 3e8e0e2a:2 3e996be4:1 3db711f9:5 3e545d61:2 3d905b64:4 3ef2d9b3:2 00000000:5 3ce48576:4 3e9ac4a2:1 3d6f7282:4 3e49c3d7:2
ratio-delta voxel lanes-sse2 3f800000:0 3d9c76b1:2 3e6822d5:2 3d7ba104:5 3d6c59dd:5 3da5d01b:3 00000000:4 3d888648:4 3e8e0e2a:2 3e996be4:1 3db711f9:5 3e545d61:2 3d905b64:4 3ef2d9b3:2 00000000:5 3ce48576:4 3e9ac4a2:1 3d6f7282:4 3e49c3d7:2
ratio-delta voxel batch-scalar 3f800000:0 3d9c76b1:2 3e6822d5:2 3d7ba104:5 3d6c59dd:5 3da5d01b:3 00000000:4 3d888648:4 3e8e0e2a:2 3e996be4:1 3db711f9:5 3e545d61:2 3d905b64:4 3ef2d9b3:2 00000000:5 3ce48576:4 3e9ac4a2:1 3d6f7282:4 3e49c3d7:2
ratio-delta voxel stats-best 3fc9343e30cccccd 4008666666666666
residual-ratio homogeneous scalar 3ed029e6:0 3ed029e6:0 3ed029e6:0 3ed029e6:0
residual-ratio homogeneous curve 3ed029e6:0 3f800000 3f436cd7 3f0857f0 3ed029e6
residual-ratio homogeneous lanes-best 3f630d38:0 3f5527ad:0 3f481be0:0 3f3bdc7c:0 3f305cff:0 3f2591a9:0 3f1b6f75:0 3f11ec07:0 3f08fda9:0 3f009b3b:0 3ef17857:0 3ee2b0e3:0 3ed4d100:0 3ec7ca80:0 3ebb9017:0 3eb01547:0 3ea54e55:0 3e9b3040:0 3e91b0b1:0
residual-ratio homogeneous lanes-sse2 3f630d38:0 3f5527ad:0 3f481be0:0 3f3bdc7c:0 3f305cff:0 3f2591a9:0 3f1b6f75:0 3f11ec07:0 3f08fda9:0 3f009b3b:0 3ef17857:0 3ee2b0e3:0 3ed4d100:0 3ec7ca80:0 3ebb9017:0 3eb01547:0 3ea54e55:0 3e9b3040:0 3e91b0b1:0
residual-ratio homogeneous batch-scalar 3f630d38:0 3f5527ad:0 3f481be0:0 3f3bdc7c:0 3f305cff:0 3f2591a9:0 3f1b6f75:0 3f11ec07:0 3f08fda9:0 3f009b3b:0 3ef17857:0 3ee2b0e3:0 3ed4d100:0 3ec7ca80:0 3ebb9017:0 3eb01547:0 3ea54e55:0 3e9b3040:0 3e91b0b1:0
residual-ratio homogeneous stats-best 3fda053cc0000000 0000000000000000
residual-ratio sin2 scalar 399822ce:5 3bda1854:7 3f055099:1 3d9cc5fc:5
residual-ratio sin2 curve 3a97a44a:2 3f800000 3f55d445 3f283439 3a97a44a
residual-ratio sin2 lanes-best 3f6c515a:0 3f6292fa:0 3f4eca7c:1 3dd20ddc:3 3c1668ab:3 3bf5cd65:3 3d744ab1:2 3e017222:3 3ca95781:4 3e39ed77:2 36a89c66:8 3e49da0c:2 3db3021a:3 3ee45bab:1 396a99be:4 399a550a:7 3e47a25f:4 375ea99e:7 3d4d7fd4:2
residual-ratio sin2 lanes-sse2 3f6c515a:0 3f6292fa:0 3f4eca7c:1 3dd20ddc:3 3c1668b0:3 3bf5cd65:3 3d744ab1:2 3e017222:3 3ca95781:4 3e39ed77:2 36a89c80:8 3e49da0c:2 3db3021a:3 3ee45bab:1 396a9a05:4 399a550a:7 3e47a25f:4 375ea985:7 3d4d7fd4:2
residual-ratio sin2 batch-scalar 3f6c515a:0 3f6292fa:0 3f4eca7d:1 3dd20ddc:3 3c166882:3 3bf5cd5c:3 3d744ab6:2 3e017222:3 3ca95774:4 3e39ed77:2 36a89c75:8 3e49da0c:2 3db3021a:3 3ee45bab:1 396a99b6:4 399a54da:7 3e47a25f:4 375ea954:7 3d4d7fd4:2
residual-ratio sin2 stats-best 3fb8a737cffc599a 400b333333333333
residual-ratio voxel scalar 3cdca23e:4 3e062ea4:3 3dbba4ca:6 3e17002d:3
residual-ratio voxel curve 3df1cf22:3 3f800000 3f62e4d1 3e1ad274 3df1cf22
residual-ratio voxel lanes-best 3f454563:0 3ebdb343:1 3f2077f8:1 3df50934:4 3dad7f7a:4 3dacda50:3 3ec6ff49:1 3e8dd22c:2 3e56aa91:2 3db1b646:2 3dcf4cca:6 3e744f93:1 3e213e17:2 3ed36345:1 3e327978:2 3c7a8d2a:4 3d93c2b0:2 3d7ba40d:6 3e24d28d:2
residual-ratio voxel lanes-sse2 3f454563:0 3ebdb343:1 3f2077f8:1 3df50934:4 3dad7f7a:4 3dacda50:3 3ec6ff49:1 3e8dd22c:2 3e56aa91:2 3db1b646:2 3dcf4cca:6 3e744f93:1 3e213e17:2 3ed36345:1 3e327978:2 3c7a8d2a:4 3d93c2b0:2 3d7ba40d:6 3e24d28d:2
residual-ratio voxel batch-scalar 3f454563:0 3ebdb343:1 3f2077f8:1 3df50934:4 3dad7f7a:4 3dacda50:3 3ec6ff4b:1 3e8dd22c:2 3e56aa90:2 3db1b645:2 3dcf4cca:6 3e744f93:1 3e213e18:2 3ed36345:1 3e327978:2 3c7a8d2a:4 3d93c2b0:2 3d7ba40d:6 3e24d28d:2
residual-ratio voxel stats-best 3fc2d8d726a66666 400899999999999a
next-flight-delta homogeneous scalar 3ed029e6:0 3ed029e6:1 3ed029e6:1 3ed029e6:0
next-flight-delta homogeneous curve 3ed029e6:0 3f800000 3f436cd7 3f0857f0 3ed029e6
next-flight-delta homogeneous lanes-best 3f630d38:0 3f5527ad:0 3f481be0:1 3f3bdc7c:1 3f305cff:1 3f2591a9:1 3f1b6f75:1 3f11ec07:1 3f08fda9:1 3f009b3b:0 3ef17857:1 3ee2b0e3:1 3ed4d100:0 3ec7ca80:0 3ebb9018:1 3eb01547:1 3ea54e55:0 3e9b3040:1 3e91b0b1:1
next-flight-delta homogeneous lanes-sse2 3f630d38:0 3f5527ad:0 3f481be0:1 3f3bdc7c:1 3f305cff:1 3f2591a9:1 3f1b6f75:1 3f11ec07:1 3f08fda9:1 3f009b3b:0 3ef17857:1 3ee2b0e3:1 3ed4d100:0 3ec7ca80:0 3ebb9018:1 3eb01547:1 3ea54e55:0 3e9b3040:1 3e91b0b1:1
next-flight-delta homogeneous batch-scalar 3f630d38:0 3f5527ad:0 3f481be0:1 3f3bdc7c:1 3f305cff:1 3f2591a9:1 3f1b6f75:1 3f11ec07:1 3f08fda9:1 3f009b3b:0 3ef17857:1 3ee2b0e3:1 3ed4d100:0 3ec7ca80:0 3ebb9017:1 3eb01547:1 3ea54e55:0 3e9b3040:1 3e91b0b1:1
next-flight-delta homogeneous stats-best 3fda053cc0000000 3fe4000000000000
next-flight-delta sin2 scalar 3ca5d25f:1 3ca5d25f:1 3d31c6e7:2 3e7b52c9:5
next-flight-delta sin2 curve 3ca5d25f:1 3f800000 3e9ee86b 3d8591b3 3ca5d25f
next-flight-delta sin2 lanes-best 3f183280:0 3ee78397:0 3f35b15d:1 3e85ec88:1 3edb5e0a:2 3e1af126:1 3debb06e:1 3e9fe2ee:3 3d8856d1:1 3d4f6439:1 3d1dbc78:1 3d8484b1:2 3cb67dcb:1 3daa7203:2 3c5321b3:1 3c2094b0:1 3d3bc5a3:2 3bb9c850:1 3c124890:2
next-flight-delta sin2 lanes-sse2 3f183280:0 3ee78397:0 3f35b15d:1 3e85ec88:1 3edb5e0a:2 3e1af126:1 3debb06e:1 3e9fe2ee:3 3d8856d1:1 3d4f6439:1 3d1dbc78:1 3d8484b1:2 3cb67dcb:1 3daa7203:2 3c5321b3:1 3c2094b0:1 3d3bc5a3:2 3bb9c850:1 3c124890:2
next-flight-delta sin2 batch-scalar 3f183280:0 3ee78397:0 3f35b15d:1 3e85ec88:1 3edb5e0a:2 3e1af126:1 3debb06e:1 3e9fe2ee:3 3d8856d1:1 3d4f6439:1 3d1dbc78:1 3d8484b1:2 3cb67dcb:1 3daa7203:2 3c5321b3:1 3c2094b0:1 3d3bc5a3:2 3bb9c850:1 3c124890:2
next-flight-delta sin2 stats-best 3fc8a7a3ac666666 3ffecccccccccccd
next-flight-delta voxel scalar 3cc36471:1 3cc36471:1 3cc36471:1 3cc36471:1
next-flight-delta voxel curve 3e30190f:3 3f800000 3ed7d067 3ef9d3d2 3e30190f
next-flight-delta voxel lanes-best 3e9c175d:0 3e82d847:1 3ee25c05:2 3e1f470a:1 3f134892:4 3e8edebc:2 3e865d13:2 3e98a461:3 3e1febc5:2 3eae92fb:1 3d6b80c4:2 3f650798:2 3d2a7730:1 3fdfe894:2 3f21ff3e:5 3d1256a7:1 3d046456:1 3cdccab2:1 3d6fb117:2
next-flight-delta voxel lanes-sse2 3e9c175d:0 3e82d847:1 3ee25c05:2 3e1f470a:1 3f134892:4 3e8edebc:2 3e865d13:2 3e98a461:3 3e1febc5:2 3eae92fb:1 3d6b80c4:2 3f650798:2 3d2a7730:1 3fdfe894:2 3f21ff3e:5 3d1256a7:1 3d046456:1 3cdccab2:1 3d6fb117:2
next-flight-delta voxel batch-scalar 3e9c175d:0 3e82d847:1 3ee25c05:2 3e1f470a:1 3f134892:4 3e8edebc:2 3e865d13:2 3e98a461:3 3e1febc5:2 3eae92fb:1 3d6b80c4:2 3f650797:2 3d2a772f:1 3fdfe894:2 3f21ff3e:5 3d1256a7:1 3d046456:1 3cdccab2:1 3d6fb118:2
next-flight-delta voxel stats-best 3fd44480a9800000 3ffecccccccccccd
next-flight-ratio homogeneous scalar 3ed029e6:0 3ed029e6:1 3ed029e5:1 3ed029e6:1
next-flight-ratio homogeneous curve 3ed029e6:0 3f800000 3f436cd7 3f0857f0 3ed029e6
next-flight-ratio homogeneous lanes-best 3f630d38:0 3f5527ad:0 3f481be0:1 3f3bdc7c:1 3f305cff:1 3f2591a9:1 3f1b6f75:1 3f11ec08:1 3f08fda9:1 3f009b3b:0 3ef17857:1 3ee2b0e4:1 3ed4d100:0 3ec7ca80:0 3ebb9017:1 3eb01547:1 3ea54e55:0 3e9b3040:1 3e91b0b1:1
next-flight-ratio homogeneous lanes-sse2 3f630d38:0 3f5527ad:0 3f481be0:1 3f3bdc7c:1 3f305cff:1 3f2591a9:1 3f1b6f75:1 3f11ec08:1 3f08fda9:1 3f009b3b:0 3ef17857:1 3ee2b0e4:1 3ed4d100:0 3ec7ca80:0 3ebb9017:1 3eb01547:1 3ea54e55:0 3e9b3040:1 3e91b0b2:1
next-flight-ratio homogeneous batch-scalar 3f630d38:0 3f5527ad:0 3f481be0:1 3f3bdc7c:1 3f305cff:1 3f2591a9:1 3f1b6f75:1 3f11ec08:1 3f08fdaa:1 3f009b3b:0 3ef17857:1 3ee2b0e4:1 3ed4d100:0 3ec7ca80:0 3ebb9017:1 3eb01547:1 3ea54e55:0 3e9b3040:1 3e91b0b1:1
next-flight-ratio homogeneous stats-best 3fda053cb999999a 3fe4000000000000
next-flight-ratio sin2 scalar 3ea4db27:5 3cd7696f:7 3ee936e9:2 3d866212:6
next-flight-ratio sin2 curve 3e28e86a:2 3f800000 3e9ee86b 3f080e14 3e28e86a
next-flight-ratio sin2 lanes-best 3f183280:0 3ee78397:0 3f23f80a:1 3f2918fb:3 3ec9af14:3 3e907150:4 3e35417c:2 3e39fa60:3 3df33f34:4 3db544ad:2 3d8a33f0:8 3dd23988:4 3e8156d8:3 3e30f5e4:2 3c9ca4a9:4 3c2d62c5:7 3d5ba3a5:4 3bd546f3:7 3deecacf:3
next-flight-ratio sin2 lanes-sse2 3f183280:0 3ee78397:0 3f23f80a:1 3f2918fb:3 3ec9af14:3 3e907150:4 3e35417c:2 3e39fa60:3 3df33f34:4 3db544a5:2 3d8a33f0:8 3dd23988:4 3e8156d8:3 3e30f5e4:2 3c9ca4a9:4 3c2d62c5:7 3d5ba3a5:4 3bd546f7:7 3deecacf:3
next-flight-ratio sin2 batch-scalar 3f183280:0 3ee78397:0 3f23f80a:1 3f2918fc:3 3ec9af14:3 3e90714f:4 3e35417c:2 3e39fa60:3 3df33f30:4 3db544a6:2 3d8a33f0:8 3dd23988:4 3e8156d8:3 3e30f5e5:2 3c9ca4a9:4 3c2d62c5:7 3d5ba3a5:4 3bd546f3:7 3deecacf:3
next-flight-ratio sin2 stats-best 3fbbbb939599999a 401019999999999a
next-flight-ratio voxel scalar 3da0a6d9:7 3f531f86:3 3dd6026b:6 3d401c4f:1
next-flight-ratio voxel curve 3e2ed19a:3 3f800000 3ed7d067 3e7c1dc1 3e2ed19a
next-flight-ratio voxel lanes-best 3e9c175d:0 3ef4d4c2:1 3ec52925:1 3f00a5d0:4 3ed1c1a6:4 3eb7ec3a:3 3e476a39:1 3eb4c8bc:4 3e8c36bf:2 3e3b4e8b:2 3e0e4001:8 3df505e0:1 3e88976d:2 3f1e9d4d:1 3df73194:2 3dc69735:4 3d968ba2:2 3dde6831:6 3d8db498:2
next-flight-ratio voxel lanes-sse2 3e9c175d:0 3ef4d4c2:1 3ec52925:1 3f00a5d0:4 3ed1c1a6:4 3eb7ec3a:3 3e476a39:1 3eb4c8bc:4 3e8c36bf:2 3e3b4e8b:2 3e0e4001:8 3df505e0:1 3e88976d:2 3f1e9d4d:1 3df73194:2 3dc69735:4 3d968ba2:2 3dde6831:6 3d8db498:2
next-flight-ratio voxel batch-scalar 3e9c175d:0 3ef4d4c2:1 3ec52925:1 3f00a5d0:4 3ed1c1a6:4 3eb7ec39:3 3e476a39:1 3eb4c8bc:4 3e8c36bf:2 3e3b4e8c:2 3e0e4001:8 3df505e0:1 3e889770:2 3f1e9d4d:1 3df73194:2 3dc69733:4 3d968ba2:2 3dde6831:6 3d8db497:2
next-flight-ratio voxel stats-best 3fbde480c0666666 400c99999999999a
power-series-cumulative homogeneous scalar 3ed029e6:1 3ed029e6:1 3ed029e6:1 3ed029e6:1
power-series-cumulative homogeneous curve 3ed029e6:3 3f800000 3f436cd6 3f0857f0 3ed029e6
power-series-cumulative homogeneous lanes-best 3f630d38:1 3f5527ad:1 3f481be0:1 3f3bdc7c:1 3f305cff:1 3f2591a9:1 3f1b6f75:1 3f11ec08:1 3f08fda9:1 3f009b3b:1 3ef17858:1 3ee2b0e3:1 3ed4d100:1 3ec7ca80:1 3ebb9018:1 3eb01547:1 3ea54e55:1 3e9b3040:1 3e91b0b1:1
power-series-cumulative homogeneous lanes-sse2 3f630d38:1 3f5527ad:1 3f481be0:1 3f3bdc7c:1 3f305cff:1 3f2591a9:1 3f1b6f75:1 3f11ec08:1 3f08fda9:1 3f009b3b:1 3ef17858:1 3ee2b0e3:1 3ed4d100:1 3ec7ca80:1 3ebb9018:1 3eb01547:1 3ea54e55:1 3e9b3040:1 3e91b0b1:1
power-series-cumulative homogeneous batch-scalar 3f630d38:1 3f5527ad:1 3f481be0:1 3f3bdc7c:1 3f305cff:1 3f2591a9:1 3f1b6f75:1 3f11ec08:1 3f08fda9:1 3f009b3b:1 3ef17858:1 3ee2b0e3:1 3ed4d100:1 3ec7ca80:1 3ebb9018:1 3eb01547:1 3ea54e55:1 3e9b3040:1 3e91b0b1:1
power-series-cumulative homogeneous stats-best 3fda053cc0000000 3ff0000000000000
power-series-cumulative sin2 scalar 3e15b653:4 3dcb05c8:3 3e1ff275:4 3d25d25f:2
power-series-cumulative sin2 curve 3e9768b1:13 3f800000 3f6e5ca0 3edacdc6 3e9768b1
power-series-cumulative sin2 lanes-best 3f183280:1 3ee78397:1 3eb01548:1 3e85ec88:1 3ecbb7b9:2 3ebc8762:2 3debb06e:1 3e850587:2 3e8431b9:3 3dcf643a:2 3e23bda2:3 3d6ff087:2 3cb67dcb:1 3d795344:3 3c5321b1:1 3dc89994:4 3e1361a6:7 3d264e3a:3 3dd2bbe1:5
power-series-cumulative sin2 lanes-sse2 3f183280:1 3ee78397:1 3eb01548:1 3e85ec88:1 3ecbb7b9:2 3ebc8762:2 3debb06e:1 3e850587:2 3e8431b9:3 3dcf643a:2 3e23bda2:3 3d6ff087:2 3cb67dcb:1 3d795344:3 3c5321b1:1 3dc89994:4 3e1361a6:7 3d264e3a:3 3dd2bbe1:5
power-series-cumulative sin2 batch-scalar 3f183280:1 3ee78397:1 3eb01548:1 3e85ec88:1 3ecbb7b9:2 3ebc8762:2 3debb06e:1 3e850587:2 3e8431b9:3 3dcf643a:2 3e23bda2:3 3d6ff087:2 3cb67dcb:1 3d795344:3 3c5321b1:1 3dc89994:4 3e1361a6:7 3d264e3a:3 3dd2bbe1:5
power-series-cumulative sin2 stats-best 3fbb4973e1cccccd 4009cccccccccccd
power-series-cumulative voxel scalar 3e0dfd36:5 3e9bb2de:6 3d97dec0:3 3dc81f56:3
power-series-cumulative voxel curve 3e3ffc24:9 3f800000 3ed7d067 3e8f45ea 3e3ffc24
power-series-cumulative voxel lanes-best 3e9c175e:1 3e82d847:1 3e5b5ee6:1 3f4718cc:5 3eb4cbdb:3 3e7599d7:2 3e4d030b:2 3e2b22f3:2 3e564b8d:3 3e075611:2 3e7d0374:5 3e4fa886:5 3e901c42:5 3eaf6ab4:5 3e896028:6 3d9256a8:2 3dc69684:3 3e8af550:7 3e298b48:4
power-series-cumulative voxel lanes-sse2 3e9c175e:1 3e82d847:1 3e5b5ee6:1 3f4718cc:5 3eb4cbdb:3 3e7599d7:2 3e4d030b:2 3e2b22f3:2 3e564b8d:3 3e075611:2 3e7d0374:5 3e4fa886:5 3e901c42:5 3eaf6ab4:5 3e896028:6 3d9256a8:2 3dc69684:3 3e8af550:7 3e298b48:4
power-series-cumulative voxel batch-scalar 3e9c175e:1 3e82d847:1 3e5b5ee6:1 3f4718cc:5 3eb4cbdb:3 3e7599d7:2 3e4d030b:2 3e2b22f3:2 3e564b8d:3 3e075611:2 3e7d0374:5 3e4fa886:5 3e901c42:5 3eaf6ab4:5 3e896028:6 3d9256a8:2 3dc69684:3 3e8af550:7 3e298b48:4
power-series-cumulative voxel stats-best 3fc2a48f5099999a 40104ccccccccccd
power-series-cmf homogeneous scalar 3ed029e6:1 3ed029e6:1 3ed029e6:1 3ed029e6:1
power-series-cmf homogeneous curve 3ed029e6:3 3f800000 3f436cd6 3f0857f0 3ed029e6
power-series-cmf homogeneous lanes-best 3f630d38:1 3f5527ad:1 3f481be0:1 3f3bdc7c:1 3f305cff:1 3f2591a9:1 3f1b6f75:1 3f11ec08:1 3f08fda9:1 3f009b3b:1 3ef17858:1 3ee2b0e3:1 3ed4d100:1 3ec7ca80:1 3ebb9018:1 3eb01547:1 3ea54e55:1 3e9b3040:1 3e91b0b1:1
power-series-cmf homogeneous lanes-sse2 3f630d38:1 3f5527ad:1 3f481be0:1 3f3bdc7c:1 3f305cff:1 3f2591a9:1 3f1b6f75:1 3f11ec08:1 3f08fda9:1 3f009b3b:1 3ef17858:1 3ee2b0e3:1 3ed4d100:1 3ec7ca80:1 3ebb9018:1 3eb01547:1 3ea54e55:1 3e9b3040:1 3e91b0b1:1
power-series-cmf homogeneous batch-scalar 3f630d38:1 3f5527ad:1 3f481be0:1 3f3bdc7c:1 3f305cff:1 3f2591a9:1 3f1b6f75:1 3f11ec08:1 3f08fda9:1 3f009b3b:1 3ef17858:1 3ee2b0e3:1 3ed4d100:1 3ec7ca80:1 3ebb9018:1 3eb01547:1 3ea54e55:1 3e9b3040:1 3e91b0b1:1
power-series-cmf homogeneous stats-best 3fda053cc0000000 3ff0000000000000
power-series-cmf sin2 scalar 3e1754cd:11 3dd42057:10 3e204a6e:10 3d801edf:10
power-series-cmf sin2 curve 3e9381d9:23 3f800000 3f2af73c 3eafd969 3e9381d9
power-series-cmf sin2 lanes-best 3f5f7615:4 3f0a7327:5 3f1cf4df:5 3eb4e988:6 3ec47e76:6 3ecdd775:8 3e23fb41:8 3ea865c8:8 3e870d6e:8 3dcfbc4a:9 3e27da39:9 3d9cc97f:10 3cd6c346:11 3d8254dd:10 3c89ac3f:11 3debf86d:11 3e110a01:14 3d2f825c:13 3dd9d010:14
power-series-cmf sin2 lanes-sse2 3f5f7615:4 3f0a7327:5 3f1cf4df:5 3eb4e988:6 3ec47e76:6 3ecdd775:8 3e23fb41:8 3ea865c8:8 3e870d6e:8 3dcfbc4a:9 3e27da39:9 3d9cc97f:10 3cd6c346:11 3d8254dd:10 3c89ac3c:11 3debf86d:11 3e110a01:14 3d2f825c:13 3dd9d012:14
power-series-cmf sin2 batch-scalar 3f5f7615:4 3f0a7327:5 3f1cf4df:5 3eb4e988:6 3ec47e76:6 3ecdd774:8 3e23fb41:8 3ea865c7:8 3e870d6e:8 3dcfbc48:9 3e27da39:9 3d9cc97f:10 3cd6c347:11 3d8254dd:10 3c89ac3c:11 3debf86e:11 3e110a03:14 3d2f825b:13 3dd9d010:14
power-series-cmf sin2 stats-best 3fbb82eac2000000 4024f33333333333
power-series-cmf voxel scalar 3e0ac6e7:11 3e96c0f4:10 3d96f01b:10 3dec3c5a:10
power-series-cmf voxel curve 3e3a374f:23 3f800000 3f4d1228 3e98c297 3e3a374f
power-series-cmf voxel lanes-best 3eff4815:5 3ebe2f86:6 3ee8097c:6 3eb03f53:9 3ed080b1:7 3e5c0791:8 3e8bf5a0:8 3e31c2cd:8 3e39c514:8 3e5b2aa8:13 3e7b46a7:10 3e5bd61d:10 3e84d0ce:10 3ea70c44:9 3e3d76bb:10 3de09717:9 3de4a028:9 3e4b1bf5:11 3e3688d8:12
power-series-cmf voxel lanes-sse2 3eff4815:5 3ebe2f86:6 3ee8097c:6 3eb03f53:9 3ed080b1:7 3e5c0791:8 3e8bf5a0:8 3e31c2cd:8 3e39c514:8 3e5b2aa8:13 3e7b46a7:10 3e5bd61d:10 3e84d0ce:10 3ea70c44:9 3e3d76bb:10 3de09717:9 3de4a028:9 3e4b1bf5:11 3e3688d8:12
power-series-cmf voxel batch-scalar 3eff4815:5 3ebe2f86:6 3ee8097c:6 3eb03f53:9 3ed080b1:7 3e5c0791:8 3e8bf5a0:8 3e31c2cd:8 3e39c514:8 3e5b2aa8:13 3e7b46a7:10 3e5bd61d:10 3e84d0ce:10 3ea70c44:9 3e3d76bb:10 3de09717:9 3de4a028:9 3e4b1bf5:11 3e3688d8:12
power-series-cmf voxel stats-best 3fc35912d0666666 4024cccccccccccd
unbiased-ray-marching homogeneous scalar 3ed029e6:4 3ed029e6:12 3ed029e6:4 3ed029e6:4
unbiased-ray-marching homogeneous curve 3ed029e6:4 3f800000 3f233b99 3f025813 3ed029e6
unbiased-ray-marching homogeneous lanes-best 3f630d38:2 3f5527ad:2 3f481be0:2 3f3bdc7c:2 3f305cff:2 3f2591a9:3 3f1b6f75:3 3f11ec08:3 3f08fda9:3 3f009b3b:3 3ef17858:4 3ee2b0e3:4 3ed4d100:4 3ec7ca80:20 3ebb9018:4 3eb01547:4 3ea54e55:5 3e9b3040:5 3e91b0b1:20
unbiased-ray-marching homogeneous lanes-sse2 3f630d38:2 3f5527ad:2 3f481be0:2 3f3bdc7c:2 3f305cff:2 3f2591a9:3 3f1b6f75:3 3f11ec08:3 3f08fda9:3 3f009b3b:3 3ef17858:4 3ee2b0e3:4 3ed4d100:4 3ec7ca80:20 3ebb9018:4 3eb01547:4 3ea54e55:5 3e9b3040:5 3e91b0b1:20
unbiased-ray-marching homogeneous batch-scalar 3f630d38:2 3f5527ad:2 3f481be0:2 3f3bdc7c:2 3f305cff:2 3f2591a9:3 3f1b6f75:3 3f11ec08:3 3f08fda9:3 3f009b3b:3 3ef17858:4 3ee2b0e3:4 3ed4d100:4 3ec7ca80:20 3ebb9018:4 3eb01547:4 3ea54e55:5 3e9b3040:5 3e91b0b1:20
unbiased-ray-marching homogeneous stats-best 3fda053cc0000000 4014cccccccccccd
unbiased-ray-marching sin2 scalar 3dd90f7e:8 3dd88101:24 3ddcdb97:8 3ddc3eb7:8
unbiased-ray-marching sin2 curve 3ddf051a:8 3f800000 3ee55951 3e7c01db 3ddf051a
unbiased-ray-marching sin2 lanes-best 3f61561c:3 3f356b33:4 3efb2363:4 3edd5d7d:5 3ea9507d:5 3e955c59:5 3e8f1cb8:6 3e85269b:6 3e646f98:7 3e2cdfff:7 3e1b2edd:8 3dd35e02:8 3daed3a0:8 3d966100:40 3d8f0230:9 3d69223b:9 3d54538f:10 3d50e5df:10 3d5b6985:40
unbiased-ray-marching sin2 lanes-sse2 3f61561c:3 3f356b33:4 3efb2363:4 3edd5d7d:5 3ea9507d:5 3e955c59:5 3e8f1cb8:6 3e85269b:6 3e646f98:7 3e2cdfff:7 3e1b2ede:8 3dd35e02:8 3daed3a0:8 3d966100:40 3d8f0231:9 3d69223c:9 3d545390:10 3d50e5df:10 3d5b6985:40
unbiased-ray-marching sin2 batch-scalar 3f61561c:3 3f356b33:4 3efb2363:4 3edd5d7c:5 3ea9507d:5 3e955c58:5 3e8f1cb8:6 3e85269a:6 3e646f97:7 3e2cdffe:7 3e1b2edd:8 3dd35e02:8 3daed3a1:8 3d9660ff:40 3d8f0230:9 3d692239:9 3d54538d:10 3d50e5de:10 3d5b6985:40
unbiased-ray-marching sin2 stats-best 3fbb1f3be0cccccd 4024cccccccccccd
unbiased-ray-marching voxel scalar 3e0e57aa:8 3e0d59b2:24 3e0f499b:8 3e0f28a8:8
unbiased-ray-marching voxel curve 3e0fb4ea:8 3f800000 3f1e6125 3e66be77 3e0fb4ea
unbiased-ray-marching voxel lanes-best 3f0eec9b:5 3ef552c1:5 3ec9744b:5 3ed11a66:5 3eaf452f:6 3e9bca11:6 3e836030:6 3e832e2a:6 3e5ada0b:7 3e416a9a:7 3e436e3a:8 3e2eb04d:8 3e28d02f:8 3e2138e0:40 3e1af9c0:8 3e1803d6:8 3e151663:8 3e11642b:8 3e0c71b3:32
unbiased-ray-marching voxel lanes-sse2 3f0eec9b:5 3ef552c1:5 3ec9744b:5 3ed11a66:5 3eaf452f:6 3e9bca11:6 3e836030:6 3e832e2a:6 3e5ada0b:7 3e416a9a:7 3e436e3a:8 3e2eb04d:8 3e28d02f:8 3e2138e0:40 3e1af9c0:8 3e1803d6:8 3e151663:8 3e11642b:8 3e0c71b3:32
unbiased-ray-marching voxel batch-scalar 3f0eec9b:5 3ef552c1:5 3ec9744b:5 3ed11a66:5 3eaf452f:6 3e9bca11:6 3e836030:6 3e832e2a:6 3e5ada0b:7 3e416a9a:7 3e436e3a:8 3e2eb04d:8 3e28d02f:8 3e2138e0:40 3e1af9c0:8 3e1803d6:8 3e151663:8 3e11642b:8 3e0c71b3:32
unbiased-ray-marching voxel stats-best 3fc1b3ce5e666666 4024cccccccccccd
debiased-ray-marching homogeneous scalar 3ed029e6:2 3ed029e6:1 3ed029e6:1 3ed029e6:1
debiased-ray-marching homogeneous curve 3ed029e6:1 3f800000 3ed029e6 3ed029e6 3ed029e6
debiased-ray-marching homogeneous lanes-best 3f630d38:1 3f5527ad:2 3f481be0:1 3f3bdc7c:1 3f305cff:1 3f2591a9:1 3f1b6f75:1 3f11ec08:1 3f08fda9:1 3f009b3b:1 3ef17858:1 3ee2b0e3:1 3ed4d100:1 3ec7ca80:1 3ebb9018:1 3eb01547:1 3ea54e55:1 3e9b3040:2 3e91b0b1:1
debiased-ray-marching homogeneous lanes-sse2 3f630d38:1 3f5527ad:2 3f481be0:1 3f3bdc7c:1 3f305cff:1 3f2591a9:1 3f1b6f75:1 3f11ec08:1 3f08fda9:1 3f009b3b:1 3ef17858:1 3ee2b0e3:1 3ed4d100:1 3ec7ca80:1 3ebb9018:1 3eb01547:1 3ea54e55:1 3e9b3040:2 3e91b0b1:1
debiased-ray-marching homogeneous batch-scalar 3f630d38:1 3f5527ad:2 3f481be0:1 3f3bdc7c:1 3f305cff:1 3f2591a9:1 3f1b6f75:1 3f11ec08:1 3f08fda9:1 3f009b3b:1 3ef17858:1 3ee2b0e3:1 3ed4d100:1 3ec7ca80:1 3ebb9018:1 3eb01547:1 3ea54e55:1 3e9b3040:2 3e91b0b1:1
debiased-ray-marching homogeneous stats-best 3fda053cc0000000 3ff2666666666666
debiased-ray-marching sin2 scalar 3dd7f7c0:8 3de479bc:4 3dd0fd7a:4 3de5b826:4
debiased-ray-marching sin2 curve 3ded5fb6:4 3f800000 3eacf7a3 3e930400 3ded5fb6
debiased-ray-marching sin2 lanes-best 3f69e8d4:1 3f1e9dc6:2 3ebdbf41:1 3f3d73bd:1 3eaaef64:2 3e90a2a8:2 3e8fd4fe:2 3e864871:2 3e604301:3 3e19fec1:3 3e38e82c:3 3dc53cf4:4 3da537a7:4 3da86021:4 3da0baa7:4 3d586508:5 3d3ec043:5 3d326dcb:10 3d4e156d:5
debiased-ray-marching sin2 lanes-sse2 3f69e8d4:1 3f1e9dc6:2 3ebdbf3f:1 3f3d73bd:1 3eaaef64:2 3e90a2a9:2 3e8fd4fe:2 3e864871:2 3e604301:3 3e19fec1:3 3e38e82d:3 3dc53cf4:4 3da537a7:4 3da86021:4 3da0baa6:4 3d586508:5 3d3ec043:5 3d326dcb:10 3d4e156d:5
debiased-ray-marching sin2 batch-scalar 3f69e8d4:1 3f1e9dc6:2 3ebdbf3f:1 3f3d73bd:1 3eaaef64:2 3e90a2a7:2 3e8fd4fd:2 3e864871:2 3e604301:3 3e19fec1:3 3e38e82d:3 3dc53cf5:4 3da537a7:4 3da86022:4 3da0baa6:4 3d586508:5 3d3ec042:5 3d326dca:10 3d4e156d:5
debiased-ray-marching sin2 stats-best 3fbb27d7e999999a 4012666666666666
debiased-ray-marching voxel scalar 3e0ea571:8 3e0ffd76:4 3e0d51b5:4 3e103fda:4
debiased-ray-marching voxel curve 3e11c626:4 3f800000 3f5688df 3e81f6c7 3e11c626
debiased-ray-marching voxel lanes-best 3f361b54:1 3e925fef:2 3eb108b8:2 3ef2c4cc:2 3ec2dddf:2 3eabaccf:2 3e67f287:2 3ea30c9c:2 3e50c6bf:3 3e35329f:3 3e4c607e:4 3e27ff08:4 3e21d59d:3 3e278089:3 3e22a8ef:3 3e18b8fb:3 3e1a5605:3 3e1135e6:8 3e0c2b35:4
debiased-ray-marching voxel lanes-sse2 3f361b54:1 3e925fef:2 3eb108b8:2 3ef2c4cc:2 3ec2dddf:2 3eabaccf:2 3e67f287:2 3ea30c9c:2 3e50c6bf:3 3e35329f:3 3e4c607e:4 3e27ff08:4 3e21d59d:3 3e278089:3 3e22a8ef:3 3e18b8fb:3 3e1a5605:3 3e1135e6:8 3e0c2b35:4
debiased-ray-marching voxel batch-scalar 3f361b54:1 3e925fef:2 3eb108b8:2 3ef2c4cc:2 3ec2dddf:2 3eabaccf:2 3e67f287:2 3ea30c9c:2 3e50c6bf:3 3e35329f:3 3e4c607e:4 3e27ff08:4 3e21d59d:3 3e278089:3 3e22a8ef:3 3e18b8fb:3 3e1a5605:3 3e1135e6:8 3e0c2b35:4
debiased-ray-marching voxel stats-best 3fc1b021bf333333 4012666666666666
";
