//! The study's tables: every row as CSV and JSON, and the k = 16 summaries as Markdown.

use std::fmt::Write as _;

use crate::study::{Case, ESTIMATORS, Family, Row};

/// The CSV columns, in order.
pub const COLUMNS: [&str; 27] = [
    "medium",
    "estimator",
    "k",
    "samples",
    "clean",
    "exact",
    "mean",
    "std_error",
    "z",
    "variance",
    "variance_se",
    "closed_variance",
    "variance_z",
    "fourth_moment",
    "lookups",
    "lookups_se",
    "collisions",
    "violations",
    "failed",
    "seconds",
    "runs",
    "ns_per_estimate",
    "efficiency_lookups",
    "efficiency_time",
    "variance_x_lookups",
    "variance_x_ns",
    "effective_samples",
];

/// A row's values in [`COLUMNS`]' order; numbers as JSON numbers or `None` (not finite or
/// not known).
fn values(r: &Row) -> Vec<Value> {
    let s = &r.stats;
    let ns = r.time_per_estimate() * 1e9;
    vec![
        Value::Str(r.medium.to_string()),
        Value::Str(r.estimator.to_string()),
        Value::Num(r.k as f64),
        Value::Int(s.walks),
        Value::Int(s.clean),
        Value::Num(r.exact),
        Value::Num(s.mean),
        Value::Num(s.std_error),
        Value::Num(r.z()),
        Value::Num(s.variance),
        Value::Num(s.variance_se),
        r.closed_variance.map_or(Value::Missing, Value::Num),
        r.variance_z().map_or(Value::Missing, Value::Num),
        Value::Num(s.m4),
        Value::Num(s.mean_lookups),
        Value::Num(s.lookups_se),
        Value::Num(s.mean_collisions),
        Value::Int(s.violations),
        Value::Int(s.failed),
        Value::Num(r.seconds),
        Value::Int(r.runs as u64),
        Value::Num(ns),
        Value::Num(r.efficiency_lookups()),
        Value::Num(r.efficiency_time()),
        Value::Num(s.variance * s.mean_lookups),
        Value::Num(s.variance * ns),
        Value::Num(r.effective_samples()),
    ]
}

enum Value {
    Str(String),
    Num(f64),
    Int(u64),
    Missing,
}

impl Value {
    fn csv(&self) -> String {
        match self {
            Value::Str(s) => s.clone(),
            Value::Num(x) if x.is_finite() => format!("{x:e}"),
            Value::Num(x) => format!("{x}"),
            Value::Int(i) => i.to_string(),
            Value::Missing => String::new(),
        }
    }

    fn json(&self) -> String {
        match self {
            Value::Str(s) => format!("\"{}\"", s.replace('\\', "\\\\").replace('"', "\\\"")),
            Value::Num(x) if x.is_finite() => format!("{x:e}"),
            Value::Int(i) => i.to_string(),
            Value::Num(_) | Value::Missing => "null".to_string(),
        }
    }
}

/// Every row, one per line, with a header.
pub fn csv(rows: &[Row]) -> String {
    let mut out = COLUMNS.join(",");
    out.push('\n');
    for r in rows {
        let line: Vec<String> = values(r).iter().map(Value::csv).collect();
        out.push_str(&line.join(","));
        out.push('\n');
    }
    out
}

/// The run's settings and every row, as one JSON object (non-finite numbers are `null`).
pub fn json(settings: &[(&str, String)], rows: &[Row]) -> String {
    let mut out = String::from("{\n");
    for (key, value) in settings {
        let _ = writeln!(out, "  \"{key}\": {value},");
    }
    out.push_str("  \"rows\": [\n");
    for (i, r) in rows.iter().enumerate() {
        let fields: Vec<String> = COLUMNS
            .iter()
            .zip(values(r))
            .map(|(c, v)| format!("\"{c}\": {}", v.json()))
            .collect();
        let _ = writeln!(
            out,
            "    {{{}}}{}",
            fields.join(", "),
            if i + 1 < rows.len() { "," } else { "" }
        );
    }
    out.push_str("  ]\n}\n");
    out
}

/// The best estimator on one medium at one k by one efficiency, against delta tracking.
#[derive(Clone, Debug)]
pub struct Best {
    /// The medium.
    pub medium: &'static str,
    /// Delta tracking's efficiency.
    pub delta: f64,
    /// The best estimator and its efficiency.
    pub best: (&'static str, f64),
}

impl Best {
    /// Best over delta.
    pub fn ratio(&self) -> f64 {
        self.best.1 / self.delta
    }
}

/// The best estimator by `eff` on each medium at `k`, among the rows `ok` accepts.
pub fn best_at(
    cases: &[Case],
    rows: &[Row],
    k: f32,
    eff: impl Fn(&Row) -> f64,
    ok: impl Fn(&Row) -> bool,
) -> Vec<Best> {
    cases
        .iter()
        .filter_map(|c| {
            let at: Vec<&Row> = rows
                .iter()
                .filter(|r| r.medium == c.name && r.k == k)
                .collect();
            let delta = at.iter().find(|r| r.estimator == "delta").map(|r| eff(r))?;
            let best = at
                .iter()
                .filter(|r| ok(r) && eff(r).is_finite())
                .max_by(|a, b| eff(a).total_cmp(&eff(b)))
                .map(|r| (r.estimator, eff(r)))?;
            Some(Best {
                medium: c.name,
                delta,
                best,
            })
        })
        .collect()
}

/// The Markdown table of the best estimators by both efficiencies.
pub fn best_table(by_lookups: &[Best], by_time: &[Best], k: f32) -> String {
    let mut out = format!(
        "| medium | best per lookup (k = {k}) | ratio to delta | best per second (k = {k}) | ratio to delta |\n|---|---|---:|---|---:|\n"
    );
    for (l, t) in by_lookups.iter().zip(by_time) {
        let _ = writeln!(
            out,
            "| {} | {} | {:.3} | {} | {:.3} |",
            l.medium,
            l.best.0,
            l.ratio(),
            t.best.0,
            t.ratio()
        );
    }
    out
}

/// The Markdown table of every estimator's efficiency relative to delta tracking's at `k`,
/// estimators down, media across.
pub fn relative_table(cases: &[Case], rows: &[Row], k: f32, eff: impl Fn(&Row) -> f64) -> String {
    let mut out = String::from("| estimator |");
    for c in cases {
        let _ = write!(out, " {} |", c.name);
    }
    out.push_str("\n|---|");
    out.push_str(&"---:|".repeat(cases.len()));
    out.push('\n');
    for spec in ESTIMATORS.iter() {
        let _ = write!(out, "| {} |", spec.name);
        for c in cases {
            let find = |name: &str| {
                rows.iter()
                    .find(|r| r.medium == c.name && r.k == k && r.estimator == name)
            };
            match (find(spec.name), find("delta")) {
                (Some(r), Some(d)) => {
                    let _ = write!(out, " {} |", fmt_ratio(eff(r) / eff(d)));
                }
                _ => out.push_str(" |"),
            }
        }
        out.push('\n');
    }
    out
}

/// The Markdown table of the series estimators' efficiency at each of `ks` relative to
/// ratio tracking's at `base_k` on the same medium (estimator and k down, media across), or
/// `None` if the run has no ratio-tracking row at `base_k`.
pub fn against_ratio_table(
    cases: &[Case],
    rows: &[Row],
    base_k: f32,
    ks: &[f32],
    eff: impl Fn(&Row) -> f64,
) -> Option<String> {
    let find = |medium: &str, name: &str, k: f32| {
        rows.iter()
            .find(|r| r.medium == medium && r.k == k && r.estimator == name)
    };
    if !cases
        .iter()
        .any(|c| find(c.name, "ratio", base_k).is_some())
    {
        return None;
    }
    let mut out = String::from("| estimator | k |");
    for c in cases {
        let _ = write!(out, " {} |", c.name);
    }
    out.push_str("\n|---|---:|");
    out.push_str(&"---:|".repeat(cases.len()));
    out.push('\n');
    for spec in ESTIMATORS.iter().filter(|s| s.family == Family::Series) {
        for &k in ks {
            let _ = write!(out, "| {} | {k} |", spec.name);
            for c in cases {
                match (find(c.name, spec.name, k), find(c.name, "ratio", base_k)) {
                    (Some(r), Some(b)) => {
                        let _ = write!(out, " {} |", fmt_ratio(eff(r) / eff(b)));
                    }
                    _ => out.push_str(" |"),
                }
            }
            out.push('\n');
        }
    }
    Some(out)
}

fn fmt_ratio(x: f64) -> String {
    if !x.is_finite() {
        "-".to_string()
    } else if x >= 100.0 {
        format!("{x:.0}")
    } else if x >= 10.0 {
        format!("{x:.1}")
    } else {
        format!("{x:.2}")
    }
}

/// The Markdown table of the media: optical depth, transmittance, majorant optical depth.
pub fn media_table(cases: &[Case]) -> String {
    let mut out = String::from(
        "| medium | density | tau | T | majorant depth at k = 1 |\n|---|---|---:|---:|---:|\n",
    );
    for c in cases {
        let _ = writeln!(
            out,
            "| {} | {} | {:.4} | {:.4e} | {:.3} |",
            c.name, c.title, c.tau, c.exact, c.majorant_depth
        );
    }
    out
}
