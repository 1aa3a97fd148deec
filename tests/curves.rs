//! Transmittance curves. The `curves` example's data: its EXR files read back to the same
//! values and layout, its running averages converge on the exact curve, and its outputs do
//! not depend on the number of threads (the example's own modules are included, so these
//! tests check the code that writes the files, not a copy of it). And the curves of the
//! power series and ray marching: unbiased at every distance and ending bitwise at the
//! estimate. (The trackers' curves on a user's medium are in `user_medium.rs`.)
//!
//! Statistics: one Sidak family (`common::Family`, alpha 1e-3) per `#[test]`.

#[allow(dead_code)]
#[path = "../examples/curves/cloud.rs"]
mod cloud;
#[allow(dead_code)]
#[path = "../examples/curves/curves.rs"]
mod curves;
#[allow(dead_code)]
#[path = "../examples/curves/estimators.rs"]
mod estimators;
#[allow(dead_code)]
#[path = "../examples/curves/layout.rs"]
mod layout;
#[allow(dead_code)]
#[path = "../examples/curves/png.rs"]
mod png;
#[allow(dead_code)]
#[path = "../examples/curves/scene.rs"]
mod scene;

use curves::{Config, Figure, Rows};
use estimators::{ESTIMATORS, Spec};
use layout::{Table, Value};
use nulltrack::{
    Medium, PowerSeriesCmf, PowerSeriesCumulative, Ray, TransmittanceEstimator,
    UnbiasedRayMarching, Vec3, reference,
};
use rand::SeedableRng;
use rand_pcg::Pcg64;
use scene::MediumKind;
use std::path::PathBuf;

mod common;
use common::marching::{
    Stats, bumpy_grid, check_mean, debiased_deep, diagonal_ray, exact_t, mild_ramp, ray_x,
    steep_ramp, step,
};

use common::{ALPHA, Family};

/// A fresh folder under the system's temporary folder, removed when dropped.
struct TempDir(PathBuf);

impl TempDir {
    fn new(tag: &str) -> TempDir {
        let dir =
            std::env::temp_dir().join(format!("nulltrack-curves-{tag}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        TempDir(dir)
    }
}

impl Drop for TempDir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

fn all_specs() -> Vec<&'static Spec> {
    ESTIMATORS.iter().collect()
}

fn figure(medium: MediumKind, k: f32, walks: usize, resolution: usize, seed: u64) -> Figure {
    let config = Config {
        medium,
        k,
        walks,
        resolution,
        t_max: 1.0,
        seed,
    };
    curves::compute(&config, &all_specs(), &|_| {}).unwrap()
}

// ---------------------------------------------------------------------------------------
// Statistics

/// The two-sided critical value: `P(|Z| > z) = alpha` for a standard normal `Z`.
fn z_critical(alpha: f64) -> f64 {
    -common::inverse_normal_cdf(0.5 * alpha)
}

#[test]
fn critical_values_are_the_normal_quantiles() {
    assert!((z_critical(0.05) - 1.959_964).abs() < 1e-4);
    assert!((z_critical(1e-3) - 3.290_527).abs() < 1e-4);
}

// ---------------------------------------------------------------------------------------
// The EXR layout

/// The table `t` says what the docs say it says: the shape, the channels, the distances,
/// the exact curve, and the attributes naming the medium, the estimators, k, the seed and
/// the sample count.
fn check_curve_layout(t: &Table, f: &Figure, rows: Rows) {
    let c = &f.config;
    assert_eq!(t.layer, "curves");
    assert_eq!((t.width, t.height), (c.resolution, c.walks));
    let mut names: Vec<String> = f
        .estimators
        .iter()
        .map(|e| e.spec.name.to_string())
        .collect();
    names.extend(["distance".to_string(), "exact".to_string()]);
    names.sort();
    assert_eq!(t.channels.keys().cloned().collect::<Vec<_>>(), names);
    let ray = scene::ray().unwrap();
    let medium = c.medium.build().unwrap();
    for row in [0, c.walks / 2, c.walks - 1] {
        let d = t.row("distance", row).unwrap();
        let exact = t.row("exact", row).unwrap();
        for (j, (&dj, &ej)) in d.iter().zip(exact).enumerate() {
            let want = c.t_max * (j as f32 / (c.resolution - 1) as f32);
            assert_eq!(dj, want, "distance of column {j}");
            let tr = reference::transmittance(&medium, &ray, dj, 1e-12).unwrap();
            assert_eq!(ej, tr as f32, "exact of column {j}");
        }
    }
    assert_eq!(t.text("medium"), Some(c.medium.name()));
    assert_eq!(t.text("medium_description"), Some(c.medium.description()));
    assert_eq!(t.float("k"), Some(c.k as f64));
    assert_eq!(t.float("t_max"), Some(c.t_max as f64));
    assert_eq!(t.text("seed"), Some(c.seed.to_string().as_str()));
    assert_eq!(t.int("walks"), Some(c.walks as i32));
    assert_eq!(
        t.text("rows"),
        Some(match rows {
            Rows::Walks => "walks",
            Rows::Averages => "running averages",
        })
    );
    assert_eq!(
        t.attributes.get("estimators"),
        Some(&Value::TextList(
            f.estimators
                .iter()
                .map(|e| e.spec.name.to_string())
                .collect()
        ))
    );
    for e in &f.estimators {
        assert_eq!(
            t.float(&format!("{}.lookups", e.spec.name)),
            Some(e.mean_lookups)
        );
    }
}

#[test]
fn curve_files_read_back_to_the_same_values_and_layout() {
    let dir = TempDir::new("roundtrip");
    for (medium, k) in [
        (MediumKind::Sin2, 1.0),
        (MediumKind::Step, 16.0),
        (MediumKind::Ramp, 0.5),
    ] {
        let f = figure(medium, k, 40, 33, 7);
        let walks_path = dir.0.join("walks.exr");
        let avg_path = dir.0.join("averages.exr");
        let (walks, averages) = (f.table(Rows::Walks), f.table(Rows::Averages));
        walks.write(&walks_path).unwrap();
        averages.write(&avg_path).unwrap();
        let (w, a) = (
            Table::read(&walks_path).unwrap(),
            Table::read(&avg_path).unwrap(),
        );
        // Bit for bit: every channel, every attribute.
        assert_eq!(w, walks);
        assert_eq!(a, averages);
        check_curve_layout(&w, &f, Rows::Walks);
        check_curve_layout(&a, &f, Rows::Averages);
        // Row i of the averages is the mean of rows 0..=i of the walks, read from the files.
        for e in &f.estimators {
            let name = e.spec.name;
            let walks_read = w.channel(name).unwrap();
            assert_eq!(walks_read, e.walks.as_slice());
            for i in [0, 1, 17, f.config.walks - 1] {
                for j in 0..w.width {
                    let mean = (0..=i)
                        .map(|r| walks_read[r * w.width + j] as f64)
                        .sum::<f64>()
                        / (i + 1) as f64;
                    assert_eq!(
                        a.row(name, i).unwrap()[j],
                        mean as f32,
                        "{name} row {i} column {j}"
                    );
                }
            }
        }
    }
}

#[test]
fn image_file_reads_back_to_the_same_values_and_layout() {
    let dir = TempDir::new("image");
    let grid = cloud::procedural_cloud().unwrap();
    let camera = cloud::Camera::framing(grid.bounds(), 24, 16);
    let exact = cloud::exact_image(&grid, &camera, &|_| {}).unwrap();
    let mut t = Table::new("image", 24, 16);
    t.channels.insert("exact".into(), exact);
    for spec in ESTIMATORS.iter() {
        let (img, _) = cloud::render(&grid, &camera, spec, 3, 5, 1, &|_| {}).unwrap();
        t.channels.insert(spec.name.into(), img);
        t.set(&format!("{}.spp", spec.name), Value::I32(3));
        t.set(&format!("{}.seconds", spec.name), Value::F64(0.125));
    }
    t.set("camera", Value::Text(camera.describe()));
    t.set("budget_seconds", Value::F64(2.0));
    t.set("k", Value::F32(1.0));
    let path = dir.0.join("cloud.exr");
    t.write(&path).unwrap();
    let back = Table::read(&path).unwrap();
    assert_eq!(back, t);
    assert_eq!(back.row("exact", 15).unwrap().len(), 24);
}

#[test]
fn malformed_tables_are_refused_with_a_message() {
    let dir = TempDir::new("refuse");
    let mut t = Table::new("curves", 4, 2);
    t.channels.insert("exact".into(), vec![0.0; 7]);
    let e = t.write(&dir.0.join("bad.exr")).unwrap_err();
    assert!(e.to_string().contains("needs 8"), "{e}");
    t.channels.insert("exact".into(), vec![0.0; 8]);
    t.set("medium", Value::Text("\u{3bc} = 1".into()));
    let e = t.write(&dir.0.join("bad.exr")).unwrap_err();
    assert!(e.to_string().contains("ASCII"), "{e}");
    let e = Table::read(&dir.0.join("missing.exr")).unwrap_err();
    assert!(e.to_string().contains("missing.exr"), "{e}");
}

// ---------------------------------------------------------------------------------------
// Statistics of the curves

/// The mean of `n` walks at each distance against the exact curve, one z-test per distance
/// with the standard error from the walks' sample variance; one Sidak family of level
/// `ALPHA` over every distance, estimator and k. Distances where the sample variance is 0
/// are checked to be exact instead (at t = 0 every walk scores exactly 1).
#[test]
fn running_averages_converge_on_the_exact_curve() {
    const ALPHA: f64 = 1e-3;
    const WALKS: usize = 20_000;
    const RESOLUTION: usize = 32;
    let ks = [1.0f32, 16.0];
    let figures: Vec<Figure> = ks
        .iter()
        .map(|&k| figure(MediumKind::Sin2, k, WALKS, RESOLUTION, 20_240_601))
        .collect();
    let family = Family::new(
        "running averages against the exact curve",
        ALPHA,
        ks.len() * ESTIMATORS.len() * RESOLUTION,
    );
    for f in &figures {
        for e in &f.estimators {
            assert_eq!(e.failed, 0, "{} walks failed", e.spec.name);
            assert_eq!(
                e.violations, 0,
                "{} saw the density above its bound",
                e.spec.name
            );
            let last = &e.averages[(WALKS - 1) * RESOLUTION..];
            for (j, &last_j) in last.iter().enumerate() {
                let column = (0..WALKS).map(|i| e.walks[i * RESOLUTION + j] as f64);
                let mean = column.clone().sum::<f64>() / WALKS as f64;
                let var = column.map(|x| (x - mean).powi(2)).sum::<f64>() / (WALKS - 1) as f64;
                let exact = f.exact[j];
                // The file's last running average is this mean, rounded to f32.
                assert_eq!(last_j, mean as f32);
                let what = format!(
                    "{} at k = {}, t = {}",
                    e.spec.name, f.config.k, f.distances[j]
                );
                // A constant column (every walk scores 1 at t = 0) must be exact.
                let z = if var == 0.0 {
                    if (mean - exact).abs() <= 1e-6 {
                        0.0
                    } else {
                        f64::INFINITY
                    }
                } else {
                    (mean - exact) / (var / WALKS as f64).sqrt()
                };
                let _ = family.check(&what, z, || format!("mean {mean:.5} vs exact {exact:.5}"));
            }
        }
    }
    family.finish();
}

/// The walks and the images are the same whatever the number of threads.
#[test]
fn outputs_do_not_depend_on_the_thread_count() {
    let run = |threads: usize| {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap();
        pool.install(|| {
            let f = figure(MediumKind::Gaussian, 4.0, 64, 17, 3);
            let grid = cloud::procedural_cloud().unwrap();
            let camera = cloud::Camera::framing(grid.bounds(), 20, 12);
            let images: Vec<Vec<f32>> = ESTIMATORS
                .iter()
                .map(|spec| {
                    cloud::render(&grid, &camera, spec, 2, 9, 1, &|_| {})
                        .unwrap()
                        .0
                })
                .collect();
            (f.table(Rows::Walks), f.table(Rows::Averages), images)
        })
    };
    let (one, three) = (run(1), run(3));
    assert_eq!(one.0, three.0);
    assert_eq!(one.1, three.1);
    assert_eq!(one.2, three.2);
}

// ---------------------------------------------------------------------------------------
// The image's exact transmittance and encoders

/// The exact optical depth the image's `exact` channel is made of
/// (`reference::voxel_optical_depth`, piecewise Gauss-Legendre of the `f64` trilinear
/// density) agrees through the cloud with the crate's adaptive quadrature of the `f32`
/// density: they differ by the quadrature's tolerance and the density's rounding (a few ulps
/// of `f32` per lookup).
#[test]
fn grid_optical_depth_matches_the_reference_quadrature() {
    let grid = cloud::procedural_cloud().unwrap();
    let camera = cloud::Camera::framing(grid.bounds(), 16, 12);
    let mut checked = 0;
    for (x, y) in [(8, 6), (3, 5), (12, 7), (5, 9), (10, 3), (0, 0)] {
        let ray = camera.ray(x, y).unwrap();
        let ours = reference::voxel_optical_depth(&grid, &ray, camera.far).unwrap();
        let theirs = reference::optical_depth(&grid, &ray, camera.far, 1e-8).unwrap();
        let tol = 1e-8 + 1e-6 * theirs;
        assert!(
            (ours - theirs).abs() <= tol,
            "pixel ({x}, {y}): {ours} vs {theirs}"
        );
        checked += (theirs > 0.1) as usize;
    }
    assert!(checked >= 3, "the rays should cross the cloud");
    // Along an axis, where a direction component is 0 and planes are crossed on one axis only.
    let ray = Ray::new(Vec3::new(-2.0, 0.1, 0.05), Vec3::X).unwrap();
    let ours = reference::voxel_optical_depth(&grid, &ray, 10.0).unwrap();
    let theirs = reference::optical_depth(&grid, &ray, 10.0, 1e-8).unwrap();
    assert!(
        (ours - theirs).abs() <= 1e-8 + 1e-6 * theirs,
        "{ours} vs {theirs}"
    );
}

#[test]
fn png_checksums_and_base64_match_their_standards() {
    // The check values of the CRC-32 and Adler-32 specifications' examples.
    assert_eq!(png::crc32(b"123456789"), 0xcbf4_3926);
    assert_eq!(png::crc32(b"IEND"), 0xae42_6082);
    assert_eq!(png::adler32(b"Wikipedia"), 0x11e6_0398);
    // RFC 4648's test vectors.
    for (raw, enc) in [
        ("", ""),
        ("f", "Zg=="),
        ("fo", "Zm8="),
        ("foo", "Zm9v"),
        ("foobar", "Zm9vYmFy"),
    ] {
        assert_eq!(png::base64(raw.as_bytes()), enc);
    }
}

/// Decode a zlib stream of stored blocks (the only kind the encoder writes), checking every
/// field the format fixes.
fn inflate_stored(z: &[u8]) -> Vec<u8> {
    assert_eq!(z[0], 0x78);
    assert_eq!(u16::from_be_bytes([z[0], z[1]]) % 31, 0);
    let (mut pos, mut out) = (2, Vec::new());
    loop {
        let header = z[pos];
        assert_eq!(header >> 1, 0, "stored block");
        let len = u16::from_le_bytes([z[pos + 1], z[pos + 2]]);
        let nlen = u16::from_le_bytes([z[pos + 3], z[pos + 4]]);
        assert_eq!(len, !nlen);
        out.extend_from_slice(&z[pos + 5..pos + 5 + len as usize]);
        pos += 5 + len as usize;
        if header & 1 == 1 {
            break;
        }
    }
    assert_eq!(&z[pos..], png::adler32(&out).to_be_bytes());
    out
}

#[test]
fn png_holds_the_pixels() {
    // Large enough for two stored blocks.
    let (w, h) = (300u32, 251u32);
    let pixels: Vec<u8> = (0..w * h).map(|i| (i * 7 % 251) as u8).collect();
    let file = png::encode_grey(w, h, &pixels).unwrap();
    assert_eq!(&file[..8], b"\x89PNG\r\n\x1a\n");
    let mut pos = 8;
    let mut idat = Vec::new();
    let mut kinds = Vec::new();
    while pos < file.len() {
        let len = u32::from_be_bytes(file[pos..pos + 4].try_into().unwrap()) as usize;
        let body = &file[pos + 4..pos + 8 + len];
        let crc = u32::from_be_bytes(file[pos + 8 + len..pos + 12 + len].try_into().unwrap());
        assert_eq!(png::crc32(body), crc);
        let kind = std::str::from_utf8(&body[..4]).unwrap().to_string();
        if kind == "IHDR" {
            assert_eq!(&body[4..12], [w.to_be_bytes(), h.to_be_bytes()].concat());
            assert_eq!(&body[12..], [8, 0, 0, 0, 0]);
        }
        if kind == "IDAT" {
            idat.extend_from_slice(&body[4..]);
        }
        kinds.push(kind);
        pos += 12 + len;
    }
    assert_eq!(kinds, ["IHDR", "IDAT", "IEND"]);
    let raw = inflate_stored(&idat);
    assert_eq!(raw.len(), ((w + 1) * h) as usize);
    for (row, line) in raw.chunks(w as usize + 1).enumerate() {
        assert_eq!(line[0], 0, "filter type of row {row}");
        assert_eq!(
            &line[1..],
            &pixels[row * w as usize..(row + 1) * w as usize]
        );
    }
    assert!(png::encode_grey(2, 2, &[0; 3]).is_err());
}

// ---------------------------------------------------------------------------------------
// Transmittance curves of the power series and ray marching: unbiased at every distance,
// `T(0) = 1`, and ending bitwise at the returned estimate.

/// The distances of [`check_curve`]'s curves, the last replaced by `t_max`; every one but
/// the first (where `T = 1` exactly) is z-tested.
const CURVE_DISTANCES: [f32; 7] = [0.0, 0.1, 0.25, 0.5, 0.55, 0.8, 1.0];

/// `n` curves of `e` at [`CURVE_DISTANCES`]: each is clean, starts at 1 and ends bitwise at
/// the estimate, and its mean at each distance is z-tested against the exact `T`.
#[allow(clippy::too_many_arguments)]
fn check_curve<E: TransmittanceEstimator, M: Medium>(
    family: &Family,
    label: &str,
    e: &E,
    medium: &M,
    ray: &Ray,
    t_max: f32,
    seed: u64,
    n: usize,
) {
    let mut distances = CURVE_DISTANCES;
    distances[6] = t_max;
    let mut out = [0.0f32; 7];
    let mut rng = Pcg64::seed_from_u64(seed);
    let mut stats: Vec<Stats> = (0..7).map(|_| Stats::default()).collect();
    for _ in 0..n {
        let est = e.estimate_curve(medium, ray, t_max, &distances, &mut out, &mut rng);
        assert!(est.is_clean());
        assert_eq!(out[6], est.value, "{label}: the curve ends at the estimate");
        assert_eq!(out[0], 1.0, "{label}: T(0) = 1");
        for (s, &o) in stats.iter_mut().zip(&out) {
            s.push(o as f64, est.lookups);
        }
    }
    for (d, s) in distances.iter().zip(&stats).skip(1) {
        check_mean(
            family,
            &format!("{label}: T({d})"),
            s,
            exact_t(medium, ray, *d),
        );
    }
}

#[test]
fn curves_are_unbiased_and_end_at_the_estimate() {
    // Twelve curves below.
    let family = Family::new(
        "power series and ray marching curves",
        ALPHA,
        12 * (CURVE_DISTANCES.len() - 1),
    );
    let ray = ray_x();
    for (i, (label, medium)) in [("steep ramp", steep_ramp())].iter().enumerate() {
        let seed = 1200 + 10 * i as u64;
        check_curve(
            &family,
            &format!("{label} URM"),
            &UnbiasedRayMarching::default(),
            medium,
            &ray,
            1.0,
            seed,
            100_000,
        );
        check_curve(
            &family,
            &format!("{label} URM plain M=1"),
            &UnbiasedRayMarching::plain().with_comb_size(1).unwrap(),
            &mild_ramp(),
            &ray,
            1.0,
            seed + 1,
            100_000,
        );
        check_curve(
            &family,
            &format!("{label} PS cumulative"),
            &PowerSeriesCumulative::default(),
            medium,
            &ray,
            1.0,
            seed + 2,
            100_000,
        );
        check_curve(
            &family,
            &format!("{label} PS CMF"),
            &PowerSeriesCmf::default(),
            medium,
            &ray,
            1.0,
            seed + 3,
            100_000,
        );
        check_curve(
            &family,
            &format!("{label} debiased"),
            &debiased_deep(),
            medium,
            &ray,
            1.0,
            seed + 4,
            100_000,
        );
    }
    let (grid, diag) = (bumpy_grid(), diagonal_ray());
    check_curve(
        &family,
        "grid URM",
        &UnbiasedRayMarching::default(),
        &grid,
        &diag,
        1.2,
        1300,
        30_000,
    );
    check_curve(
        &family,
        "grid PS cumulative",
        &PowerSeriesCumulative::default(),
        &grid,
        &diag,
        1.2,
        1301,
        30_000,
    );
    check_curve(
        &family,
        "grid PS CMF",
        &PowerSeriesCmf::default(),
        &grid,
        &diag,
        1.2,
        1302,
        30_000,
    );
    check_curve(
        &family,
        "grid URM, control coordinate",
        &UnbiasedRayMarching::default().in_control_coordinate(),
        &grid,
        &diag,
        1.2,
        1305,
        30_000,
    );
    check_curve(
        &family,
        "grid debiased, control coordinate",
        &debiased_deep().in_control_coordinate(),
        &grid,
        &diag,
        1.2,
        1306,
        30_000,
    );
    check_curve(
        &family,
        "grid debiased",
        &debiased_deep(),
        &grid,
        &diag,
        1.2,
        1303,
        30_000,
    );
    check_curve(
        &family,
        "step URM",
        &UnbiasedRayMarching::default(),
        &step(),
        &ray,
        1.0,
        1304,
        60_000,
    );
    family.finish();
}
