//! The study's charts (SVG): variance against cost on log-log axes, one line per estimator
//! across the looseness `k`, and efficiency against `k`.

use plotters::coord::Shift;
use plotters::prelude::*;
use std::path::Path;

use crate::study::{Case, ESTIMATORS, Family, KS, Row, Spec};
use crate::sweep::{Mode, SWEEP_KS, Subject, SweepRow};

/// Null-collision trackers are drawn with circles, the power-series and ray-marching
/// estimators with triangles.
fn is_tracker(i: usize) -> bool {
    ESTIMATORS
        .get(i)
        .is_some_and(|s| s.family == Family::Tracker)
}

/// Tableau's ten colours, one per estimator in the table's order, and two more for
/// estimators added later (past twelve, colours repeat).
const COLOURS: [RGBColor; 12] = [
    RGBColor(31, 119, 180),
    RGBColor(255, 127, 14),
    RGBColor(44, 160, 44),
    RGBColor(214, 39, 40),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
    RGBColor(227, 119, 194),
    RGBColor(127, 127, 127),
    RGBColor(188, 189, 34),
    RGBColor(23, 190, 207),
    RGBColor(0, 0, 0),
    RGBColor(174, 128, 0),
];

fn colour(i: usize) -> RGBColor {
    COLOURS[i % COLOURS.len()]
}

fn err(e: impl std::fmt::Display) -> String {
    e.to_string()
}

/// Which efficiency a chart shows.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Efficiency {
    /// `1 / (variance x lookups)`.
    Lookups,
    /// `1 / (variance x seconds)`.
    Time,
}

impl Efficiency {
    fn of(self, r: &Row) -> f64 {
        match self {
            Efficiency::Lookups => r.efficiency_lookups(),
            Efficiency::Time => r.efficiency_time(),
        }
    }

    fn axis(self) -> &'static str {
        match self {
            Efficiency::Lookups => "1 / (variance x lookups per estimate)",
            Efficiency::Time => "1 / (variance x seconds per estimate)",
        }
    }
}

/// How much a panel says about each point.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Labels {
    /// Every point labelled with its k.
    All,
    /// Only the ends of each line (k = 1 and the largest k).
    Ends,
}

/// One estimator's points on a medium, in increasing k: `(k, x, y)`, finite and positive.
fn series(
    rows: &[Row],
    medium: &str,
    estimator: &str,
    xy: impl Fn(&Row) -> (f64, f64),
) -> Vec<(f32, f64, f64)> {
    let mut pts: Vec<(f32, f64, f64)> = rows
        .iter()
        .filter(|r| r.medium == medium && r.estimator == estimator)
        .map(|r| {
            let (x, y) = xy(r);
            (r.k, x, y)
        })
        .filter(|&(_, x, y)| x.is_finite() && y.is_finite() && x > 0.0 && y > 0.0)
        .collect();
    pts.sort_by(|a, b| a.0.total_cmp(&b.0));
    pts
}

/// A log range covering `values` with a margin (a decade when there is nothing to cover).
fn log_range(values: impl Iterator<Item = f64>, pad: f64) -> (f64, f64) {
    let (lo, hi) = values
        .filter(|v| v.is_finite() && *v > 0.0)
        .fold((f64::INFINITY, 0.0f64), |(lo, hi), v| {
            (lo.min(v), hi.max(v))
        });
    if hi <= 0.0 {
        return (1e-3, 1.0);
    }
    let (lo, hi) = if hi / lo < 10.0 {
        let mid = (lo * hi).sqrt();
        (mid / 10f64.sqrt(), mid * 10f64.sqrt())
    } else {
        (lo, hi)
    };
    (lo / pad, hi * pad)
}

/// `1e-3`-style labels for the powers of ten, plain numbers in between.
fn sci(v: &f64) -> String {
    let e = v.log10();
    if (e - e.round()).abs() < 1e-9 {
        let e = e.round() as i32;
        if (-2..=3).contains(&e) {
            format!("{}", 10f64.powi(e))
        } else {
            format!("1e{e}")
        }
    } else if *v >= 1.0 && *v < 1e4 {
        format!("{v:.0}")
    } else {
        format!("{v:.1e}")
    }
}

fn marker<DB: DrawingBackend, X: Ranged<ValueType = f64>, Y: Ranged<ValueType = f64>>(
    chart: &mut ChartContext<'_, DB, Cartesian2d<X, Y>>,
    i: usize,
    pts: &[(f64, f64)],
) -> Result<(), String>
where
    DB::ErrorType: 'static,
{
    let c = colour(i);
    if is_tracker(i) {
        chart
            .draw_series(pts.iter().map(|&p| Circle::new(p, 3, c.filled())))
            .map_err(err)?;
    } else {
        chart
            .draw_series(pts.iter().map(|&p| TriangleMarker::new(p, 4, c.filled())))
            .map_err(err)?;
    }
    Ok(())
}

/// Variance against mean lookups per estimate (log-log) on one medium: one line per
/// estimator across k, thin grey lines of equal `1 / (variance x lookups)` a decade apart.
pub fn variance_cost_panel<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    case: &Case,
    rows: &[Row],
    labels: Labels,
    font: u32,
) -> Result<(), String>
where
    DB::ErrorType: 'static,
{
    let all: Vec<Vec<(f32, f64, f64)>> = ESTIMATORS
        .iter()
        .map(|s| {
            series(rows, case.name, s.name, |r| {
                (r.stats.mean_lookups, r.stats.variance)
            })
        })
        .collect();
    let (x0, x1) = log_range(all.iter().flatten().map(|p| p.1), 1.6);
    let (y0, y1) = log_range(all.iter().flatten().map(|p| p.2), 2.0);
    let mut chart = ChartBuilder::on(area)
        .caption(&case.title, ("sans-serif", font + 3))
        .margin(8)
        .x_label_area_size(font * 3)
        .y_label_area_size(font * 4 + 6)
        .build_cartesian_2d((x0..x1).log_scale(), (y0..y1).log_scale())
        .map_err(err)?;
    chart
        .configure_mesh()
        .x_max_light_lines(0)
        .y_max_light_lines(0)
        .bold_line_style(RGBColor(225, 225, 225))
        .x_desc("density lookups per estimate")
        .y_desc("variance of one estimate")
        .x_label_formatter(&sci)
        .y_label_formatter(&sci)
        .label_style(("sans-serif", font))
        .axis_desc_style(("sans-serif", font))
        .draw()
        .map_err(err)?;
    // Equal efficiency: variance x lookups = 10^j.
    let grey = RGBColor(200, 200, 200);
    let (j0, j1) = (
        (x0 * y0).log10().floor() as i32,
        (x1 * y1).log10().ceil() as i32,
    );
    for j in j0..=j1 {
        let c = 10f64.powi(j);
        let (a, b) = (x0.max(c / y1), x1.min(c / y0));
        if a < b {
            // A straight line on log-log axes: two points (dashes would cost an element each).
            chart
                .draw_series(LineSeries::new(
                    [(a, c / a), (b, c / b)],
                    grey.stroke_width(1),
                ))
                .map_err(err)?;
        }
    }
    for (i, pts) in all.iter().enumerate() {
        let c = colour(i);
        let xy: Vec<(f64, f64)> = pts.iter().map(|p| (p.1, p.2)).collect();
        chart
            .draw_series(LineSeries::new(xy.clone(), c.stroke_width(2)))
            .map_err(err)?;
        marker(&mut chart, i, &xy)?;
        let last = pts.len().saturating_sub(1);
        for (j, p) in pts.iter().enumerate() {
            if labels == Labels::Ends && j != 0 && j != last {
                continue;
            }
            chart
                .draw_series(std::iter::once(Text::new(
                    format!("{}", p.0),
                    (p.1, p.2),
                    ("sans-serif", font.saturating_sub(2).max(8))
                        .into_font()
                        .color(&c)
                        .pos(plotters::style::text_anchor::Pos::new(
                            plotters::style::text_anchor::HPos::Left,
                            plotters::style::text_anchor::VPos::Bottom,
                        )),
                )))
                .map_err(err)?;
        }
    }
    Ok(())
}

/// Efficiency against k (log-log) on one medium, one line per estimator.
pub fn efficiency_panel<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    caption: &str,
    case: &Case,
    rows: &[Row],
    which: Efficiency,
    font: u32,
) -> Result<(), String>
where
    DB::ErrorType: 'static,
{
    let all: Vec<Vec<(f32, f64, f64)>> = ESTIMATORS
        .iter()
        .map(|s| series(rows, case.name, s.name, |r| (r.k as f64, which.of(r))))
        .collect();
    let ks: Vec<f64> = KS.iter().map(|&k| k as f64).collect();
    let (y0, y1) = log_range(all.iter().flatten().map(|p| p.2), 2.0);
    let mut chart = ChartBuilder::on(area)
        .caption(caption, ("sans-serif", font + 3))
        .margin(8)
        .x_label_area_size(font * 3)
        .y_label_area_size(font * 4 + 6)
        .build_cartesian_2d(
            (0.8f64..(ks.last().copied().unwrap_or(64.0) * 1.25))
                .log_scale()
                .with_key_points(ks),
            (y0..y1).log_scale(),
        )
        .map_err(err)?;
    chart
        .configure_mesh()
        .x_max_light_lines(0)
        .y_max_light_lines(0)
        .bold_line_style(RGBColor(225, 225, 225))
        .x_desc("majorant looseness k")
        .y_desc(which.axis())
        .x_label_formatter(&|v| format!("{v}"))
        .y_label_formatter(&sci)
        .label_style(("sans-serif", font))
        .axis_desc_style(("sans-serif", font))
        .draw()
        .map_err(err)?;
    for (i, pts) in all.iter().enumerate() {
        let xy: Vec<(f64, f64)> = pts.iter().map(|p| (p.1, p.2)).collect();
        chart
            .draw_series(LineSeries::new(xy.clone(), colour(i).stroke_width(2)))
            .map_err(err)?;
        marker(&mut chart, i, &xy)?;
    }
    Ok(())
}

/// The estimators' colours and names, one per line, in `area`.
pub fn legend<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    font: u32,
    note: &[&str],
) -> Result<(), String>
where
    DB::ErrorType: 'static,
{
    let step = (font as i32 * 2).max(16);
    let mut y = step;
    for (i, spec) in ESTIMATORS.iter().enumerate() {
        let c = colour(i);
        area.draw(&PathElement::new(vec![(6, y), (34, y)], c.stroke_width(2)))
            .map_err(err)?;
        if is_tracker(i) {
            area.draw(&Circle::new((20, y), 3, c.filled()))
                .map_err(err)?;
        } else {
            area.draw(&TriangleMarker::new((20, y), 4, c.filled()))
                .map_err(err)?;
        }
        area.draw(&Text::new(
            spec.title,
            (42, y - font as i32 / 2 - 1),
            ("sans-serif", font).into_font().color(&BLACK),
        ))
        .map_err(err)?;
        y += step;
    }
    y += step / 2;
    for line in note {
        area.draw(&Text::new(
            *line,
            (6, y),
            ("sans-serif", font.saturating_sub(1).max(8))
                .into_font()
                .color(&RGBColor(90, 90, 90)),
        ))
        .map_err(err)?;
        y += step * 3 / 4;
    }
    Ok(())
}

const VARIANCE_NOTE: [&str; 4] = [
    "Lines run across k = 1 ... 64 (labels).",
    "Lower left is better; the thin grey",
    "lines are equal 1/(variance x lookups),",
    "a decade apart.",
];

/// Variance against cost on one medium, with a legend: `variance_cost_<medium>.svg`.
pub fn variance_cost_chart(path: &Path, case: &Case, rows: &[Row]) -> Result<(), String> {
    let root = SVGBackend::new(path, (1100, 720)).into_drawing_area();
    root.fill(&WHITE).map_err(err)?;
    let (left, right) = root.split_horizontally(820);
    variance_cost_panel(&left, case, rows, Labels::All, 14)?;
    legend(&right.margin(40, 0, 0, 0), 14, &VARIANCE_NOTE)?;
    root.present().map_err(err)
}

/// Both efficiencies against k on one medium, with a legend: `efficiency_<medium>.svg`.
pub fn efficiency_chart(path: &Path, case: &Case, rows: &[Row]) -> Result<(), String> {
    let root = SVGBackend::new(path, (1400, 560)).into_drawing_area();
    root.fill(&WHITE).map_err(err)?;
    let root = root
        .titled(
            &format!("Efficiency against majorant looseness: {}", case.title),
            ("sans-serif", 18),
        )
        .map_err(err)?;
    let (charts, right) = root.split_horizontally(1140);
    let (a, b) = charts.split_horizontally(570);
    efficiency_panel(&a, "per lookup", case, rows, Efficiency::Lookups, 13)?;
    efficiency_panel(
        &b,
        "per second (one core)",
        case,
        rows,
        Efficiency::Time,
        13,
    )?;
    legend(&right.margin(30, 0, 0, 0), 13, &["Higher is better."])?;
    root.present().map_err(err)
}

/// Variance against cost on every medium, one panel each, with a shared legend.
pub fn variance_cost_overview(path: &Path, cases: &[Case], rows: &[Row]) -> Result<(), String> {
    let cols = 3usize;
    let rows_n = cases.len().div_ceil(cols).max(1);
    let root = SVGBackend::new(path, (1720, 440 * rows_n as u32 + 40)).into_drawing_area();
    root.fill(&WHITE).map_err(err)?;
    let root = root
        .titled(
            "Variance against cost, one line per estimator across majorant looseness k = 1 ... 64",
            ("sans-serif", 20),
        )
        .map_err(err)?;
    let (grid, right) = root.split_horizontally(1460);
    for (area, case) in grid.split_evenly((rows_n, cols)).iter().zip(cases) {
        variance_cost_panel(area, case, rows, Labels::Ends, 11)?;
    }
    legend(
        &right.margin(30, 0, 0, 0),
        12,
        &[
            "Labels: k at the ends",
            "of each line. Lower left",
            "is better; thin grey lines:",
            "equal 1/(variance x lookups)",
            "a decade apart.",
        ],
    )?;
    root.present().map_err(err)
}

/// One efficiency against k on every medium, one panel each, with a shared legend.
pub fn efficiency_overview(
    path: &Path,
    cases: &[Case],
    rows: &[Row],
    which: Efficiency,
) -> Result<(), String> {
    let cols = 3usize;
    let rows_n = cases.len().div_ceil(cols).max(1);
    let root = SVGBackend::new(path, (1720, 400 * rows_n as u32 + 40)).into_drawing_area();
    root.fill(&WHITE).map_err(err)?;
    let title = match which {
        Efficiency::Lookups => {
            "Efficiency per lookup, 1/(variance x lookups), against majorant looseness k"
        }
        Efficiency::Time => {
            "Efficiency per second, 1/(variance x time on one core), against majorant looseness k"
        }
    };
    let root = root.titled(title, ("sans-serif", 20)).map_err(err)?;
    let (grid, right) = root.split_horizontally(1460);
    for (area, case) in grid.split_evenly((rows_n, cols)).iter().zip(cases) {
        efficiency_panel(area, &case.title, case, rows, which, 11)?;
    }
    legend(&right.margin(30, 0, 0, 0), 12, &["Higher is better."])?;
    root.present().map_err(err)
}

/// The majorant sweep on one grid and one kind of rays: one panel per estimator, the
/// efficiency `eff` of each hand-picked structure against k (one line each), relative to
/// the best hand-picked configuration of that estimator, and the `Default`'s as a dashed
/// black line; the thin red line is issue 12's target, 0.8.
pub fn sweep_chart(
    path: &Path,
    subject: &Subject,
    rows: &[SweepRow],
    specs: &[&Spec],
    mode: Mode,
    which: Efficiency,
    eff: fn(&SweepRow) -> f64,
) -> Result<(), String> {
    let cols = 5usize;
    let rows_n = specs.len().div_ceil(cols).max(1);
    let root = SVGBackend::new(path, (1720, 380 * rows_n as u32 + 60)).into_drawing_area();
    root.fill(&WHITE).map_err(err)?;
    let what = match which {
        Efficiency::Lookups => "per lookup",
        Efficiency::Time => "per second",
    };
    let rays = match mode {
        Mode::Single => "one ray",
        Mode::Wavefront => "a wavefront of rays",
    };
    let root = root
        .titled(
            &format!(
                "Efficiency {what} relative to the best by hand, {rays}: {}",
                subject.name
            ),
            ("sans-serif", 20),
        )
        .map_err(err)?;
    let (grid, right) = root.split_horizontally(1500);
    let structures = subject.grid.structures();
    let ks: Vec<f64> = SWEEP_KS.iter().map(|&k| k as f64).collect();
    for (area, spec) in grid.split_evenly((rows_n, cols)).iter().zip(specs) {
        let mine: Vec<&SweepRow> = rows
            .iter()
            .filter(|r| {
                r.subject == subject.name && r.mode == mode && r.estimator == spec.name && r.ok()
            })
            .collect();
        let best = mine
            .iter()
            .filter(|r| !r.config.is_default())
            .map(|r| eff(r))
            .filter(|v| v.is_finite())
            .fold(0.0f64, f64::max);
        if best <= 0.0 {
            continue;
        }
        let rel = |r: &SweepRow| eff(r) / best;
        let default = mine.iter().find(|r| r.config.is_default()).map(|r| rel(r));
        let (y0, y1) = log_range(
            mine.iter().map(|r| rel(r)).chain([1.0, 0.8]).chain(default),
            1.5,
        );
        let mut chart = ChartBuilder::on(area)
            .caption(spec.name, ("sans-serif", 14))
            .margin(6)
            .x_label_area_size(30)
            .y_label_area_size(50)
            .build_cartesian_2d(
                (0.8f64..20.0).log_scale().with_key_points(ks.clone()),
                (y0..y1.min(1e6)).log_scale(),
            )
            .map_err(err)?;
        chart
            .configure_mesh()
            .x_max_light_lines(0)
            .y_max_light_lines(0)
            .bold_line_style(RGBColor(225, 225, 225))
            .x_desc("k")
            .x_label_formatter(&|v| format!("{v}"))
            .y_label_formatter(&sci)
            .label_style(("sans-serif", 11))
            .axis_desc_style(("sans-serif", 11))
            .draw()
            .map_err(err)?;
        chart
            .draw_series(LineSeries::new(
                vec![(0.8, 0.8), (20.0, 0.8)],
                RGBColor(214, 39, 40).stroke_width(1),
            ))
            .map_err(err)?;
        if let Some(d) = default {
            chart
                .draw_series(DashedLineSeries::new(
                    vec![(0.8, d), (20.0, d)],
                    6,
                    4,
                    BLACK.stroke_width(2),
                ))
                .map_err(err)?;
        }
        for (i, st) in structures.iter().enumerate() {
            let mut pts: Vec<(f64, f64)> = mine
                .iter()
                .filter(|r| r.config.structure == *st)
                .filter_map(|r| r.config.k.map(|k| (k as f64, rel(r))))
                .filter(|p| p.1.is_finite() && p.1 > 0.0)
                .collect();
            pts.sort_by(|a, b| a.0.total_cmp(&b.0));
            chart
                .draw_series(LineSeries::new(pts.clone(), colour(i).stroke_width(2)))
                .map_err(err)?;
            chart
                .draw_series(pts.iter().map(|&p| Circle::new(p, 3, colour(i).filled())))
                .map_err(err)?;
        }
    }
    // The legend: one line per structure, the Default, the target.
    let right = right.margin(40, 0, 0, 0);
    let (step, font) = (24i32, 13u32);
    let mut y = step;
    let text = |area: &DrawingArea<SVGBackend, Shift>, s: &str, y: i32| {
        area.draw(&Text::new(
            s.to_string(),
            (42, y - font as i32 / 2 - 1),
            ("sans-serif", font).into_font().color(&BLACK),
        ))
        .map_err(err)
    };
    for (i, st) in structures.iter().enumerate() {
        right
            .draw(&PathElement::new(
                vec![(6, y), (34, y)],
                colour(i).stroke_width(2),
            ))
            .map_err(err)?;
        text(&right, &subject.grid.label(*st), y)?;
        y += step;
    }
    right
        .draw(&PathElement::new(
            vec![(6, y), (34, y)],
            BLACK.stroke_width(2),
        ))
        .map_err(err)?;
    text(
        &right,
        &format!("Default ({})", subject.grid.as_read_label()),
        y,
    )?;
    y += step;
    right
        .draw(&PathElement::new(
            vec![(6, y), (34, y)],
            RGBColor(214, 39, 40).stroke_width(1),
        ))
        .map_err(err)?;
    text(&right, "target 0.8", y)?;
    root.present().map_err(err)
}
