//! SVG plots (plotters' SVG backend: text is SVG `<text>`, so no system fonts are
//! needed): the terrain map with tracks, error curves against time, and the terminal
//! error scatter with its CEP circle — the paper's figures 4–17.
//!
//! Every plot is rendered into memory and written atomically. Errors spanning orders of
//! magnitude (a 3 m TRN beside a 250 m INS drift) go on a log axis ([`YScale::Log`]),
//! each decade ticked at 1, 2 and 5; the map's axes are ticked at its edges too; the
//! scatter's legend sits in a strip under the plot, off the data.

use crate::error::{Error, Result};
use crate::terrain::render::ramp_rgb;
use crate::terrain::Dem;
use plotters::coord::ranged1d::{AsRangedCoord, DefaultFormatting, KeyPointHint, ValueFormatter};
use plotters::coord::types::RangedCoordf64;
use plotters::coord::CoordTranslate;
use plotters::prelude::*;
use std::path::Path;

/// Colours of the methods, shared by all plots.
pub const TRUE_COLOR: RGBColor = RGBColor(0, 0, 0);
pub const INS_COLOR: RGBColor = RGBColor(214, 39, 40);
pub const VO_COLOR: RGBColor = RGBColor(31, 119, 180);
pub const TRN_COLOR: RGBColor = RGBColor(44, 160, 44);
pub const BOUND_COLOR: RGBColor = RGBColor(148, 103, 189);
pub const SENSOR_BOUND_COLOR: RGBColor = RGBColor(127, 127, 127);

/// One named line.
pub struct Series<'a> {
    pub name: &'a str,
    pub color: RGBColor,
    pub points: Vec<(f64, f64)>,
    pub dashed: bool,
    /// Stroke width (px at the SVG's own size).
    pub width: u32,
}

impl<'a> Series<'a> {
    /// A solid line, 2 px wide.
    pub fn solid(name: &'a str, color: RGBColor, points: Vec<(f64, f64)>) -> Self {
        Series {
            name,
            color,
            points,
            dashed: false,
            width: 2,
        }
    }

    /// A dashed line, 2 px wide (its legend swatch is dashed too).
    pub fn dashed(name: &'a str, color: RGBColor, points: Vec<(f64, f64)>) -> Self {
        Series {
            dashed: true,
            ..Series::solid(name, color, points)
        }
    }

    /// The same line with stroke width `w` px.
    pub fn with_width(self, w: u32) -> Self {
        Series { width: w, ..self }
    }

    /// Draws the series on `chart` with a legend swatch that looks like the line.
    fn draw<'c, DB: DrawingBackend + 'c, CT: CoordTranslate<From = (f64, f64)>>(
        &self,
        chart: &mut ChartContext<'c, DB, CT>,
        pts: Vec<(f64, f64)>,
    ) -> Result<()> {
        let style = ShapeStyle::from(&self.color).stroke_width(self.width);
        let anno = if self.dashed {
            chart
                .draw_series(DashedLineSeries::new(pts, 6, 4, style))
                .map_err(plot_err)?
        } else {
            chart
                .draw_series(LineSeries::new(pts, style))
                .map_err(plot_err)?
        };
        let dashed = self.dashed;
        anno.label(self.name).legend(move |(x, y)| {
            // Two dashes for a dashed line, one stroke for a solid one.
            let seg = |a: i32, b: i32| PathElement::new(vec![(a, 0), (b, 0)], style);
            let (first, second) = if dashed {
                (seg(0, 8), seg(12, 20))
            } else {
                (seg(0, 20), seg(0, 0))
            };
            EmptyElement::at((x, y)) + first + second
        });
        Ok(())
    }
}

/// Share of the y range added above the data of a line chart, so that the legend
/// (upper right) sits above the lines rather than on them.
const LEGEND_HEADROOM: f64 = 0.45;

fn plot_err(e: impl std::fmt::Display) -> Error {
    Error::invalid("plot", e.to_string())
}

fn finite_range(vals: impl Iterator<Item = f64>) -> (f64, f64) {
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for v in vals.filter(|v| v.is_finite()) {
        lo = lo.min(v);
        hi = hi.max(v);
    }
    if !lo.is_finite() {
        return (0.0, 1.0);
    }
    if hi - lo < 1e-9 {
        return (lo - 1.0, hi + 1.0);
    }
    let pad = 0.05 * (hi - lo);
    (lo - pad, hi + pad)
}

fn write_svg(path: &Path, svg: String) -> Result<()> {
    crate::fsio::write_atomic(path, svg.as_bytes())
}

/// How a line chart's y axis is scaled.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum YScale {
    /// Linear, from 0 (or below, for negative values).
    Linear,
    /// Logarithmic (values ≤ 0 left out), ticked at 1, 2 and 5 of each decade: for
    /// errors that span orders of magnitude, so that a curve of metres and one of
    /// hundreds of metres can both be read.
    Log,
}

/// The axes of a line chart: their descriptions and the y axis's scale.
#[derive(Debug, Clone, Copy)]
pub struct Axes<'a> {
    pub x: &'a str,
    pub y: &'a str,
    pub y_scale: YScale,
}

/// Line chart of `series` against time on `axes`, the legend upper right above the
/// data.
pub fn lines(path: &Path, title: &str, axes: Axes, series: &[Series]) -> Result<()> {
    let (x0, x1) = finite_range(series.iter().flat_map(|s| s.points.iter().map(|p| p.0)));
    if axes.y_scale == YScale::Linear {
        let (y0, y1) = finite_range(series.iter().flat_map(|s| s.points.iter().map(|p| p.1)));
        let y0 = y0.min(0.0);
        let y_range = y0..y1 + LEGEND_HEADROOM * (y1 - y0);
        return chart_lines(path, title, axes, (x0..x1, y_range), series, |p| {
            p.1.is_finite()
        });
    }
    let positive = || {
        series
            .iter()
            .flat_map(|s| s.points.iter().map(|p| p.1))
            .filter(|v| v.is_finite() && *v > 0.0)
    };
    let lo = positive().fold(f64::INFINITY, f64::min);
    let hi = positive().fold(0.0, f64::max);
    let (lo, hi) = if lo.is_finite() && hi > lo {
        (lo, hi)
    } else {
        (0.1, 10.0)
    };
    // Down to the 1-2-5 tick below the data; the legend's headroom as a share of the
    // decades spanned.
    let lo = nice_floor(lo);
    let top = hi * (hi / lo).powf(LEGEND_HEADROOM);
    let y_range = Ticked {
        inner: LogCoord::from((lo..top).log_scale()),
        ticks: log_ticks(lo, top),
    };
    chart_lines(path, title, axes, (x0..x1, y_range), series, |p| {
        p.1.is_finite() && p.1 > 0.0
    })
}

/// An f64 axis ticked at given points (plotters' own `WithKeyPoints` has no default
/// formatting, so no label formatter can be set on it).
struct Ticked<R: Ranged<ValueType = f64>> {
    inner: R,
    ticks: Vec<f64>,
}

impl<R: Ranged<ValueType = f64>> Ranged for Ticked<R> {
    type FormatOption = DefaultFormatting;
    type ValueType = f64;
    fn map(&self, v: &f64, limit: (i32, i32)) -> i32 {
        self.inner.map(v, limit)
    }
    fn key_points<H: KeyPointHint>(&self, _hint: H) -> Vec<f64> {
        self.ticks.clone()
    }
    fn range(&self) -> std::ops::Range<f64> {
        self.inner.range()
    }
}

/// The largest 1, 2 or 5 × 10ᵏ at or below `v` (> 0).
fn nice_floor(v: f64) -> f64 {
    let e = 10f64.powf(v.log10().floor());
    [5.0, 2.0, 1.0]
        .into_iter()
        .map(|m| m * e)
        .find(|&t| t <= v * (1.0 + 1e-12))
        .unwrap_or(e)
}

/// The ticks of each decade within `[lo, hi]`: 1, 2 and 5 × 10ᵏ, or, where that gives
/// fewer than 5 (a span of about a decade), 1, 1.5, 2, 3, 4, 5, 6, 7 and 8 × 10ᵏ.
fn log_ticks(lo: f64, hi: f64) -> Vec<f64> {
    let pick = |mantissas: &[f64]| {
        let mut out = Vec::new();
        let mut e = 10f64.powf(lo.log10().floor());
        while e <= hi {
            for m in mantissas {
                let t = m * e;
                if t >= lo * (1.0 - 1e-12) && t <= hi {
                    out.push(t);
                }
            }
            e *= 10.0;
        }
        out
    };
    let coarse = pick(&[1.0, 2.0, 5.0]);
    if coarse.len() >= 5 {
        coarse
    } else {
        pick(&[1.0, 1.5, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0])
    }
}

/// A tick value as text with as few decimals as show it exactly (at most 4): `100`,
/// `1.5`, `0.05`.
fn tick_text(v: f64) -> String {
    let d = (0..4)
        .find(|&d| {
            let f = 10f64.powi(d as i32);
            ((v * f).round() - v * f).abs() < 1e-6 * (v * f).abs().max(1.0)
        })
        .unwrap_or(4);
    format!("{v:.d$}")
}

/// The line chart of [`lines`] on the axes `ranges`, with the points that `keep` keeps.
fn chart_lines<Y: AsRangedCoord<Value = f64>>(
    path: &Path,
    title: &str,
    axes: Axes,
    ranges: (std::ops::Range<f64>, Y),
    series: &[Series],
    keep: impl Fn(&(f64, f64)) -> bool,
) -> Result<()>
where
    Y::CoordDescType: Ranged<ValueType = f64> + ValueFormatter<f64>,
{
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (800, 480)).into_drawing_area();
        root.fill(&WHITE).map_err(plot_err)?;
        let mut chart = ChartBuilder::on(&root)
            .caption(title, ("sans-serif", 20))
            .margin(12)
            .x_label_area_size(40)
            .y_label_area_size(60)
            .build_cartesian_2d(ranges.0, ranges.1)
            .map_err(plot_err)?;
        let log_y = axes.y_scale == YScale::Log;
        let y_fmt = move |v: &f64| {
            if log_y {
                tick_text(*v)
            } else {
                format!("{v:.1}")
            }
        };
        chart
            .configure_mesh()
            .x_desc(axes.x)
            .y_desc(axes.y)
            .y_label_formatter(&y_fmt)
            .draw()
            .map_err(plot_err)?;
        for s in series {
            let pts: Vec<(f64, f64)> = s.points.iter().copied().filter(&keep).collect();
            s.draw(&mut chart, pts)?;
        }
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::UpperRight)
            .background_style(WHITE.mix(0.9))
            .border_style(BLACK)
            .draw()
            .map_err(plot_err)?;
        root.present().map_err(plot_err)?;
    }
    write_svg(path, svg)
}

/// The terrain (coloured cells, at most ~160 per side) with tracks on top, in map
/// coordinates relative to `origin` (km), and a colour bar of the terrain height (m).
/// Tracks are drawn in the order given (the last on top), each with its own width and
/// dash, so that a track under another still shows (e.g. a wide line under a narrow
/// one, the truth dashed on top).
pub fn track_map(
    path: &Path,
    title: &str,
    dem: &Dem,
    origin: [f64; 2],
    tracks: &[Series],
) -> Result<()> {
    const W: u32 = 860;
    const H: u32 = 720;
    const BAR_AREA: u32 = 120;
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (W, H)).into_drawing_area();
        root.fill(&WHITE).map_err(plot_err)?;
        let root = root.titled(title, ("sans-serif", 20)).map_err(plot_err)?;
        let (map_area, bar_area) = root.split_horizontally(W - BAR_AREA);
        let (xa, xb, ya, yb) = dem.map_extent();
        let (xa, xb) = (km(xa, origin[0]), km(xb, origin[0]));
        let (ya, yb) = (km(ya, origin[1]), km(yb, origin[1]));
        let mut chart = ChartBuilder::on(&map_area)
            .margin(12)
            .margin_right(24)
            .x_label_area_size(40)
            .y_label_area_size(56)
            .build_cartesian_2d(
                Ticked {
                    inner: RangedCoordf64::from(xa..xb),
                    ticks: edge_ticks(xa, xb),
                },
                Ticked {
                    inner: RangedCoordf64::from(ya..yb),
                    ticks: edge_ticks(ya, yb),
                },
            )
            .map_err(plot_err)?;
        let x_fmt = |v: &f64| edge_tick_text(*v, xa, xb);
        let y_fmt = |v: &f64| edge_tick_text(*v, ya, yb);
        chart
            .configure_mesh()
            .x_desc("east (km)")
            .y_desc("north (km)")
            .x_label_formatter(&x_fmt)
            .y_label_formatter(&y_fmt)
            .disable_mesh()
            .draw()
            .map_err(plot_err)?;
        let s = dem.stats();
        let height_color = |h: f64| {
            if h.is_nan() {
                RGBColor(255, 0, 255)
            } else {
                let [r, g, b] = ramp_rgb((h - s.min_m) / (s.max_m - s.min_m).max(1e-9));
                RGBColor(r, g, b)
            }
        };
        chart
            .draw_series(terrain_cells(dem, origin, &height_color))
            .map_err(plot_err)?;
        for t in tracks {
            let pts: Vec<(f64, f64)> = t
                .points
                .iter()
                .map(|p| (km(p.0, origin[0]), km(p.1, origin[1])))
                .collect();
            t.draw(&mut chart, pts)?;
        }
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::UpperRight)
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .draw()
            .map_err(plot_err)?;
        height_bar(&bar_area, s.min_m, s.max_m, &height_color)?;
        root.present().map_err(plot_err)?;
    }
    write_svg(path, svg)
}

/// Ticks of a map axis from `a` to `b` (km): both edges, and the multiples of a 1-2-5
/// step (about 5 to a side) that lie more than 0.4 step inside them, so that the labels
/// do not overlap.
fn edge_ticks(a: f64, b: f64) -> Vec<f64> {
    let step = nice_floor((b - a) / 5.0);
    let mut out = vec![a];
    let mut k = (a / step).ceil();
    while k * step < b {
        let t = k * step;
        if t - a > 0.4 * step && b - t > 0.4 * step {
            out.push(t);
        }
        k += 1.0;
    }
    out.push(b);
    out
}

/// A map tick of [`edge_ticks`] as text: the edges `a`, `b` to 2 decimals, the others
/// with the decimals their step needs.
fn edge_tick_text(v: f64, a: f64, b: f64) -> String {
    if v == a || v == b {
        return format!("{v:.2}");
    }
    let step = nice_floor((b - a) / 5.0);
    let d = (-step.log10().floor()).max(0.0) as usize;
    format!("{v:.d$}")
}

/// Map coordinate `v` (m) relative to `o`, in km.
fn km(v: f64, o: f64) -> f64 {
    (v - o) / 1000.0
}

/// The terrain of [`track_map`] as filled cells in km relative to `origin`, each
/// coloured by `color` of its north-west post's height: one cell per block of posts,
/// the block as small as keeps the map within ~160 cells a side.
fn terrain_cells(
    dem: &Dem,
    origin: [f64; 2],
    color: &dyn Fn(f64) -> RGBColor,
) -> Vec<Rectangle<(f64, f64)>> {
    let step = (dem.cols().max(dem.rows()) / 160).max(1);
    let g = dem.map_grid();
    let mut cells = Vec::new();
    for r in (0..dem.rows().saturating_sub(1)).step_by(step) {
        for c in (0..dem.cols().saturating_sub(1)).step_by(step) {
            let (x0, y0) = g.to_map(c as f64, r as f64);
            // A cell a little larger than its pitch, so that anti-aliased edges
            // leave no light seams between neighbours.
            let (x1, y1) = g.to_map((c + step) as f64 + 0.15, (r + step) as f64 + 0.15);
            cells.push(Rectangle::new(
                [
                    (km(x0, origin[0]), km(y0, origin[1])),
                    (km(x1, origin[0]), km(y1, origin[1])),
                ],
                color(dem.post(r, c) as f64).filled(),
            ));
        }
    }
    cells
}

/// A vertical colour bar from `lo` to `hi` metres with its axis labelled
/// "terrain height (m)".
fn height_bar<DB: DrawingBackend>(
    area: &DrawingArea<DB, plotters::coord::Shift>,
    lo: f64,
    hi: f64,
    color: &dyn Fn(f64) -> RGBColor,
) -> Result<()> {
    let (lo, hi) = if hi > lo {
        (lo, hi)
    } else {
        (lo - 1.0, lo + 1.0)
    };
    let mut bar = ChartBuilder::on(area)
        .margin_top(12)
        .margin_bottom(52)
        .margin_right(30)
        .y_label_area_size(62)
        .build_cartesian_2d(0.0..1.0, lo..hi)
        .map_err(plot_err)?;
    bar.configure_mesh()
        .disable_mesh()
        .disable_x_axis()
        .y_desc("terrain height (m)")
        .y_label_style(("sans-serif", 13))
        .axis_desc_style(("sans-serif", 14))
        .y_label_formatter(&|v| format!("{v:.0}"))
        .draw()
        .map_err(plot_err)?;
    const STEPS: usize = 120;
    bar.draw_series((0..STEPS).map(|k| {
        let (a, b) = (
            lo + (hi - lo) * k as f64 / STEPS as f64,
            lo + (hi - lo) * (k as f64 + 1.2) / STEPS as f64,
        );
        Rectangle::new([(0.0, a), (1.0, b.min(hi))], color(0.5 * (a + b)).filled())
    }))
    .map_err(plot_err)?;
    Ok(())
}

/// Terminal error scatter (east, north, m) with the CEP circle centred on the origin;
/// the legend in a strip below the plot, so that it hides no run.
pub fn terminal_scatter(path: &Path, title: &str, points: &[[f64; 2]], cep_m: f64) -> Result<()> {
    const LEGEND_STRIP: u32 = 36;
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (640, 640 + LEGEND_STRIP)).into_drawing_area();
        root.fill(&WHITE).map_err(plot_err)?;
        let (plot_area, strip) = root.split_vertically(640);
        let lim = points
            .iter()
            .flat_map(|p| [p[0].abs(), p[1].abs()])
            .filter(|v| v.is_finite())
            .fold(cep_m.max(1.0), f64::max)
            * 1.1;
        let mut chart = ChartBuilder::on(&plot_area)
            .caption(title, ("sans-serif", 20))
            .margin(12)
            .x_label_area_size(40)
            .y_label_area_size(50)
            .build_cartesian_2d(-lim..lim, -lim..lim)
            .map_err(plot_err)?;
        chart
            .configure_mesh()
            .x_desc("east error (m)")
            .y_desc("north error (m)")
            .draw()
            .map_err(plot_err)?;
        chart
            .draw_series(
                points
                    .iter()
                    .map(|p| Circle::new((p[0], p[1]), 2, TRN_COLOR.filled())),
            )
            .map_err(plot_err)?;
        let circle: Vec<(f64, f64)> = (0..=180)
            .map(|k| {
                let a = k as f64 / 180.0 * std::f64::consts::TAU;
                (cep_m * a.cos(), cep_m * a.sin())
            })
            .collect();
        chart
            .draw_series(LineSeries::new(
                circle,
                ShapeStyle::from(&BLACK).stroke_width(2),
            ))
            .map_err(plot_err)?;
        scatter_legend(&strip, points.len(), cep_m)?;
        root.present().map_err(plot_err)?;
    }
    write_svg(path, svg)
}

/// The legend of [`terminal_scatter`] on its own strip: a dot for the runs' terminal
/// errors, a line for the CEP circle.
fn scatter_legend<DB: DrawingBackend>(
    strip: &DrawingArea<DB, plotters::coord::Shift>,
    runs: usize,
    cep_m: f64,
) -> Result<()> {
    let font = ("sans-serif", 14).into_font();
    let y = 14;
    strip
        .draw(&Circle::new((74, y), 3, TRN_COLOR.filled()))
        .map_err(plot_err)?;
    strip
        .draw(&Text::new(
            format!("terminal error of each run ({runs})"),
            (86, y - 8),
            font.clone(),
        ))
        .map_err(plot_err)?;
    strip
        .draw(&PathElement::new(
            vec![(340, y), (364, y)],
            ShapeStyle::from(&BLACK).stroke_width(2),
        ))
        .map_err(plot_err)?;
    strip
        .draw(&Text::new(
            format!("CEP {cep_m:.1} m (half the runs inside)"),
            (372, y - 8),
            font,
        ))
        .map_err(plot_err)?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ticks_cover_the_axes_and_print_exactly() {
        assert_eq!(nice_floor(0.8), 0.5);
        assert_eq!(nice_floor(130.0), 100.0);
        assert_eq!(
            log_ticks(0.5, 300.0),
            [0.5, 1.0, 2.0, 5.0, 10.0, 20.0, 50.0, 100.0, 200.0]
        );
        // About a decade: the finer mantissas.
        assert_eq!(
            log_ticks(50.0, 260.0),
            [50.0, 60.0, 70.0, 80.0, 100.0, 150.0, 200.0]
        );
        assert_eq!(tick_text(100.0), "100");
        assert_eq!(tick_text(1.5), "1.5");
        assert_eq!(tick_text(0.05), "0.05");
        // Map axes: both edges, interior ticks at least 0.4 step inside them.
        let t = edge_ticks(-2.52, 2.52);
        assert_eq!(t, [-2.52, -2.0, -1.0, 0.0, 1.0, 2.0, 2.52]);
        assert_eq!(edge_tick_text(-2.52, -2.52, 2.52), "-2.52");
        assert_eq!(edge_tick_text(1.0, -2.52, 2.52), "1");
    }
}
