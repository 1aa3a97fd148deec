//! The test statistics themselves: the normal quantiles and `erfc` against published
//! values, the Sidak thresholds, Welford's moments, the seeds, and the Sidak family
//! (`common::family::Family`): its thresholds and its count check.

mod common;

use common::family::Family;
use common::{Moments, Welford};

fn close(a: f64, b: f64, rel: f64) -> bool {
    (a - b).abs() <= rel * a.abs().max(b.abs())
}

#[test]
fn statistics_helpers_are_right() {
    // Quantiles from Python's statistics.NormalDist (Wichura's AS241, double precision).
    let quantiles = [
        (0.975, 1.959_963_984_540_053_6),
        (0.5, 0.0),
        (1e-7, -5.199_337_582_192_817),
        (0.025, -1.959_963_984_540_053_8),
        (1e-12, -7.034_483_825_301_132),
        (0.3, -0.524_400_512_708_040_7),
    ];
    for (p, x) in quantiles {
        let got = common::inverse_normal_cdf(p);
        assert!(
            (got - x).abs() <= 1e-12 * (1.0 + x.abs()),
            "Phi^-1({p}) = {got}, want {x}"
        );
    }
    // erfc from Python's math.erfc.
    let erfcs = [
        (0.5, 0.479_500_122_186_953_5),
        (2.4, 6.885_138_966_450_789e-4),
        (2.6, 2.360_344_165_293_490_8e-4),
        (3.0, 2.209_049_699_858_543_8e-5),
        (5.0, 1.537_459_794_428_035_1e-12),
        (-1.0, 1.842_700_792_949_715),
    ];
    for (x, want) in erfcs {
        let got = common::erfc(x);
        assert!(close(got, want, 1e-12), "erfc({x}) = {got}, want {want}");
    }
    // One test at alpha is the ordinary two-sided threshold; many tests need more.
    assert!((common::sidak_threshold(0.05, 1) - 1.959_963_984_540_054).abs() < 1e-12);
    let t = common::sidak_threshold(1e-3, 1000);
    let per_test = 1.0 - (1.0 - 1e-3f64).powf(1e-3);
    assert!((2.0 * common::normal_cdf(-t) - per_test).abs() < 1e-9 * per_test);

    // Welford against the two-pass formulas, on data with a large offset.
    let xs: Vec<f64> = (0..1000)
        .map(|i| 1e6 + ((i * 37) % 101) as f64 * 0.01)
        .collect();
    let mut w = Welford::new();
    xs.iter().for_each(|&x| w.push(x));
    let m = w.moments();
    let mean = xs.iter().sum::<f64>() / xs.len() as f64;
    let var = xs.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (xs.len() - 1) as f64;
    assert_eq!(m.n, 1000);
    assert!(close(m.mean, mean, 1e-15) && close(m.variance, var, 1e-9));

    // Seeds: fixed, and distinct for distinct cases.
    assert_eq!(common::seed_of("case"), common::seed_of("case"));
    assert_ne!(common::seed_of("case 1"), common::seed_of("case 2"));
}

#[test]
fn a_family_tests_at_the_sidak_level_and_counts_its_tests() {
    let f = Family::new("a family of 20", 1e-3, 20);
    // Sidak: 1 - (1 - alpha)^(1/n) per test, and the two-sided threshold at that level.
    let per = 1.0 - (1.0 - 1e-3f64).powf(1.0 / 20.0);
    assert!(close(f.per_test_alpha(), per, 1e-12));
    assert!(close(
        f.threshold(),
        common::sidak_threshold(1e-3, 20),
        1e-15
    ));
    assert!((2.0 * common::normal_cdf(-f.threshold()) - per).abs() < 1e-9 * per);
    assert!((common::normal_cdf(-f.one_sided_threshold()) - per).abs() < 1e-9 * per);
    // Wilson-Hilferty against the chi-square quantile (the chi-square(100) quantile at
    // 1 - 5e-5, 164.659 by bisection on the regularised gamma function, to 0.2%).
    let g = Family::new("one chi-square", 5e-5, 1);
    assert!(
        close(g.chi2_threshold(100.0), 164.659, 2e-3),
        "{}",
        g.chi2_threshold(100.0)
    );
    let _ = g.chi2("a small statistic", 90.0, 100.0);
    g.finish();
    for i in 0..20 {
        let z = if i % 2 == 0 { 1.0 } else { -2.5 };
        assert!(f.check(&format!("test {i}"), z, String::new).is_ok());
    }
    f.finish();
    // A NaN score fails.
    let h = Family::new("nan", 1e-3, 1);
    assert!(h.check("nan", f64::NAN, String::new).is_err());
    assert_eq!(h.failures().len(), 1);
    std::mem::forget(h);
}

#[test]
#[should_panic(expected = "ran 2 tests, planned 3")]
fn a_family_that_runs_fewer_tests_than_planned_fails() {
    let f = Family::new("short", 1e-3, 3);
    let m = Moments {
        n: 100,
        mean: 0.5,
        variance: 0.25,
    };
    let _ = f.mean("one", &m, 0.5);
    let _ = f.mean("two", &m, 0.5);
    // Dropped without finish: the drop checks the count.
}

#[test]
#[should_panic(expected = "ran 2 tests, planned 1")]
fn a_family_that_runs_more_tests_than_planned_fails() {
    let f = Family::new("long", 1e-3, 1);
    let _ = f.check("one", 0.0, String::new);
    let _ = f.check("two", 0.0, String::new);
    f.finish();
}

#[test]
#[should_panic(expected = "1 of 2 tests failed")]
fn a_family_with_a_failed_test_fails_at_the_end() {
    let f = Family::new("failing", 1e-3, 2);
    let _ = f.check("fine", 0.5, String::new);
    let _ = f.check("far", 10.0, String::new);
    f.finish();
}
