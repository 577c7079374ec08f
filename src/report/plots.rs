//! SVG plots (plotters' SVG backend: text is SVG `<text>`, so no system fonts are
//! needed): the terrain map with tracks, error curves against time, and the terminal
//! error scatter with its CEP circle — the paper's figures 4–17.
//!
//! Every plot is rendered into memory and written atomically.

use crate::error::{Error, Result};
use crate::terrain::render::ramp_rgb;
use crate::terrain::Dem;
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
}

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
            .build_cartesian_2d(x0..x1, y0.min(0.0)..y1)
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
            let style = ShapeStyle::from(&s.color).stroke_width(2);
            let c = s.color;
            if s.dashed {
                chart
                    .draw_series(DashedLineSeries::new(pts, 6, 4, style))
                    .map_err(plot_err)?
                    .label(s.name)
                    .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], c));
            } else {
                chart
                    .draw_series(LineSeries::new(pts, style))
                    .map_err(plot_err)?
                    .label(s.name)
                    .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], c));
            }
        }
        chart
            .configure_series_labels()
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .draw()
            .map_err(plot_err)?;
        root.present().map_err(plot_err)?;
    }
    write_svg(path, svg)
}

/// The terrain (coloured cells, at most ~160 per side) with tracks on top, in map
/// coordinates relative to `origin` (km).
pub fn track_map(
    path: &Path,
    title: &str,
    dem: &Dem,
    origin: [f64; 2],
    tracks: &[Series],
) -> Result<()> {
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (760, 720)).into_drawing_area();
        root.fill(&WHITE).map_err(plot_err)?;
        let (xa, xb, ya, yb) = dem.map_extent();
        let km = |v: f64, o: f64| (v - o) / 1000.0;
        let mut chart = ChartBuilder::on(&root)
            .caption(title, ("sans-serif", 20))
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
        let step = (dem.cols().max(dem.rows()) / 160).max(1);
        let g = dem.map_grid();
        let mut cells = Vec::new();
        for r in (0..dem.rows().saturating_sub(1)).step_by(step) {
            for c in (0..dem.cols().saturating_sub(1)).step_by(step) {
                let h = dem.post(r, c) as f64;
                let color = if h.is_nan() {
                    RGBColor(255, 0, 255)
                } else {
                    let [r, g, b] = ramp_rgb((h - s.min_m) / (s.max_m - s.min_m).max(1e-9));
                    RGBColor(r, g, b)
                };
                let (x0, y0) = g.to_map(c as f64, r as f64);
                let (x1, y1) = g.to_map((c + step) as f64, (r + step) as f64);
                cells.push(Rectangle::new(
                    [
                        (km(x0, origin[0]), km(y0, origin[1])),
                        (km(x1, origin[0]), km(y1, origin[1])),
                    ],
                    color.filled(),
                ));
            }
        }
        chart.draw_series(cells).map_err(plot_err)?;
        for t in tracks {
            let c = t.color;
            let pts: Vec<(f64, f64)> = t
                .points
                .iter()
                .map(|p| (km(p.0, origin[0]), km(p.1, origin[1])))
                .collect();
            chart
                .draw_series(LineSeries::new(pts, ShapeStyle::from(&c).stroke_width(2)))
                .map_err(plot_err)?
                .label(t.name)
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], c));
        }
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
