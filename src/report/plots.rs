//! SVG plots (plotters' SVG backend: text is SVG `<text>`, so no system fonts are
//! needed): the terrain map with tracks, error curves against time, and the terminal
//! error scatter with its CEP circle — the paper's figures 4–17.
//!
//! Every plot is rendered into memory and written atomically.

use crate::error::{Error, Result};
use crate::terrain::render::ramp_rgb;
use crate::terrain::Dem;
use plotters::coord::types::RangedCoordf64;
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
    fn draw<'c, DB: DrawingBackend + 'c>(
        &self,
        chart: &mut ChartContext<'c, DB, Cartesian2d<RangedCoordf64, RangedCoordf64>>,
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

/// Line chart of `series` against time.
pub fn lines(
    path: &Path,
    title: &str,
    x_label: &str,
    y_label: &str,
    series: &[Series],
) -> Result<()> {
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (800, 480)).into_drawing_area();
        root.fill(&WHITE).map_err(plot_err)?;
        let (x0, x1) = finite_range(series.iter().flat_map(|s| s.points.iter().map(|p| p.0)));
        let (y0, y1) = finite_range(series.iter().flat_map(|s| s.points.iter().map(|p| p.1)));
        let mut chart = ChartBuilder::on(&root)
            .caption(title, ("sans-serif", 20))
            .margin(12)
            .x_label_area_size(40)
            .y_label_area_size(60)
            .build_cartesian_2d(
                x0..x1,
                y0.min(0.0)..y1 + LEGEND_HEADROOM * (y1 - y0.min(0.0)),
            )
            .map_err(plot_err)?;
        chart
            .configure_mesh()
            .x_desc(x_label)
            .y_desc(y_label)
            .draw()
            .map_err(plot_err)?;
        for s in series {
            let pts: Vec<(f64, f64)> = s
                .points
                .iter()
                .copied()
                .filter(|p| p.1.is_finite())
                .collect();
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
        let mut chart = ChartBuilder::on(&map_area)
            .margin(12)
            .x_label_area_size(40)
            .y_label_area_size(50)
            .build_cartesian_2d(
                km(xa, origin[0])..km(xb, origin[0]),
                km(ya, origin[1])..km(yb, origin[1]),
            )
            .map_err(plot_err)?;
        chart
            .configure_mesh()
            .x_desc("east (km)")
            .y_desc("north (km)")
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

/// Terminal error scatter (east, north, m) with the CEP circle centred on the origin.
pub fn terminal_scatter(path: &Path, title: &str, points: &[[f64; 2]], cep_m: f64) -> Result<()> {
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (640, 640)).into_drawing_area();
        root.fill(&WHITE).map_err(plot_err)?;
        let lim = points
            .iter()
            .flat_map(|p| [p[0].abs(), p[1].abs()])
            .filter(|v| v.is_finite())
            .fold(cep_m.max(1.0), f64::max)
            * 1.1;
        let mut chart = ChartBuilder::on(&root)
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
            .map_err(plot_err)?
            .label("terminal error")
            .legend(|(x, y)| Circle::new((x + 10, y), 3, TRN_COLOR.filled()));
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
            .map_err(plot_err)?
            .label(format!("CEP {cep_m:.1} m"))
            .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], BLACK));
        chart
            .configure_series_labels()
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .draw()
            .map_err(plot_err)?;
        root.present().map_err(plot_err)?;
    }
    write_svg(path, svg)
}
