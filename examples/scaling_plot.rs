//! Log-log plot of `benches/results/scaling.csv` (written by `benches/scaling.sh`):
//! milliseconds per filter step against grid cells, per backend and stage, and the CPU
//! step's memory bound (the `step_bound_ms` column) where the CSV has it.
//!
//! `cargo run --release --example scaling_plot -- benches/results/scaling.csv out.svg`

use plotters::prelude::*;
use std::collections::BTreeMap;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().collect();
    let (input, output) = match args.as_slice() {
        [_, i, o] => (i.clone(), o.clone()),
        _ => return Err("usage: scaling_plot SCALING.csv OUT.svg".into()),
    };
    let mut rdr = csv::Reader::from_path(&input)?;
    // (backend, stage) → [(cells, ms)]
    let mut series: BTreeMap<(String, String), Vec<(f64, f64)>> = BTreeMap::new();
    // The step's memory bound, where the CSV has it (CPU rows).
    let bound_col = rdr.headers()?.iter().position(|h| h == "step_bound_ms");
    for rec in rdr.records() {
        let r = rec?;
        let backend = r[0].to_string();
        let cells: f64 = r[3].parse()?;
        if let Some(b) = bound_col
            .and_then(|k| r.get(k))
            .and_then(|v| v.parse::<f64>().ok())
        {
            series
                .entry((format!("{backend} memory bound"), "step".to_string()))
                .or_default()
                .push((cells, b));
        }
        for (k, stage) in [(4, "step"), (5, "update"), (6, "predict"), (7, "estimate")] {
            let ms: f64 = r[k].parse()?;
            series
                .entry((backend.clone(), stage.to_string()))
                .or_default()
                .push((cells, ms));
        }
    }
    let (mut xmin, mut xmax, mut ymin, mut ymax) = (f64::MAX, 0f64, f64::MAX, 0f64);
    for pts in series.values() {
        for &(x, y) in pts {
            xmin = xmin.min(x);
            xmax = xmax.max(x);
            ymin = ymin.min(y.max(1e-3));
            ymax = ymax.max(y);
        }
    }
    let root = SVGBackend::new(&output, (900, 620)).into_drawing_area();
    root.fill(&WHITE)?;
    let mut chart = ChartBuilder::on(&root)
        .caption("vtrn filter step: time vs grid cells", ("sans-serif", 20))
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(60)
        .build_cartesian_2d(
            (xmin * 0.8..xmax * 1.25).log_scale(),
            (ymin * 0.8..ymax * 1.25).log_scale(),
        )?;
    chart
        .configure_mesh()
        .x_desc("grid cells")
        .y_desc("ms per call (median)")
        .x_label_formatter(&|v| format!("{v:.0e}"))
        .y_label_formatter(&|v| format!("{v}"))
        .draw()?;
    let colors = [
        RGBColor(44, 160, 44),
        RGBColor(214, 39, 40),
        RGBColor(31, 119, 180),
    ];
    let backends: Vec<String> = {
        let mut b: Vec<String> = series.keys().map(|k| k.0.clone()).collect();
        b.dedup();
        b
    };
    for ((backend, stage), pts) in &series {
        let c = colors[backends.iter().position(|b| b == backend).unwrap_or(0) % colors.len()];
        let width = if stage == "step" { 3 } else { 1 };
        let style = ShapeStyle::from(&c).stroke_width(width);
        let label = format!("{backend} {stage}");
        if stage == "step" {
            chart
                .draw_series(LineSeries::new(pts.clone(), style))?
                .label(label)
                .legend(move |(x, y)| {
                    PathElement::new(
                        vec![(x, y), (x + 20, y)],
                        ShapeStyle::from(&c).stroke_width(3),
                    )
                });
        } else {
            chart
                .draw_series(DashedLineSeries::new(pts.clone(), 5, 4, style))?
                .label(label)
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], c));
        }
    }
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .draw()?;
    root.present()?;
    println!("wrote {output}");
    Ok(())
}
