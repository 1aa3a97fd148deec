//! The one Sidak family every statistical test goes through.
//!
//! A [`Family`] is the set of tests of one `#[test]` function: it is made with its name, its
//! family-wise false-alarm probability `alpha` and the number `n` of tests it will run,
//! each test runs at Sidak's per-test level `1 - (1 - alpha)^(1/n)`, and when the family
//! ends ([`Family::finish`], or its drop) it checks that exactly `n` tests were run and that
//! none failed. A count written down once and checked at the end cannot drift from the
//! loops that run the tests: a loop that runs one case more or less fails the test.
//!
//! Each family is its own correction: the families of one test binary run in parallel
//! threads, and one function's tests are all its own family needs to know. A file whose
//! families all use [`ALPHA`](super::ALPHA) has a false-alarm probability of at most
//! `families * ALPHA`.

use super::{Moments, inverse_normal_cdf, sidak_threshold, z_score, z_score_two};
use std::sync::Mutex;

/// The tests of one `#[test]` function under one Sidak correction; see the module's
/// documentation.
#[derive(Debug)]
pub struct Family {
    name: String,
    alpha: f64,
    planned: usize,
    threshold: f64,
    state: Mutex<State>,
}

#[derive(Debug, Default)]
struct State {
    done: usize,
    max_z: f64,
    worst: String,
    failures: Vec<String>,
    finished: bool,
}

impl Family {
    /// The family `name` of exactly `n_tests` tests at family-wise false-alarm probability
    /// `alpha`.
    pub fn new(name: impl Into<String>, alpha: f64, n_tests: usize) -> Family {
        let name = name.into();
        assert!(n_tests >= 1, "{name}: a family of no tests");
        assert!(alpha > 0.0 && alpha < 1.0, "{name}: alpha {alpha}");
        Family {
            threshold: sidak_threshold(alpha, n_tests),
            name,
            alpha,
            planned: n_tests,
            state: Mutex::new(State::default()),
        }
    }

    /// The family's name.
    pub fn name(&self) -> &str {
        &self.name
    }

    /// The number of tests the family must run.
    pub fn planned(&self) -> usize {
        self.planned
    }

    /// Each test's false-alarm probability: `1 - (1 - alpha)^(1/n)`.
    pub fn per_test_alpha(&self) -> f64 {
        -((-self.alpha).ln_1p() / self.planned as f64).exp_m1()
    }

    /// The two-sided threshold on |z| of each test.
    pub fn threshold(&self) -> f64 {
        self.threshold
    }

    /// The one-sided threshold on z of each test.
    pub fn one_sided_threshold(&self) -> f64 {
        -inverse_normal_cdf(self.per_test_alpha())
    }

    /// The upper critical value of a chi-square test with `dof` degrees of freedom at the
    /// per-test level (Wilson and Hilferty's cube-root normal approximation, relative error
    /// well below 1% for `dof >= 30`).
    pub fn chi2_threshold(&self, dof: f64) -> f64 {
        let z = self.one_sided_threshold();
        let h = 2.0 / (9.0 * dof);
        dof * (1.0 - h + z * h.sqrt()).powi(3)
    }

    /// Record one test that passed when `pass`; `message` describes a failure.
    fn record(&self, label: &str, score: f64, pass: bool, message: impl FnOnce() -> String) {
        let mut s = self.state.lock().unwrap_or_else(|e| e.into_inner());
        s.done += 1;
        if score > s.max_z || s.worst.is_empty() {
            s.max_z = s.max_z.max(score);
            s.worst = label.to_string();
        }
        if !pass {
            let m = message();
            s.failures.push(m);
        }
    }

    /// Two-sided test of a z-score (NaN fails); `detail` describes a failure.
    pub fn check(
        &self,
        label: &str,
        z: f64,
        detail: impl FnOnce() -> String,
    ) -> Result<f64, String> {
        let az = if z.is_nan() { f64::INFINITY } else { z.abs() };
        let t = self.threshold;
        let message = || {
            format!(
                "{}: {label}: |z| = {az:.3} > {t:.3} ({})",
                self.name,
                detail()
            )
        };
        if az <= t {
            self.record(label, az, true, String::new);
            Ok(z)
        } else {
            let m = message();
            self.record(label, az, false, || m.clone());
            Err(m)
        }
    }

    /// One-sided test that `z` is not above the one-sided threshold (NaN fails): for a
    /// claim `a > b` tested as `z = (b - a) / se`.
    pub fn check_upper(
        &self,
        label: &str,
        z: f64,
        detail: impl FnOnce() -> String,
    ) -> Result<f64, String> {
        let t = self.one_sided_threshold();
        let zz = if z.is_nan() { f64::INFINITY } else { z };
        if zz <= t {
            self.record(label, zz.max(0.0), true, String::new);
            Ok(z)
        } else {
            let m = format!(
                "{}: {label}: z = {zz:.3} > {t:.3} ({})",
                self.name,
                detail()
            );
            self.record(label, zz, false, || m.clone());
            Err(m)
        }
    }

    /// A difference the data must show: `z` must reach the two-sided threshold (NaN fails).
    /// (The two-sided threshold is above the one-sided one: the conservative choice.)
    pub fn check_significant(
        &self,
        label: &str,
        z: f64,
        detail: impl FnOnce() -> String,
    ) -> Result<f64, String> {
        let t = self.threshold;
        if z >= t {
            self.record(label, 0.0, true, String::new);
            Ok(z)
        } else {
            let m = format!(
                "{}: {label}: z = {z:.3}, needs at least {t:.3} ({})",
                self.name,
                detail()
            );
            self.record(label, 0.0, false, || m.clone());
            Err(m)
        }
    }

    /// A claim checked on a confidence bound built with this family's [`threshold`]
    /// (`holds` says whether the bound is on the right side); `detail` describes a failure.
    ///
    /// [`threshold`]: Self::threshold
    pub fn check_bound(&self, label: &str, holds: bool, detail: impl FnOnce() -> String) {
        let m = || format!("{}: {label}: {}", self.name, detail());
        self.record(label, 0.0, holds, m);
    }

    /// Chi-square test of `statistic` with `dof` degrees of freedom, upper tail.
    pub fn chi2(&self, label: &str, statistic: f64, dof: f64) -> Result<f64, String> {
        let t = self.chi2_threshold(dof);
        // For the report, the statistic as a normal deviate (Wilson-Hilferty).
        let h = 2.0 / (9.0 * dof);
        let z = ((statistic / dof).cbrt() - (1.0 - h)) / h.sqrt();
        let pass = statistic <= t; // NaN fails
        let m = || {
            format!(
                "{}: {label}: chi2 = {statistic:.2} > {t:.2} ({dof} dof)",
                self.name
            )
        };
        if pass {
            self.record(label, z.max(0.0), true, String::new);
            Ok(statistic)
        } else {
            let m = m();
            self.record(label, z, false, || m.clone());
            Err(m)
        }
    }

    /// z-test of a sample mean against `exact`, sigma from the sample variance.
    pub fn mean(&self, label: &str, m: &Moments, exact: f64) -> Result<f64, String> {
        let z = z_score(m, exact);
        self.check(label, z, || {
            format!(
                "mean {:.7} exact {exact:.7} diff {:.3e} se {:.3e} n {}",
                m.mean,
                m.mean - exact,
                m.std_error(),
                m.n
            )
        })
    }

    /// z-test of the difference of two independent sample means against 0.
    pub fn equal(&self, label: &str, a: &Moments, b: &Moments) -> Result<f64, String> {
        let z = z_score_two(a, b);
        self.check(label, z, || {
            format!(
                "means {:.7} and {:.7}, se {:.3e} and {:.3e}, n {} and {}",
                a.mean,
                b.mean,
                a.std_error(),
                b.std_error(),
                a.n,
                b.n
            )
        })
    }

    /// The failures so far.
    pub fn failures(&self) -> Vec<String> {
        self.state
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .failures
            .clone()
    }

    /// End the family: panic if a test failed or if it did not run exactly the planned
    /// number. Called by the drop when not called before.
    pub fn finish(&self) {
        let mut s = self.state.lock().unwrap_or_else(|e| e.into_inner());
        if s.finished {
            return;
        }
        s.finished = true;
        // Shown with --nocapture, and in the output of a failing test.
        eprintln!(
            "{}: {} tests at alpha {}, max score {:.3} ({}), threshold |z| {:.3}",
            self.name, s.done, self.alpha, s.max_z, s.worst, self.threshold
        );
        assert!(
            s.failures.is_empty(),
            "{}: {} of {} tests failed:\n{}",
            self.name,
            s.failures.len(),
            s.done,
            s.failures.join("\n")
        );
        assert_eq!(
            s.done, self.planned,
            "{}: ran {} tests, planned {}: the count and the loops disagree",
            self.name, s.done, self.planned
        );
    }
}

impl Drop for Family {
    fn drop(&mut self) {
        if !std::thread::panicking() {
            self.finish();
        }
    }
}
