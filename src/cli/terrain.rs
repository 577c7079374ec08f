//! `vtrn terrain info|sample|generate|render`.

use crate::error::{Error, Result};
use crate::terrain::{io, render, synth, Crs, Dem};
use clap::{Args, Subcommand, ValueEnum};
use serde::Serialize;
use std::path::PathBuf;

/// Terrain subcommands.
#[derive(Debug, Subcommand)]
pub enum TerrainCommand {
    /// Print format, size, georeference, spacing, height range, voids and roughness.
    Info(InfoArgs),
    /// Print the bilinear height at each point, one per line (`nan` at voids).
    ///
    /// For geographic DEMs (DTED, HGT, geographic GeoTIFF) each point is
    /// LAT,LON in degrees; for projected DEMs it is X,Y in metres (a GeoTIFF in feet is
    /// converted to metres on reading, as `terrain info` says). A point outside the
    /// DEM is an error naming the DEM's bounds (and, for a geographic DEM where LON,LAT
    /// would be inside, the order), with nothing printed.
    Sample(SampleArgs),
    /// Generate deterministic fractal terrain and write it as .asc or .tif.
    Generate(GenerateArgs),
    /// Render a shaded-relief colour map (PNG or SVG).
    Render(RenderArgs),
}

/// `vtrn terrain info`.
#[derive(Debug, Args)]
pub struct InfoArgs {
    /// DEM file (.hgt, .dt0/.dt1/.dt2, .tif/.tiff, .asc).
    pub file: PathBuf,
    /// Print JSON instead of text.
    #[arg(long)]
    pub json: bool,
}

/// `vtrn terrain sample`.
#[derive(Debug, Args)]
pub struct SampleArgs {
    /// DEM file.
    pub file: PathBuf,
    /// Points as A,B: LAT,LON (degrees) for geographic DEMs, X,Y (metres) for projected
    /// ones.
    #[arg(required = true, allow_hyphen_values = true, value_name = "A,B")]
    pub points: Vec<String>,
}

/// Terrain presets.
#[derive(Debug, Clone, Copy, ValueEnum)]
pub enum PresetArg {
    /// Gentle terrain: height std of tens of metres, mean slope below 2°.
    Smooth,
    /// Mountainous terrain: height std of hundreds of metres, mean slope above 15°.
    Rough,
}

/// `vtrn terrain generate`.
#[derive(Debug, Args)]
pub struct GenerateArgs {
    /// Roughness preset.
    #[arg(long, value_enum)]
    pub preset: PresetArg,
    /// Size in metres: W or W,H. Each side is rounded to whole posts,
    /// `round(W / cell) · cell` (5000 m at 90 m posts is 56 cells, 5040 m); the printed
    /// line gives the size made.
    #[arg(long, default_value = "5000", value_name = "W[,H]")]
    pub size_m: String,
    /// Post spacing in metres (3″ DTED is about 90 m north–south).
    #[arg(long, default_value_t = 90.0)]
    pub cell_m: f64,
    /// Seed: the same seed gives the same terrain (bit-identical on a given platform).
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Override the preset's Hurst exponent H, in (0, 2]: below 1 fractal (0.2–0.5
    /// jagged, 0.8–1 rolling), above 1 smooth swells (smooth preset 2.0, rough 0.9).
    #[arg(long)]
    pub hurst: Option<f64>,
    /// Override the preset's roll-off wavelength in metres, [1, 1e7]: longer wavelengths
    /// carry no more amplitude than it (smooth 10000, rough 8000).
    #[arg(long)]
    pub rolloff_m: Option<f64>,
    /// Override the preset's height standard deviation in metres, (0, 10000]; the map is
    /// scaled to it exactly (smooth 22, rough 220).
    #[arg(long)]
    pub std_m: Option<f64>,
    /// Override the preset's mean height in metres, [−10000, 10000] (smooth 500, rough 1500).
    #[arg(long, allow_hyphen_values = true)]
    pub base_m: Option<f64>,
    /// Output file, .asc or .tif.
    #[arg(long, default_value = "out/terrain/terrain.tif")]
    pub out: PathBuf,
}

/// `vtrn terrain render`.
#[derive(Debug, Args)]
pub struct RenderArgs {
    /// DEM file.
    pub file: PathBuf,
    /// Output image, .png or .svg.
    #[arg(long, default_value = "out/terrain/map.png")]
    pub out: PathBuf,
}

/// Runs a terrain subcommand.
pub fn execute(cmd: TerrainCommand) -> Result<()> {
    match cmd {
        TerrainCommand::Info(a) => info(a),
        TerrainCommand::Sample(a) => sample(a),
        TerrainCommand::Generate(a) => generate(a),
        TerrainCommand::Render(a) => {
            crate::fsio::check_outputs(&[("FILE", &a.file)], &[("--out", &a.out)])?;
            let dem = io::open(&a.file)?;
            crate::fsio::create_parent_dir(&a.out)?;
            render::render(&dem, &a.out)?;
            println!("wrote {}", a.out.display());
            Ok(())
        }
    }
}

#[derive(Serialize)]
struct Info<'a> {
    file: String,
    format: &'a str,
    rows: usize,
    cols: usize,
    crs: &'a Crs,
    vertical_datum: &'a str,
    /// Native coordinates of the north-west post and the post spacing (native units).
    first_post: [f64; 2],
    spacing_native: [f64; 2],
    spacing_m: [f64; 2],
    /// Native bounds of the posts: [west, south, east, north].
    bounds_native: [f64; 4],
    local_frame_origin: Option<[f64; 2]>,
    stats: crate::terrain::DemStats,
}

fn info(a: InfoArgs) -> Result<()> {
    let dem = io::open(&a.file)?;
    let (x0, y0, dx, dy) = dem.native_geometry();
    let (sx, sy) = dem.spacing_m();
    let (x1, y1) = dem.native_of((dem.cols() - 1) as f64, (dem.rows() - 1) as f64);
    let info = Info {
        file: a.file.display().to_string(),
        format: &dem.format,
        rows: dem.rows(),
        cols: dem.cols(),
        crs: dem.crs(),
        vertical_datum: &dem.vertical_datum,
        first_post: [x0, y0],
        spacing_native: [dx, dy],
        spacing_m: [sx, sy],
        bounds_native: [x0, y1, x1, y0],
        local_frame_origin: dem.frame().map(|f| [f.lat0_deg, f.lon0_deg]),
        stats: dem.stats(),
    };
    if a.json {
        println!(
            "{}",
            serde_json::to_string_pretty(&info).expect("plain data serialises")
        );
        return Ok(());
    }
    let s = &info.stats;
    println!("file            {}", info.file);
    println!("format          {}", info.format);
    println!("size            {} rows × {} cols", info.rows, info.cols);
    match dem.crs() {
        Crs::Geographic => {
            println!("crs             geographic (WGS84 lon/lat, degrees)");
            println!(
                "bounds (posts)  {}..{}, {}..{}",
                hemisphere(y1, 'N', 'S'),
                hemisphere(y0, 'N', 'S'),
                hemisphere(x0, 'E', 'W'),
                hemisphere(x1, 'E', 'W')
            );
            println!(
                "spacing         {:.3}″ × {:.3}″ (lon × lat)",
                dx * 3600.0,
                dy * 3600.0
            );
            if let Some(f) = dem.frame() {
                println!(
                    "local frame     origin {} {} (east/north metres)",
                    hemisphere(f.lat0_deg, 'N', 'S'),
                    hemisphere(f.lon0_deg, 'E', 'W')
                );
            }
        }
        Crs::Projected { epsg, description } => {
            let code = epsg
                .map(|e| format!("EPSG:{e}"))
                .unwrap_or_else(|| "no EPSG code".into());
            println!("crs             projected ({code}; {description})");
            println!(
                "bounds (posts)  x {:.3}..{:.3}, y {:.3}..{:.3}",
                x0, x1, y1, y0
            );
        }
    }
    println!("spacing (m)     {:.2} east × {:.2} north", sx, sy);
    println!("vertical datum  {}", info.vertical_datum);
    print_stats(s);
    Ok(())
}

/// The height and roughness lines of `vtrn terrain info` (`n/a` for a statistic an
/// all-void or one-post DEM does not have).
fn print_stats(s: &crate::terrain::DemStats) {
    let t = Dem::stat_text;
    println!(
        "height (m)      min {}  max {}  mean {}",
        t(s.min_m, 1),
        t(s.max_m, 1),
        t(s.mean_m, 1)
    );
    println!("voids           {:.3} %", s.void_fraction * 100.0);
    println!(
        "roughness       height std {} m, mean slope {}°",
        t(s.std_m, 1),
        t(s.mean_slope_deg, 2)
    );
}

/// A signed angle as `28.600000 W`: its magnitude to 6 decimals and the hemisphere
/// letter (`pos` for ≥ 0, `neg` below; a value that rounds to 0 is `pos`).
fn hemisphere(deg: f64, pos: char, neg: char) -> String {
    let text = format!("{:.6}", deg.abs());
    let zero = text.bytes().all(|b| b == b'0' || b == b'.');
    let h = if deg < 0.0 && !zero { neg } else { pos };
    format!("{text} {h}")
}

/// Parses `A,B` into two finite numbers.
fn parse_pair(s: &str) -> Result<(f64, f64)> {
    let bad = || Error::invalid("point", format!("`{s}`: expected two numbers as A,B"));
    let (a, b) = s.split_once(',').ok_or_else(bad)?;
    let a: f64 = a.trim().parse().map_err(|_| bad())?;
    let b: f64 = b.trim().parse().map_err(|_| bad())?;
    if !(a.is_finite() && b.is_finite()) {
        return Err(bad());
    }
    Ok((a, b))
}

/// Height at a CLI point: LAT,LON for geographic DEMs, X,Y for projected ones.
pub fn sample_point(dem: &Dem, a: f64, b: f64) -> f64 {
    if dem.is_geographic() {
        dem.height_at_native(b, a)
    } else {
        dem.height_at_native(a, b)
    }
}

/// The DEM's native bounds of its posts: (west, east, south, north).
fn native_bounds(dem: &Dem) -> (f64, f64, f64, f64) {
    let (x0, y0) = dem.native_of(0.0, 0.0);
    let (x1, y1) = dem.native_of((dem.cols() - 1) as f64, (dem.rows() - 1) as f64);
    (x0.min(x1), x0.max(x1), y0.min(y1), y0.max(y1))
}

/// An error for a CLI point `(a, b)` outside the DEM (see [`SampleArgs`]), or `Ok`.
fn check_inside(dem: &Dem, file: &std::path::Path, text: &str, a: f64, b: f64) -> Result<()> {
    let (w, e, s, n) = native_bounds(dem);
    let inside = |x: f64, y: f64| x >= w && x <= e && y >= s && y <= n;
    let geo = dem.is_geographic();
    let (x, y) = if geo { (b, a) } else { (a, b) };
    if inside(x, y) {
        return Ok(());
    }
    let what = if geo {
        let swapped = if inside(a, b) {
            format!("; points are LAT,LON: did you mean {b},{a}?")
        } else {
            "; points are LAT,LON".into()
        };
        format!("lat {s}..{n}, lon {w}..{e}{swapped}")
    } else {
        format!("x {w}..{e}, y {s}..{n}; points are X,Y in its own coordinates")
    };
    Err(Error::invalid(
        "point",
        format!("`{text}` lies outside {} ({what})", file.display()),
    ))
}

fn sample(a: SampleArgs) -> Result<()> {
    // Validate every point before printing anything.
    let pts = a
        .points
        .iter()
        .map(|p| parse_pair(p))
        .collect::<Result<Vec<_>>>()?;
    let dem = io::open(&a.file)?;
    for (text, &(x, y)) in a.points.iter().zip(&pts) {
        check_inside(&dem, &a.file, text, x, y)?;
    }
    let mut out = String::new();
    for (x, y) in pts {
        let h = sample_point(&dem, x, y);
        if h.is_nan() {
            out.push_str("nan\n");
        } else {
            out.push_str(&format!("{h:.3}\n"));
        }
    }
    print!("{out}");
    Ok(())
}

fn generate(a: GenerateArgs) -> Result<()> {
    let (w, h) = match a.size_m.split_once(',') {
        Some(_) => parse_pair(&a.size_m).map_err(|_| {
            Error::invalid(
                "--size-m",
                format!("`{}`: expected W or W,H in metres", a.size_m),
            )
        })?,
        None => {
            let w: f64 = a.size_m.trim().parse().map_err(|_| {
                Error::invalid(
                    "--size-m",
                    format!("`{}`: expected W or W,H in metres", a.size_m),
                )
            })?;
            (w, w)
        }
    };
    let preset = match a.preset {
        PresetArg::Smooth => synth::Preset::Smooth,
        PresetArg::Rough => synth::Preset::Rough,
    };
    let params = preset
        .params()
        .with_overrides(a.hurst, a.rolloff_m, a.std_m, a.base_m);
    crate::fsio::check_outputs(&[], &[("--out", &a.out)])?;
    let dem = synth::generate_from(preset, &params, w, h, a.cell_m, a.seed)?;
    crate::fsio::create_parent_dir(&a.out)?;
    io::save(&dem, &a.out)?;
    let s = dem.stats();
    println!(
        "wrote {} ({}×{} posts, {} m, {:.0} m × {:.0} m; height std {:.1} m, mean slope {:.2}°)",
        a.out.display(),
        dem.rows(),
        dem.cols(),
        a.cell_m,
        (dem.cols() - 1) as f64 * a.cell_m,
        (dem.rows() - 1) as f64 * a.cell_m,
        s.std_m,
        s.mean_slope_deg
    );
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::{hemisphere, parse_pair};

    #[test]
    fn hemispheres() {
        assert_eq!(hemisphere(-28.6, 'E', 'W'), "28.600000 W");
        assert_eq!(hemisphere(38.25, 'N', 'S'), "38.250000 N");
        assert_eq!(hemisphere(-1e-9, 'N', 'S'), "0.000000 N");
        assert_eq!(hemisphere(-0.5, 'N', 'S'), "0.500000 S");
    }

    #[test]
    fn pairs() {
        assert_eq!(parse_pair("47.2,-9.5").unwrap(), (47.2, -9.5));
        assert!(parse_pair("47.2").is_err());
        assert!(parse_pair("a,b").is_err());
        assert!(parse_pair("nan,1").is_err());
    }
}
