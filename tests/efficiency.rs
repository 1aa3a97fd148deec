//! The efficiency study's figures against the closed forms the issue names (item 5):
//! delta tracking's variance is `T (1 - T)` at every looseness k; ratio tracking's is
//! `T^2 (exp(integral mu^2 / mubar) - 1)` for a constant majorant `mubar`, its lookups are
//! `mubar L` in expectation, and their product falls with k toward `T^2 L integral mu^2`.
//!
//! The rows are measured by the study's own code (`examples/efficiency/study.rs`), with
//! fixed seeds; each comparison is a z-test whose standard error comes from the sample
//! (for a variance, from the sample fourth moment: `SE(s^2) = sqrt((m4 - s^4) / n)`), at an
//! alpha of 1e-3 per Sidak family (`common::Family`, one per `#[test]`).
//!
//! Also issue 7's efficiency targets for the power series and ray marching against ratio
//! tracking, per lookup, asserted on confidence bounds, and where each placement of
//! unbiased ray marching's combs wins.

// The test uses the measurement half of the study; the rest serves the example.
#[allow(dead_code)]
#[path = "../examples/efficiency/study.rs"]
mod study;

mod common;

use common::CmfRoulette;
use common::marching::{
    Stats, exact_t, lone_voxel_grid, ray_x, sample as sample_marching, series_moments, spiky_grid,
    steep_ramp,
};
use common::{Family, Path};
use nulltrack::{
    Aabb, DebiasedRayMarching, Loosened, Medium, PowerSeriesCmf, PowerSeriesCumulative, Procedural,
    RatioTracking, UnbiasedRayMarching, Vec3, reference,
};
use study::{Budget, Case, ESTIMATORS, Engine, Field, KS, Row, T_MAX};

/// Family-wise significance level of the file.
const ALPHA: f64 = 1e-3;

/// The seed of every row.
const SEED: u64 = 0x5eed_2026;

/// The study's media with a constant (single-segment) majorant, where the closed forms
/// below hold: thin-to-moderate smooth media and the spiky grid under its loose global
/// majorant.
const MEDIA: [&str; 3] = ["ramp-2", "sin2-2", "spiky-global"];

/// z-tests per medium: delta's variance and ratio's variance and lookups at each k, and one
/// for the fall of variance x lookups from the smallest to the largest k.
const TESTS_PER_MEDIUM: usize = 3 * KS.len() + 1;

/// Quadrature tolerance of the independent reference values: well above the `f32` noise
/// of the densities, where adaptive quadrature stays cheap, and far below the statistics'
/// resolution (a relative standard error of `1e-3` at best).
const TOL: f64 = 1e-7;

/// Estimates per row: as many as `2^26` lookups allow, between `2^15` and `2^19`.
const BUDGET: Budget = Budget {
    min_samples: 1 << 15,
    max_samples: 1 << 19,
    lookups: (1u64 << 26) as f64,
    events: 0.0,
    events_cost: 0.0,
    min_seconds: 0.0,
};

fn spec(name: &str) -> &'static study::Spec {
    ESTIMATORS
        .iter()
        .find(|s| s.name == name)
        .expect("the study's table has this estimator")
}

/// The medium's one majorant segment at looseness 1: its majorant and length.
fn constant_majorant(case: &Case, ray: &nulltrack::Ray) -> (f64, f64) {
    let segs: Vec<_> = match &case.field {
        Field::Ramp(m) => m.majorants(ray, T_MAX).collect(),
        Field::Sin2(m) => m.majorants(ray, T_MAX).collect(),
        Field::Grid(m) => m.majorants(ray, T_MAX).collect(),
    };
    assert_eq!(
        segs.len(),
        1,
        "{}: the closed forms here need a constant majorant",
        case.name
    );
    (
        segs[0].majorant as f64,
        (segs[0].t_max - segs[0].t_min) as f64,
    )
}

/// `integral mu^2` along the ray, by the crate's adaptive quadrature (independent of the
/// study's Gauss–Legendre rule), and the exact transmittance.
fn reference_values(case: &Case, ray: &nulltrack::Ray) -> (f64, f64) {
    fn of<M: Medium>(m: &M, ray: &nulltrack::Ray) -> (f64, f64) {
        (
            reference::integrate_segments(m, ray, T_MAX, TOL, |mu, _| mu * mu)
                .expect("integral of mu^2"),
            reference::transmittance(m, ray, T_MAX, TOL).expect("transmittance"),
        )
    }
    match &case.field {
        Field::Ramp(m) => of(m, ray),
        Field::Sin2(m) => of(m, ray),
        Field::Grid(m) => of(m, ray),
    }
}

/// A two-sided test of an equality: `|z|` within the family's threshold.
fn check_equal(family: &Family, label: String, z: f64) {
    let _ = family.check(&label, z, String::new);
}

/// A difference the data must show: `z` at least the family's (two-sided) threshold.
fn check_greater(family: &Family, label: String, z: f64) {
    let _ = family.check_significant(&label, z, String::new);
}

#[test]
fn study_figures_match_closed_forms() {
    let ray = study::study_ray().expect("the study ray");
    let cases = study::cases(&ray).expect("the study's media");
    let pool = rayon::ThreadPoolBuilder::new()
        .build()
        .expect("a thread pool");
    let runner = study::Runner {
        pool: &pool,
        engine: Engine::lanes(),
        budget: BUDGET,
        seed: SEED,
    };
    let family = Family::new(
        "study figures against closed forms",
        ALPHA,
        MEDIA.len() * TESTS_PER_MEDIUM,
    );
    let (delta, ratio) = (spec("delta"), spec("ratio"));
    for name in MEDIA {
        let case = cases
            .iter()
            .find(|c| c.name == name)
            .expect("a study medium");
        let (mubar, len) = constant_majorant(case, &ray);
        let (i2, t) = reference_values(case, &ray);
        // The study's exact answer and the crate's quadrature agree.
        assert!(
            (case.exact - t).abs() <= 1e-6 * t,
            "{name}: study T {} vs reference {t}",
            case.exact
        );
        let t2 = t * t;
        let limit = t2 * len * i2;
        let row = |spec, k| -> Row { runner.row(spec, case, k, &ray).expect("a measured row") };
        let mut products = Vec::new();
        for k in KS {
            let kb = k as f64 * mubar;
            // Delta tracking: a Bernoulli of mean T whatever the majorant.
            let d = row(delta, k);
            let exact_d = t * (1.0 - t);
            check_equal(
                &family,
                format!(
                    "{name} delta k = {k}: variance {:.6e} vs T(1-T) = {exact_d:.6e}",
                    d.stats.variance
                ),
                (d.stats.variance - exact_d) / d.stats.variance_se,
            );

            // Ratio tracking: Campbell's theorem with a constant majorant k mubar.
            let r = row(ratio, k);
            let exact_r = t2 * ((i2 / kb).exp() - 1.0);
            check_equal(
                &family,
                format!(
                    "{name} ratio k = {k}: variance {:.6e} vs T^2 (exp(I/mubar) - 1) = {exact_r:.6e}",
                    r.stats.variance
                ),
                (r.stats.variance - exact_r) / r.stats.variance_se,
            );
            let taubar = kb * len;
            check_equal(
                &family,
                format!(
                    "{name} ratio k = {k}: lookups {:.4} vs k mubar L = {taubar:.4}",
                    r.stats.mean_lookups
                ),
                (r.stats.mean_lookups - taubar) / r.stats.lookups_se,
            );
            // The study's own closed form (its Gauss–Legendre rule) is the same number.
            let study_closed = r.closed_variance.expect("ratio tracking has a closed form");
            assert!(
                (study_closed - exact_r).abs() <= 1e-5 * exact_r,
                "{name} k = {k}: study's closed form {study_closed:e} vs {exact_r:e}"
            );

            // Variance x lookups, in closed form: taubar T^2 (e^x - 1) with x = I / (k mubar),
            // the limit T^2 L I times (e^x - 1) / x >= 1, which falls to 1 as k grows.
            let closed_product = taubar * exact_r;
            assert!(
                closed_product >= limit * (1.0 - 1e-12),
                "{name} k = {k}: closed product {closed_product:e} below the limit {limit:e}"
            );
            let p = r.stats.variance * r.stats.mean_lookups;
            let se = ((r.stats.mean_lookups * r.stats.variance_se).powi(2)
                + (r.stats.variance * r.stats.lookups_se).powi(2))
            .sqrt();
            products.push((k, p, se, closed_product));
        }
        // The closed form decreases in k and ends within x = I / (64 mubar) of the limit.
        for w in products.windows(2) {
            assert!(
                w[1].3 < w[0].3,
                "{name}: closed variance x lookups not decreasing at k = {}",
                w[1].0
            );
        }
        let &(k_last, p_last, se_last, closed_last) = products.last().expect("rows");
        let x_last = i2 / (k_last as f64 * mubar);
        assert!(
            closed_last / limit - 1.0 <= x_last,
            "{name}: closed product at k = {k_last} too far from the limit"
        );
        // And the study sees the fall: variance x lookups at k = 1 above that at the largest k.
        let (_, p_first, se_first, _) = products[0];
        check_greater(
            &family,
            format!(
                "{name} ratio: variance x lookups {p_first:.6e} at k = 1 vs {p_last:.6e} at k = {k_last} (limit {limit:.6e})"
            ),
            (p_first - p_last) / (se_first * se_first + se_last * se_last).sqrt(),
        );
        eprintln!(
            "{name}: T = {t:.6}, I = {i2:.6}, variance x lookups {:?}, limit {limit:.6e}",
            products
                .iter()
                .map(|p| format!("k={}: {:.4e} (closed {:.4e})", p.0, p.1, p.3))
                .collect::<Vec<_>>()
        );
    }
    family.finish();
}

#[test]
fn measure_is_the_same_on_one_thread_and_on_three() {
    let ray = study::study_ray().expect("the study ray");
    let cases = study::cases(&ray).expect("the study's media");
    let one = study::single_thread_pool().expect("a pool");
    let three = rayon::ThreadPoolBuilder::new()
        .num_threads(3)
        .build()
        .expect("a pool");
    // Several chunks, the last one partial.
    let n = 5 * study::CHUNK / 2;
    for case in cases
        .iter()
        .filter(|c| c.name == "spiky-grid" || c.name == "sin2-0.5")
    {
        for spec in ESTIMATORS.iter() {
            let e = spec;
            let a = one
                .install(|| e.measure(Engine::lanes(), case, 4.0, &ray, n, 7))
                .expect("stats");
            let b = three
                .install(|| e.measure(Engine::lanes(), case, 4.0, &ray, n, 7))
                .expect("stats");
            assert_eq!(a, b, "{} on {}", spec.name, case.name);
            assert_eq!(a.walks, n);
        }
    }
}

/// The authors' p-series CMF roulette, replayed from their harness
/// (ZackMisso/TransmittanceEstimation, `pseries_cdf.cpp`), independently of the crate and of
/// `tests/common`: its first loop adds the Poisson CMF of the term before the one it forms
/// and stops once that reaches 0.99; the term its last pass formed is added surely, and
/// each later order `j` is reached with probability `tau / j`. Returns `P(N >= k)`.
fn harness_survival(tau: f64, k: u64) -> f64 {
    let (mut running, mut last, mut i) = (0.0f64, (-tau).exp(), 1u64);
    while running < 0.99 {
        running += last;
        last *= tau / i as f64;
        i += 1;
    }
    // Terms 0..=i-1 are sure.
    (i..=k).map(|j| tau / j as f64).product()
}

/// The p-series CMF on a homogeneous medium of optical depth `tau` under a control depth
/// `tau_c >= tau`, from its roulette's `P(N >= k)`: every factor is `X = tau_c - tau`
/// exactly, so the estimate is `V(N) = e^-tau_c sum_{j<=N} X^j / (j! P(N >= j))`, a
/// function of `N` alone; its variance is `sum_n P(N = n) (V(n) - T)^2` (no cancellation)
/// and its lookups `sum_{k>=1} P(N >= k)`, or 1 when `X = 0` (the first sample ends the
/// series). Returns (variance, lookups, mean).
fn cmf_homogeneous(tau: f64, tau_c: f64, survival: impl Fn(u64) -> f64) -> (f64, f64, f64) {
    let x = tau_c - tau;
    let t = (-tau).exp();
    let (mut var, mut lookups, mut mean) = (0.0, 0.0, 0.0);
    let (mut term, mut sum) = (1.0f64, 1.0f64);
    let mut p = survival(0);
    for n in 0u64.. {
        let next = survival(n + 1);
        let v = (-tau_c).exp() * sum;
        var += (p - next) * (v - t) * (v - t);
        mean += (p - next) * v;
        lookups += next;
        if next < 1e-60 && n > tau_c as u64 {
            break;
        }
        term *= x / (n + 1) as f64;
        sum += term / next;
        p = next;
    }
    if x == 0.0 {
        lookups = 1.0;
    }
    (var, lookups, mean)
}

/// Issue 15, from the closed forms: on a homogeneous medium (optical depths 0.1 to 8) under
/// a control of factor 1 to 16 times the density (steps of 1/32), the default p-series CMF
/// (from the crate's own `order_survival`) is at least as efficient, `1 / (variance x
/// lookups)`, as the authors' definition replayed from their harness, and as efficient to
/// rounding: it is that definition. The literal reading of the paper's description
/// (`new(0.99, 0)`, one sure term fewer) is printed for comparison, and is below it at
/// factor 4 (the 12x variance the issue measured).
#[test]
fn power_series_cmf_default_is_as_efficient_as_the_authors_definition() {
    let default = nulltrack::PowerSeriesCmf::default();
    let literal = nulltrack::PowerSeriesCmf::new(0.99, 0).unwrap();
    let mut worst = (f64::INFINITY, 0.0, 0.0);
    for tau in [0.1f64, 0.5, 1.0, 2.0, 4.0, 8.0] {
        for step in 0..=15 * 32 {
            let factor = 1.0 + step as f64 / 32.0;
            let tau_c = factor * tau;
            let (dv, dl, dm) = cmf_homogeneous(tau, tau_c, |k| default.order_survival(tau_c, k));
            let (rv, rl, rm) = cmf_homogeneous(tau, tau_c, |k| harness_survival(tau_c, k));
            let t = (-tau).exp();
            assert!(
                ((dm - t) / t).abs() < 1e-9 && ((rm - t) / t).abs() < 1e-9,
                "tau {tau} factor {factor}: means {dm} and {rm}, T = {t}"
            );
            // Variance x lookups, lower is better; a variance of 0 (factor 1) ties.
            let (d, r) = (dv * dl, rv * rl);
            assert!(
                d <= r * (1.0 + 1e-9) + 1e-300,
                "tau {tau} factor {factor}: default {d:e} against the authors' {r:e}"
            );
            if r > 0.0 && r / d < worst.0 {
                worst = (r / d, tau, factor);
            }
            if factor == 4.0 || factor == 16.0 {
                let (lv, ll, _) = cmf_homogeneous(tau, tau_c, |k| literal.order_survival(tau_c, k));
                println!(
                    "tau {tau} factor {factor}: default variance {dv:.4e} lookups {dl:.3}; literal variance x{:.3}, lookups x{:.4}, efficiency x{:.3}",
                    lv / dv,
                    ll / dl,
                    d / (lv * ll)
                );
                if tau == 1.0 && factor == 4.0 {
                    assert!(
                        d / (lv * ll) < 0.1,
                        "the literal definition at factor 4: efficiency x{}",
                        d / (lv * ll)
                    );
                }
            }
        }
    }
    println!(
        "smallest efficiency ratio default / authors: {:.12} (tau {}, factor {})",
        worst.0, worst.1, worst.2
    );
}

// ---------------------------------------------------------------------------------------
// Issue 7's efficiency targets for the power series and ray marching, against ratio
// tracking, per lookup.

/// Efficiency `1 / (variance * mean lookups)` with conservative bounds: the variance at its
/// upper and lower `z` confidence limits (the standard error of a sample variance is that of
/// the squared deviations' mean). Returns (efficiency, lower bound, upper bound); the upper
/// bound is infinite where the variance's lower limit is not positive.
fn efficiency(s: &Stats, z: f64) -> (f64, f64, f64) {
    let var = s.var();
    let mu4 = s.values.iter().map(|v| (v - s.mean).powi(4)).sum::<f64>() / s.n;
    let var_se = ((mu4 - var * var).max(0.0) / s.n).sqrt();
    let (upper, lower) = (var + z * var_se, var - z * var_se);
    let upper_eff = if lower > 0.0 {
        1.0 / (lower * s.lookups)
    } else {
        f64::INFINITY
    };
    (
        1.0 / (var * s.lookups),
        1.0 / (upper * s.lookups),
        upper_eff,
    )
}

/// The efficiency study's ramp of optical depth 5 (`ramp-5` in `examples/efficiency`):
/// `mu` from 2.5 to 7.5 across the box, as the study's ramps run from `tau/2` to `3 tau/2`.
fn study_ramp() -> Procedural<nulltrack::medium::Ramp> {
    Procedural::ramp(2.5, Vec3::new(5.0, 0.0, 0.0), Aabb::unit()).unwrap()
}

/// The efficiency of every estimator beyond the seed on `ramp` (its majorant, the maximum
/// density, as their control), relative to ratio tracking's exact efficiency with a
/// majorant twice the maximum density; printed. Returns the lower confidence bounds of the
/// ratios of unbiased ray marching, the cumulative and CMF power series and debiased ray
/// marching, and the CMF's exact ratio (from its closed-form second moment).
fn efficiency_ratios(
    family: &Family,
    label: &str,
    ramp: Procedural<nulltrack::medium::Ramp>,
    seed: u64,
) -> [f64; 5] {
    let ray = ray_x();
    let loose = Loosened::new(ramp.clone(), 2.0).unwrap();
    let t = exact_t(&ramp, &ray, 1.0);
    let rt_lookups =
        reference::integrate_segments(&loose, &ray, 1.0, 1e-9, |_, s| s.majorant as f64).unwrap();
    let rt_var = reference::ratio_second_moment(&loose, &ray, 1.0, 1e-9).unwrap() - t * t;
    let rt_eff = 1.0 / (rt_var * rt_lookups);
    let rt = sample_marching(
        Path::Scalar,
        &RatioTracking::default(),
        &loose,
        &ray,
        1.0,
        200_000,
        seed,
    );
    assert!((rt.lookups - rt_lookups).abs() < 0.01 * rt_lookups);
    println!(
        "{label}, tau = {:.2}: ratio tracking (majorant twice the maximum) efficiency {rt_eff:.4e} exact, {:.4e} measured",
        -t.ln(),
        efficiency(&rt, family.threshold()).0
    );
    let n = 200_000;
    let report = |name: &str, s: &Stats| {
        let (eff, lower, _) = efficiency(s, family.threshold());
        println!(
            "  {name:<24} var {:.4e} lookups {:>6.2} efficiency {eff:.4e}  ratio {:>7.2} (lower bound {:>7.2})",
            s.var(),
            s.lookups,
            eff / rt_eff,
            lower / rt_eff
        );
        lower / rt_eff
    };
    let urm = report(
        "unbiased ray marching",
        &sample_marching(
            Path::Scalar,
            &UnbiasedRayMarching::default(),
            &ramp,
            &ray,
            1.0,
            n,
            seed + 1,
        ),
    );
    report(
        "  plain roulette",
        &sample_marching(
            Path::Scalar,
            &UnbiasedRayMarching::plain(),
            &ramp,
            &ray,
            1.0,
            n,
            seed + 2,
        ),
    );
    let cum = report(
        "power series cumulative",
        &sample_marching(
            Path::Scalar,
            &PowerSeriesCumulative::default(),
            &ramp,
            &ray,
            1.0,
            n,
            seed + 3,
        ),
    );
    let cmf_stats = sample_marching(
        Path::Scalar,
        &PowerSeriesCmf::default(),
        &ramp,
        &ray,
        1.0,
        n,
        seed + 4,
    );
    let cmf = report("power series CMF", &cmf_stats);
    let deb = report(
        "debiased ray marching",
        &sample_marching(
            Path::Scalar,
            &DebiasedRayMarching::default(),
            &ramp,
            &ray,
            1.0,
            n,
            seed + 5,
        ),
    );
    // The CMF's N is independent of its samples, so its efficiency is known exactly.
    let (tau_c, m1, m2) = series_moments(&ramp, &ray, 1.0);
    let (_, second) = CmfRoulette::AUTHORS.moments(tau_c, m1, m2);
    let cmf_lookups = CmfRoulette::AUTHORS.lookups(tau_c);
    let cmf_exact_ratio = 1.0 / ((second - t * t) * cmf_lookups) / rt_eff;
    println!(
        "  power series CMF, exact: variance {:.4e}, lookups {cmf_lookups:.2}, ratio {cmf_exact_ratio:.2}",
        second - t * t
    );
    assert!(
        (cmf_stats.lookups - cmf_lookups).abs() < 0.01 * cmf_lookups,
        "CMF lookups {} against {cmf_lookups}",
        cmf_stats.lookups
    );
    [urm, cum, cmf, deb, cmf_exact_ratio]
}

/// Issue 7's targets, on the efficiency study's smooth thick ramp (`ramp-5`, tau = 5):
/// against ratio tracking with a majorant twice the maximum density, unbiased ray marching
/// at least 50 times as efficient per lookup, the power series at least 5 times, debiased
/// ray marching 20 times. Each target is asserted on the ratio's lower confidence bound (the
/// variance at its upper limit at the family's Sidak threshold). The steep ramp from 0
/// (tau = 5 too) is where the power series lose most of their lead; what holds there is
/// asserted. And where each placement of unbiased ray marching's combs wins, as its
/// documentation says: in length on a spiky grid under per-cell majorants, in the control
/// coordinate on a long thin ray through one dense voxel (each claim on the winner's lower
/// bound against the loser's upper bound).
#[test]
fn efficiency_targets_and_where_each_comb_placement_wins() {
    // 4 targets on ramp-5, 3 on the steep ramp, 2 placements.
    let family = Family::new("efficiency targets", ALPHA, 4 + 3 + 2);
    let [urm, cum, cmf, deb, cmf_exact_ratio] = efficiency_ratios(
        &family,
        "the study's ramp-5, mu = 2.5 + 5x",
        study_ramp(),
        1610,
    );
    let at_least = |label: &str, ratio: f64, target: f64| {
        family.check_bound(label, ratio >= target, || {
            format!("lower bound {ratio:.2}x < {target}x")
        });
    };
    at_least("ramp-5: unbiased ray marching", urm, 50.0);
    at_least("ramp-5: power series, cumulative", cum, 5.0);
    at_least("ramp-5: power series, CMF", cmf, 5.0);
    at_least("ramp-5: debiased ray marching", deb, 20.0);
    // The CMF's closed form, no sampling.
    assert!(
        cmf_exact_ratio >= 5.0,
        "power series, CMF (exact): {cmf_exact_ratio:.2}x"
    );

    // From density 0, the series' factors X = tau_c (1 - mu / mubar) spread over
    // [0, tau_c] instead of [0, tau_c / 3]: the power series keep only about 4x
    // (cumulative) and 2x (CMF, exactly 1.85x with the authors' sure terms 0..=Q+1, 1.94x
    // with 0..=Q: no sampling can fix it at this control).
    let [urm, cum, cmf, _, cmf_exact_ratio] =
        efficiency_ratios(&family, "steep ramp mu = 10x", steep_ramp(), 1600);
    at_least("steep ramp: unbiased ray marching", urm, 50.0);
    family.check_bound("steep ramp: power series, cumulative", cum > 1.0, || {
        format!("lower bound {cum:.2}x <= 1x")
    });
    family.check_bound("steep ramp: power series, CMF", cmf > 1.0, || {
        format!("lower bound {cmf:.2}x <= 1x")
    });
    assert!(
        (1.84..1.86).contains(&cmf_exact_ratio),
        "CMF exact ratio on the steep ramp {cmf_exact_ratio}"
    );

    // Where each placement wins: efficiency (lower, upper bound) of both placements.
    let z = family.threshold();
    let placements = |grid: &nulltrack::VoxelGrid, ray: &nulltrack::Ray, t_max: f32, seed| {
        let by_length = nulltrack::UnbiasedRayMarching::default();
        let n = 20_000;
        let l = sample_marching(Path::Scalar, &by_length, grid, ray, t_max, n, seed);
        let c = sample_marching(
            Path::Scalar,
            &by_length.in_control_coordinate(),
            grid,
            ray,
            t_max,
            n,
            seed + 1,
        );
        (efficiency(&l, z), efficiency(&c, z))
    };
    let (length, control) = placements(&spiky_grid(), &ray_x(), 2.0, 1701);
    family.check_bound(
        "spiky grid, cell majorants: length combs beat control-coordinate combs",
        length.1 > control.2,
        || format!("length {length:?}, control coordinate {control:?}"),
    );
    let long =
        nulltrack::Ray::new(nulltrack::Vec3::new(0.0, 0.5, 0.5), nulltrack::Vec3::X).unwrap();
    let (length, control) = placements(&lone_voxel_grid(), &long, f32::INFINITY, 1711);
    family.check_bound(
        "long thin ray, one dense voxel: control-coordinate combs beat length combs",
        control.1 > length.2,
        || format!("length {length:?}, control coordinate {control:?}"),
    );
    family.finish();
}
