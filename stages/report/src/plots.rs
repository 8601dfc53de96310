//! The report's SVG plots, drawn with `plotters` into strings that report.html inlines: the
//! error at every verification point of every model (mean with its 95% confidence interval as
//! an error bar, the paper's before/after comparison), and a histogram of one fit's per-point
//! residuals after the fit; for closed-loop runs, the executed trajectory against the ideal
//! one in the yz, xy and xz planes and the path error along it (the paper's Figs. 6, 7 and 10).
//! Text is written as SVG `<text>` elements (no font files are read),
//! sizes are fixed pixels and every label is formatted with a fixed number of decimals, so the
//! same inputs give byte-identical SVG.

use dhcal_core::verification::{RunResult, Verification};
use plotters::prelude::*;

/// Why a plot is missing.
pub type PlotError = String;

const WIDTH: u32 = 880;
const HEIGHT: u32 = 400;

/// Colours by model role: the nominal model, the calibrated ones in turn, the truth.
const NOMINAL: RGBColor = RGBColor(200, 55, 45);
const TRUTH: RGBColor = RGBColor(110, 110, 110);
const CALIBRATED: [RGBColor; 6] = [
    RGBColor(31, 119, 180),
    RGBColor(44, 160, 44),
    RGBColor(148, 103, 189),
    RGBColor(255, 127, 14),
    RGBColor(23, 190, 207),
    RGBColor(140, 86, 75),
];
/// Width kept free for the legend of the error-bar plot, pixels.
const LEGEND_PX: f64 = 110.0;
const BAR: RGBColor = RGBColor(31, 119, 180);

fn err<E: std::fmt::Display>(e: E) -> PlotError {
    e.to_string()
}

/// The colour of model `k` of the verification, by its role.
fn colour(v: &Verification, k: usize) -> RGBColor {
    match v.models[k].role.as_str() {
        "nominal" => NOMINAL,
        "truth" => TRUTH,
        _ => {
            let c = v.models[..k]
                .iter()
                .filter(|m| m.role != "nominal" && m.role != "truth")
                .count();
            CALIBRATED[c % CALIBRATED.len()]
        }
    }
}

/// Error bars of every model at every verification point (mm): one group per point, one bar
/// per model in the verification's order, mean ± 95% half-width (a plain dot when the
/// half-width is unknown).
pub fn error_bars(v: &Verification) -> Result<String, PlotError> {
    let n = v.points.len();
    let m = v.models.len();
    if n == 0 || m == 0 {
        return Err("no verification points".into());
    }
    let mut top: f64 = 0.0;
    for p in &v.points {
        for e in &p.errors {
            let hi = e.mean_mm + e.ci95_mm.unwrap_or(0.0);
            if hi.is_finite() {
                top = top.max(hi);
            }
        }
    }
    let top = if top > 0.0 { top * 1.1 } else { 1.0 };
    // An empty strip on the right, about LEGEND_PX wide, holds the legend clear of the data.
    let plot_px = WIDTH as f64 - 80.0;
    let strip = LEGEND_PX * n as f64 / (plot_px - LEGEND_PX);
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (WIDTH, HEIGHT)).into_drawing_area();
        root.fill(&WHITE).map_err(err)?;
        let mut chart = ChartBuilder::on(&root)
            .margin(12)
            .x_label_area_size(40)
            .y_label_area_size(56)
            .build_cartesian_2d(-0.5f64..(n as f64 - 0.5 + strip), 0f64..top)
            .map_err(err)?;
        chart
            .configure_mesh()
            .disable_x_mesh()
            .light_line_style(WHITE)
            .x_labels(n.min(24) + 1)
            .x_label_formatter(&|x| {
                let k = x.round();
                if (x - k).abs() < 1e-6 && k >= 0.0 && (k as usize) < n {
                    format!("P{}", k as usize + 1)
                } else {
                    String::new()
                }
            })
            .y_label_formatter(&|y| format!("{y:.1}"))
            .x_desc("verification point")
            .y_desc("error (mm)")
            .draw()
            .map_err(err)?;
        let slot = 0.75 / m as f64;
        let width_px = ((plot_px - LEGEND_PX) / n as f64 * slot * 0.6).clamp(2.0, 12.0) as u32;
        for (k, model) in v.models.iter().enumerate() {
            let c = colour(v, k);
            let dx = (k as f64 - (m as f64 - 1.0) / 2.0) * slot;
            let bars: Vec<(f64, f64, f64)> = v
                .points
                .iter()
                .enumerate()
                .filter_map(|(i, p)| {
                    let e = p.errors.iter().find(|e| e.model == model.name)?;
                    let h = e.ci95_mm.filter(|h| h.is_finite()).unwrap_or(0.0);
                    e.mean_mm.is_finite().then_some((i as f64 + dx, e.mean_mm, h))
                })
                .collect();
            chart
                .draw_series(bars.iter().map(|&(x, y, h)| {
                    ErrorBar::new_vertical(x, y - h, y, y + h, c.stroke_width(2), width_px)
                }))
                .map_err(err)?;
            chart
                .draw_series(bars.iter().map(|&(x, y, _)| Circle::new((x, y), 2, c.filled())))
                .map_err(err)?
                .label(model.name.clone())
                .legend(move |(x, y)| Circle::new((x + 8, y), 4, c.filled()));
        }
        legend(&mut chart)?;
        root.present().map_err(err)?;
    }
    Ok(svg)
}

/// The legend box of every plot: upper right, on a light background.
fn legend<'a, DB: DrawingBackend + 'a>(
    chart: &mut ChartContext<
        'a,
        DB,
        Cartesian2d<plotters::coord::types::RangedCoordf64, plotters::coord::types::RangedCoordf64>,
    >,
) -> Result<(), PlotError> {
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::UpperRight)
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK.mix(0.3))
        .draw()
        .map_err(err)
}

/// A legend glyph for a line of colour `c`.
fn line_glyph(c: RGBColor) -> impl Fn((i32, i32)) -> PathElement<(i32, i32)> {
    move |(x, y)| PathElement::new(vec![(x, y), (x + 16, y)], c.stroke_width(2))
}

/// A bin width near `span / bins` that reads well: 1, 2 or 5 times a power of ten.
fn nice_width(span: f64, bins: usize) -> f64 {
    let raw = span / bins as f64;
    let p = 10f64.powf(raw.log10().floor());
    [1.0, 2.0, 5.0, 10.0]
        .iter()
        .map(|s| s * p)
        .find(|w| *w >= raw)
        .unwrap_or(10.0 * p)
}

/// Bin `values` (all ≥ 0 and finite) from zero: returns the bin width and the count per bin.
pub fn bins(values: &[f64]) -> (f64, Vec<usize>) {
    let max = values.iter().cloned().fold(0.0f64, f64::max).max(1e-3);
    let target = ((2.0 * (values.len() as f64).sqrt()).ceil() as usize).clamp(8, 40);
    let w = nice_width(max, target);
    let k = ((max / w).floor() as usize + 1).max(1);
    let mut counts = vec![0; k];
    for &x in values {
        let b = ((x.max(0.0) / w).floor() as usize).min(k - 1);
        counts[b] += 1;
    }
    (w, counts)
}

/// Histogram of per-point residuals after a fit (mm).
pub fn histogram(residuals_mm: &[f64]) -> Result<String, PlotError> {
    histogram_of(residuals_mm, "residual after the fit (mm)")
}

/// Histogram of per-point distances (mm, all >= 0), the x axis described by `x_desc`.
pub fn histogram_of(distances_mm: &[f64], x_desc: &str) -> Result<String, PlotError> {
    let values: Vec<f64> = distances_mm.iter().copied().filter(|x| x.is_finite()).collect();
    if values.is_empty() {
        return Err("no residuals".into());
    }
    let (w, counts) = bins(&values);
    let top = counts.iter().copied().max().unwrap_or(1) as f64 + 1.0;
    let right = w * counts.len() as f64;
    let decimals = (-w.log10().floor()).max(0.0) as usize;
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (WIDTH / 2 + 120, HEIGHT - 80)).into_drawing_area();
        root.fill(&WHITE).map_err(err)?;
        let mut chart = ChartBuilder::on(&root)
            .margin(12)
            .x_label_area_size(40)
            .y_label_area_size(48)
            .build_cartesian_2d(0f64..right, 0f64..top)
            .map_err(err)?;
        chart
            .configure_mesh()
            .disable_x_mesh()
            .light_line_style(WHITE)
            .x_labels((counts.len() + 1).min(12))
            .x_label_formatter(&|x| format!("{x:.decimals$}"))
            .y_label_formatter(&|y| {
                if (y - y.round()).abs() < 1e-9 {
                    format!("{y:.0}")
                } else {
                    String::new()
                }
            })
            .x_desc(x_desc)
            .y_desc("points")
            .draw()
            .map_err(err)?;
        chart
            .draw_series(counts.iter().enumerate().filter(|(_, c)| **c > 0).map(|(b, &c)| {
                let x0 = b as f64 * w;
                Rectangle::new([(x0, 0.0), (x0 + w, c as f64)], BAR.mix(0.8).filled())
            }))
            .map_err(err)?;
        // A white outline keeps neighbouring bars apart.
        chart
            .draw_series(counts.iter().enumerate().filter(|(_, c)| **c > 0).map(|(b, &c)| {
                let x0 = b as f64 * w;
                Rectangle::new([(x0, 0.0), (x0 + w, c as f64)], WHITE.stroke_width(1))
            }))
            .map_err(err)?;
        root.present().map_err(err)?;
    }
    Ok(svg)
}

/// The colour of closed-loop run `k`, by its commanding model.
pub fn run_colour(runs: &[RunResult], k: usize) -> RGBColor {
    match runs[k].model.as_str() {
        "nominal" => NOMINAL,
        "truth" => TRUTH,
        _ => {
            let c = runs[..k]
                .iter()
                .filter(|r| r.model != "nominal" && r.model != "truth")
                .count();
            CALIBRATED[c % CALIBRATED.len()]
        }
    }
}

/// The planes of the trajectory plots: (name, horizontal axis, vertical axis).
pub const PLANES: [(&str, usize, usize); 3] = [("yz", 1, 2), ("xy", 0, 1), ("xz", 0, 2)];

const AXES: [&str; 3] = ["x", "y", "z"];
const IDEAL: RGBColor = RGBColor(0, 0, 0);
/// Size of a plane plot, pixels, and of its plotting area inside the label areas and margins.
const PLANE_PX: (u32, u32) = (520, 400);
const PLANE_AREA_PX: (f64, f64) = (520.0 - 20.0 - 52.0, 400.0 - 20.0 - 36.0);

/// One curve of a trajectory plot: legend label, colour, points (m).
pub type Curve<'a> = (String, RGBColor, &'a [[f64; 3]]);

/// The ideal (commanded) path and executed paths projected on the plane of axes `(h, v)`, in
/// mm, with equal scales on both axes (a circle looks round) and a strip on the right for the
/// legend.
pub fn plane(ideal: &[[f64; 3]], actual: &[Curve], h: usize, v: usize) -> Result<String, PlotError> {
    let all = ideal.iter().chain(actual.iter().flat_map(|c| c.2.iter()));
    let (mut lo, mut hi) = ([f64::INFINITY; 2], [f64::NEG_INFINITY; 2]);
    for p in all {
        for (k, axis) in [h, v].into_iter().enumerate() {
            let x = p[axis] * 1e3;
            if x.is_finite() {
                lo[k] = lo[k].min(x);
                hi[k] = hi[k].max(x);
            }
        }
    }
    if !(lo[0].is_finite() && lo[1].is_finite()) {
        return Err("no trajectory points".into());
    }
    // Equal spans, 8 % margin, at least 1 mm (a path seen edge-on is a line).
    let span = ((hi[0] - lo[0]).max(hi[1] - lo[1]) * 1.16).max(1.0);
    let mid = [(lo[0] + hi[0]) / 2.0, (lo[1] + hi[1]) / 2.0];
    let x0 = mid[0] - span / 2.0;
    let xr = x0..x0 + span * PLANE_AREA_PX.0 / PLANE_AREA_PX.1;
    let yr = (mid[1] - span / 2.0)..(mid[1] + span / 2.0);
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, PLANE_PX).into_drawing_area();
        root.fill(&WHITE).map_err(err)?;
        let mut chart = ChartBuilder::on(&root)
            .margin(10)
            .x_label_area_size(36)
            .y_label_area_size(52)
            .build_cartesian_2d(xr, yr)
            .map_err(err)?;
        chart
            .configure_mesh()
            .light_line_style(WHITE)
            .x_labels(6)
            .y_labels(6)
            .x_label_formatter(&|x| format!("{x:.0}"))
            .y_label_formatter(&|y| format!("{y:.0}"))
            .x_desc(format!("{} (mm)", AXES[h]))
            .y_desc(format!("{} (mm)", AXES[v]))
            .draw()
            .map_err(err)?;
        let proj =
            |pts: &[[f64; 3]]| -> Vec<(f64, f64)> { pts.iter().map(|p| (p[h] * 1e3, p[v] * 1e3)).collect() };
        chart
            .draw_series(std::iter::once(PathElement::new(
                proj(ideal),
                IDEAL.stroke_width(2),
            )))
            .map_err(err)?
            .label("ideal")
            .legend(line_glyph(IDEAL));
        for (name, c, pts) in actual {
            let c = *c;
            chart
                .draw_series(std::iter::once(PathElement::new(proj(pts), c.stroke_width(1))))
                .map_err(err)?
                .label(name.clone())
                .legend(line_glyph(c));
        }
        legend(&mut chart)?;
        root.present().map_err(err)?;
    }
    Ok(svg)
}

/// Path error along the first traverse of trajectory `id` (distance of each executed point to
/// the commanded path, mm, against time since the traverse started, s), one line per run: the
/// paper's Figs. 6a, 7a and 10a.
pub fn path_error(runs: &[RunResult], id: &str) -> Result<String, PlotError> {
    let curves: Vec<(usize, &dhcal_core::verification::PathPlot)> = runs
        .iter()
        .enumerate()
        .filter_map(|(k, r)| r.paths.iter().find(|p| p.id == id).map(|p| (k, &p.plot)))
        .filter(|(_, p)| !p.time_s.is_empty())
        .collect();
    if curves.is_empty() {
        return Err("no executed trajectory".into());
    }
    let t_end = curves
        .iter()
        .flat_map(|(_, p)| p.time_s.iter().copied())
        .fold(0.0f64, f64::max)
        .max(1e-3);
    let top = curves
        .iter()
        .flat_map(|(_, p)| p.error_mm.iter().copied())
        .filter(|e| e.is_finite())
        .fold(0.0f64, f64::max);
    let top = if top > 0.0 { top * 1.1 } else { 1.0 };
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (WIDTH, HEIGHT - 60)).into_drawing_area();
        root.fill(&WHITE).map_err(err)?;
        let mut chart = ChartBuilder::on(&root)
            .margin(12)
            .x_label_area_size(40)
            .y_label_area_size(56)
            .build_cartesian_2d(0f64..t_end * 1.18, 0f64..top)
            .map_err(err)?;
        chart
            .configure_mesh()
            .light_line_style(WHITE)
            .x_label_formatter(&|x| format!("{x:.1}"))
            .y_label_formatter(&|y| format!("{y:.1}"))
            .x_desc("time along the trajectory (s)")
            .y_desc("path error (mm)")
            .draw()
            .map_err(err)?;
        for (k, p) in curves {
            let c = run_colour(runs, k);
            let pts: Vec<(f64, f64)> = p.time_s.iter().copied().zip(p.error_mm.iter().copied()).collect();
            chart
                .draw_series(std::iter::once(PathElement::new(pts, c.stroke_width(2))))
                .map_err(err)?
                .label(crate::closed::label(runs, &runs[k]))
                .legend(line_glyph(c));
        }
        legend(&mut chart)?;
        root.present().map_err(err)?;
    }
    Ok(svg)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bins_count_every_value_once() {
        let v = [0.0, 0.1, 0.25, 0.9, 1.0, 2.04];
        let (w, c) = bins(&v);
        assert!(w > 0.0);
        assert_eq!(c.iter().sum::<usize>(), v.len());
        assert!(w * c.len() as f64 >= 2.04);
    }

    #[test]
    fn nice_widths() {
        assert_eq!(nice_width(1.0, 10), 0.1);
        assert_eq!(nice_width(3.0, 10), 0.5);
        assert_eq!(nice_width(15.0, 10), 2.0);
    }
}
