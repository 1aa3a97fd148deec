//! SVG plots of the curves: transmittance against distance, the exact curve dashed in black
//! over the estimates.

use plotters::coord::Shift;
use plotters::element::DashedPathElement;
use plotters::prelude::*;
use std::path::Path;

use crate::curves::{EstimatorCurves, Figure};

/// Colours of individual walks (Tableau's first three).
const WALK_COLOURS: [RGBColor; 3] = [
    RGBColor(31, 119, 180),
    RGBColor(255, 127, 14),
    RGBColor(44, 160, 44),
];

/// How many single walks a panel shows.
const WALKS_SHOWN: usize = 3;

/// The y range that shows `[0, 1]` and whatever the estimates reach beyond it, within a
/// sane window (a ratio-tracking weight under a majorant far below the density can reach
/// any value; the plot is clipped rather than flattened).
fn y_range<'a>(series: impl Iterator<Item = &'a [f32]>) -> (f32, f32) {
    let (mut lo, mut hi) = (0.0f32, 1.0f32);
    for s in series {
        for &v in s.iter().filter(|v| v.is_finite()) {
            lo = lo.min(v);
            hi = hi.max(v);
        }
    }
    let (lo, hi) = (lo.max(-1.5), hi.min(2.5));
    let pad = 0.04 * (hi - lo);
    (lo - pad, hi + pad)
}

/// The counts of walks whose running average is drawn: 1, 4, 16, ... and all of them.
fn average_counts(walks: usize) -> Vec<usize> {
    let mut counts = Vec::new();
    let mut n = 1;
    while n < walks {
        counts.push(n);
        n *= 4;
    }
    counts.push(walks);
    counts
}

/// A blue that darkens from `i = 0` to `i = n - 1`.
fn shade(i: usize, n: usize) -> RGBColor {
    let f = if n > 1 {
        i as f64 / (n - 1) as f64
    } else {
        1.0
    };
    let lerp = |a: f64, b: f64| (a + (b - a) * f).round() as u8;
    RGBColor(lerp(158.0, 8.0), lerp(202.0, 48.0), lerp(225.0, 107.0))
}

fn err(e: impl std::fmt::Display) -> String {
    e.to_string()
}

/// One panel: `series` as coloured lines and the exact curve dashed over them.
fn panel<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    caption: &str,
    figure: &Figure,
    series: &[(String, RGBColor, &[f32])],
    nested: bool,
) -> Result<(), String>
where
    DB::ErrorType: 'static,
{
    let t_max = figure.config.t_max;
    let (lo, hi) = y_range(series.iter().map(|s| s.2));
    let mut chart = ChartBuilder::on(area)
        .caption(caption, ("sans-serif", 18))
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(52)
        .build_cartesian_2d(0f32..t_max, lo..hi)
        .map_err(err)?;
    chart
        .configure_mesh()
        .x_desc("distance t")
        .y_desc("transmittance T(t)")
        .light_line_style(RGBColor(235, 235, 235))
        .draw()
        .map_err(err)?;
    let d = &figure.distances;
    // With `nested`, earlier series are drawn wider, so that where walks coincide (delta
    // tracking's walks all sit at 1 until their collision) each stays visible around the
    // later ones.
    let n = if nested { series.len() as u32 } else { 1 };
    for (i, (label, colour, values)) in series.iter().enumerate() {
        let colour = *colour;
        let width = if n > 1 {
            2 + 2 * (n - 1 - i as u32).min(2)
        } else {
            2
        };
        chart
            .draw_series(LineSeries::new(
                d.iter().copied().zip(values.iter().copied()),
                colour.stroke_width(width),
            ))
            .map_err(err)?
            .label(label.as_str())
            .legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 20, y)], colour.stroke_width(2))
            });
    }
    chart
        .draw_series(DashedLineSeries::new(
            d.iter()
                .copied()
                .zip(figure.exact.iter().map(|&x| x as f32)),
            8,
            5,
            BLACK.stroke_width(2),
        ))
        .map_err(err)?
        .label("exact")
        .legend(|(x, y)| {
            DashedPathElement::new(vec![(x, y), (x + 20, y)], 6, 3, BLACK.stroke_width(2))
        });
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::UpperRight)
        .background_style(WHITE.mix(0.85))
        .border_style(RGBColor(160, 160, 160))
        .label_font(("sans-serif", 14))
        .draw()
        .map_err(err)?;
    Ok(())
}

/// The first walks of `e`, as series.
fn walk_series(e: &EstimatorCurves, width: usize, walks: usize) -> Vec<(String, RGBColor, &[f32])> {
    (0..walks.min(WALKS_SHOWN))
        .map(|i| {
            (
                format!("walk {}", i + 1),
                WALK_COLOURS[i],
                &e.walks[i * width..(i + 1) * width],
            )
        })
        .collect()
}

/// The running averages of `e` over 1, 4, 16, ... and all walks, as series.
fn average_series(
    e: &EstimatorCurves,
    width: usize,
    walks: usize,
) -> Vec<(String, RGBColor, &[f32])> {
    let counts = average_counts(walks);
    counts
        .iter()
        .enumerate()
        .map(|(i, &n)| {
            (
                format!("mean of {n}"),
                shade(i, counts.len()),
                &e.averages[(n - 1) * width..n * width],
            )
        })
        .collect()
}

/// One estimator's figure: a row per `k`, with its first walks on the left and the running
/// averages converging on the exact curve on the right.
pub fn estimator_svg(path: &Path, figures: &[Figure], index: usize) -> Result<(), String> {
    let rows = figures.len();
    let root = SVGBackend::new(path, (1280, 80 + 420 * rows as u32)).into_drawing_area();
    root.fill(&WHITE).map_err(err)?;
    let first = &figures[0].estimators[index];
    let (title, body) = root.split_vertically(80);
    title
        .draw(&Text::new(
            first.spec.title.to_string(),
            (20, 14),
            ("sans-serif", 26).into_font().style(FontStyle::Bold),
        ))
        .map_err(err)?;
    title
        .draw(&Text::new(
            format!("One walk's curve: {}.", first.spec.shape),
            (20, 50),
            ("sans-serif", 15),
        ))
        .map_err(err)?;
    let panels = body.split_evenly((rows, 2));
    for (r, figure) in figures.iter().enumerate() {
        let e = &figure.estimators[index];
        let (width, walks, k) = (figure.distances.len(), figure.config.walks, figure.config.k);
        let stats = format!("{:.1} lookups per walk", e.mean_lookups);
        panel(
            &panels[2 * r],
            &format!("k = {k}: single walks ({stats})"),
            figure,
            &walk_series(e, width, walks),
            true,
        )?;
        panel(
            &panels[2 * r + 1],
            &format!("k = {k}: running average of 1 to {walks} walks"),
            figure,
            &average_series(e, width, walks),
            false,
        )?;
    }
    root.present().map_err(err)
}

/// Every estimator side by side at one `k`: its first walk and the mean of all walks.
pub fn overview_svg(path: &Path, figure: &Figure) -> Result<(), String> {
    let n = figure.estimators.len();
    let cols = n.clamp(1, 3);
    let rows = n.div_ceil(cols);
    let root =
        SVGBackend::new(path, (420 * cols as u32, 60 + 380 * rows as u32)).into_drawing_area();
    root.fill(&WHITE).map_err(err)?;
    let (title, body) = root.split_vertically(60);
    title
        .draw(&Text::new(
            format!(
                "One walk and the mean of {} walks of each estimator, {} medium, k = {}",
                figure.config.walks,
                figure.config.medium.name(),
                figure.config.k
            ),
            (20, 18),
            ("sans-serif", 22).into_font().style(FontStyle::Bold),
        ))
        .map_err(err)?;
    let panels = body.split_evenly((rows, cols));
    let width = figure.distances.len();
    let walks = figure.config.walks;
    for (e, area) in figure.estimators.iter().zip(panels.iter()) {
        let series = vec![
            ("one walk".to_string(), WALK_COLOURS[1], &e.walks[..width]),
            (
                format!("mean of {walks}"),
                shade(1, 2),
                &e.averages[(walks - 1) * width..],
            ),
        ];
        panel(area, e.spec.title, figure, &series, false)?;
    }
    root.present().map_err(err)
}
