//! Scenario files (TOML): everything a simulated flight needs.
//!
//! ```toml
//! name = "paper-rough"
//! description = "…"
//!
//! [terrain]                # synthetic …
//! preset = "rough"         # smooth | rough
//! seed = 7                 # terrain seed (the map is the same in every Monte Carlo run)
//! size_m = [5000.0, 5000.0]
//! cell_m = 90.0            # (0, 10000]
//! # hurst = 0.9 ; rolloff_m = 3000.0 ; std_m = 40.0 ; base_m = 500.0
//! #                        # optional overrides of the preset's fBm parameters
//! #                        # (Hurst (0, 2], roll-off [1, 1e7] m, std (0, 1e4] m, base ±1e4 m)
//! # … or a DEM file (then preset/seed/size_m/cell_m are not allowed):
//! # file = "data:N47E009.hgt"   # "data:" = $VTRN_DATA_DIR (default ../shared/data beside
//! #                              # the working directory or the scenario's repository);
//! #                              # other relative paths are relative to the scenario file
//! # center_lat = 47.25 ; center_lon = 9.34     (geographic DEMs)
//! # center_x = … ; center_y = …               (projected DEMs)
//! # window_m = [7000.0, 7000.0]               # crop around the centre
//!
//! [trajectory]
//! start_m = [0.0, -1800.0] # start, east/north offset from the terrain centre (m)
//! heading_deg = 0.0        # clockwise from north, [0, 360]
//! speed_mps = 30.0         # (0, 400]
//! altitude_m = 2000.0      # above the mean terrain height of the map (0, 20000]
//! duration_s = 120.0       # (0, 36000]
//! # waypoints_m = [[0, -1800], [0, 1800]]   # instead of heading/duration
//!
//! [camera]
//! width_px = 640 ; height_px = 480 ; fov_deg = 45.0 ; rate_hz = 1.0
//! pixel_sigma_px = 0.5
//! feature_density_per_km2 = 500.0   # the paper: 5 per 100 m × 100 m
//! scale = "footprint"      # VO ground plane: footprint (the plane fitted to the DEM
//!                          # over the footprint at the VO's estimate, default) |
//!                          # altimeter (level ground at the range below: the paper) |
//!                          # depth (no plane: each feature's depth from the DEM,
//!                          # translation by reprojection; needs source = "ahrs")
//! model = "points"         # points (default): the VO sees ground features with
//!                          # pixel_sigma_px Gaussian noise (feature_density_per_km2) |
//!                          # render: every frame is rendered from the DEM (sim::frames)
//!                          # and goes through the image front end (vision::frontend)
//! # With model = "render" (and for `vtrn simulate --frames`); ranges and defaults:
//! supersample = 2          # rays per pixel along each axis, [1, 4]
//! noise_dn = 2.0           # sensor noise 1σ in 8-bit counts, [0, 50]
//! sun_azimuth_deg = 150.0  # clockwise from north, [0, 360]
//! sun_elevation_deg = 40.0 # [5, 90]
//! texture_seed = 1         # the albedo texture (the same world in every run), [0, 2^63)
//! max_corners = 1000       # corners per frame of the front end, [16, 10000]
//!
//! [altimeter]
//! sigma_m = 5.0 ; bias_m = 0.7
//!
//! [faults]                # altimetry faults of the log (sim::faults; default none):
//! # offset_m = 30.0 ; offset_drift_mps = 0.05      altitude − DEM-datum offset, drift
//! # outlier_rate = 0.05 ; outlier_short_m = [10.0, 40.0]   short returns (canopy)
//! # dem_error_sigma_m = 3.0 ; dem_error_corr_m = 500.0 ; dem_error_seed = 1
//! #                       # a spatially correlated DEM error field
//!
//! [attitude]
//! source = "homography"   # homography (chained, as the paper) | ahrs
//! ahrs_sigma_deg = 0.1
//!
//! [ins]                   # the paper's Table 1 IMU (see `sim::ins`)
//!
//! [filter]                # a `pmf::FilterFile` without the prior mean and frame
//! [filter.prior]          # sigma_x, sigma_y: initial position error (drawn per run)
//! [filter.grid]
//! [filter.noise]          # odometry_sigma is added in quadrature to the VO covariance
//!
//! [baselines]
//! start = "fix"           # where pure INS and vision only start: fix (the TRN's drawn
//!                         # initial fix, default) | truth (drift only, as the paper's figures)
//!
//! [montecarlo]
//! runs = 200 ; seed = 1
//! ```
//!
//! Unknown keys are errors; every value is range-checked with an error naming its key.

use crate::error::{Error, FormatKind, Location, Result};
use crate::geo::LocalFrame;
use crate::pmf::config::{FilterFile, FrameConfig};
use crate::sim::faults::FaultsConfig;
use crate::sim::ins::ImuSpec;
use crate::terrain::{io, synth, Dem};
use crate::toml_input::{parse_toml, Range};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};
use std::sync::Arc;

/// A whole scenario.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Scenario {
    #[serde(default)]
    pub name: String,
    #[serde(default)]
    pub description: String,
    pub terrain: TerrainConfig,
    #[serde(default)]
    pub trajectory: TrajectoryConfig,
    #[serde(default)]
    pub camera: CameraConfig,
    #[serde(default)]
    pub altimeter: AltimeterConfig,
    /// `[faults]`: altimetry faults (left out of serialisations when there are none).
    #[serde(default, skip_serializing_if = "FaultsConfig::is_default")]
    pub faults: FaultsConfig,
    #[serde(default)]
    pub attitude: AttitudeConfig,
    #[serde(default)]
    pub ins: ImuSpec,
    #[serde(default)]
    pub filter: FilterFile,
    #[serde(default)]
    pub baselines: BaselinesConfig,
    #[serde(default)]
    pub montecarlo: MonteCarloConfig,
    /// Directory that relative terrain paths resolve against (not in the file).
    #[serde(skip)]
    pub base_dir: PathBuf,
}

/// `[terrain]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
#[serde(deny_unknown_fields)]
pub struct TerrainConfig {
    pub preset: Option<String>,
    pub seed: Option<u64>,
    pub size_m: Option<[f64; 2]>,
    pub cell_m: Option<f64>,
    /// Overrides of the preset's fBm parameters (see [`synth::FbmParams`]).
    pub hurst: Option<f64>,
    pub rolloff_m: Option<f64>,
    pub std_m: Option<f64>,
    pub base_m: Option<f64>,
    pub file: Option<String>,
    pub center_lat: Option<f64>,
    pub center_lon: Option<f64>,
    pub center_x: Option<f64>,
    pub center_y: Option<f64>,
    pub window_m: Option<[f64; 2]>,
}

/// `[trajectory]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TrajectoryConfig {
    pub start_m: [f64; 2],
    pub heading_deg: f64,
    pub speed_mps: f64,
    pub altitude_m: f64,
    pub duration_s: f64,
    pub waypoints_m: Option<Vec<[f64; 2]>>,
}

impl Default for TrajectoryConfig {
    fn default() -> Self {
        TrajectoryConfig {
            start_m: [0.0, -1800.0],
            heading_deg: 0.0,
            speed_mps: 30.0,
            altitude_m: 2000.0,
            duration_s: 120.0,
            waypoints_m: None,
        }
    }
}

/// `[camera]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CameraConfig {
    pub width_px: u32,
    pub height_px: u32,
    pub fov_deg: f64,
    pub rate_hz: f64,
    pub pixel_sigma_px: f64,
    pub feature_density_per_km2: f64,
    /// Where the VO's metric scale (the plane distance d) comes from.
    pub scale: VoScale,
    /// What the VO sees: simulated feature pixels or rendered frames.
    pub model: FrameModel,
    /// Rendered frames: rays per pixel along each axis ([`CameraConfig::SUPERSAMPLE`]).
    pub supersample: u32,
    /// Rendered frames: sensor noise 1σ, 8-bit counts ([`CameraConfig::NOISE_DN`]).
    pub noise_dn: f64,
    /// Rendered frames: sun azimuth, degrees clockwise from north.
    pub sun_azimuth_deg: f64,
    /// Rendered frames: sun elevation, degrees ([`CameraConfig::SUN_ELEVATION`]).
    pub sun_elevation_deg: f64,
    /// Rendered frames: seed of the albedo texture (fixed across Monte Carlo runs, like
    /// the terrain).
    pub texture_seed: u64,
    /// Rendered frames: most corners per frame of the image front end
    /// ([`CameraConfig::MAX_CORNERS`]).
    pub max_corners: u32,
}

/// What the simulated camera gives the VO (`[camera] model`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum FrameModel {
    /// The pixels of random ground features (`feature_density_per_km2`) with
    /// `pixel_sigma_px` Gaussian noise, associated by identity (the paper's model).
    #[default]
    Points,
    /// Frames rendered from the DEM ([`crate::sim::frames`]), associated by the image
    /// front end ([`crate::vision::frontend`]) and solved with MSAC: the whole chain
    /// from pixels.
    Render,
}

impl CameraConfig {
    /// The renderer's options of this camera.
    pub fn render_options(&self) -> crate::sim::frames::RenderOptions {
        crate::sim::frames::RenderOptions {
            supersample: self.supersample,
            noise_dn: self.noise_dn,
            sun_azimuth_deg: self.sun_azimuth_deg,
            sun_elevation_deg: self.sun_elevation_deg,
            texture_seed: self.texture_seed,
            ..Default::default()
        }
    }
}

/// The VO's metric scale source.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum VoScale {
    /// The plane fitted to the DEM over the camera footprint around the VO's own
    /// dead-reckoned position from the true start: the plane the homography actually
    /// fits (default; its normal and perpendicular distance, see
    /// [`crate::sim::flight::footprint_plane`]). With rendered frames, whose corners
    /// spread evenly over the image rather than the ground, the plane is fitted to the
    /// ground seen by a 9 × 9 grid of pixels
    /// ([`crate::sim::frames::Renderer::image_ground_plane`]). That position stands in
    /// for the TRN-aided one a real system would use; it is never the initial fix,
    /// whose error would bias the scale over relief.
    #[default]
    Footprint,
    /// `d` = the radar altimeter's range below the camera (the paper): biased by the
    /// difference between the terrain below and the mean of the visible terrain.
    Altimeter,
    /// No plane: each feature's depth from the DEM along its ray from the VO's
    /// position, and the translation by reprojection least squares
    /// ([`crate::vision::terrain_vo`]); removes the homography's parallax bias over
    /// relief. Needs `[attitude] source = "ahrs"`.
    Depth,
}

impl Default for CameraConfig {
    fn default() -> Self {
        CameraConfig {
            width_px: 640,
            height_px: 480,
            fov_deg: 45.0,
            rate_hz: 1.0,
            pixel_sigma_px: 0.5,
            feature_density_per_km2: 500.0,
            scale: VoScale::Footprint,
            model: FrameModel::Points,
            supersample: 2,
            noise_dn: 2.0,
            sun_azimuth_deg: 150.0,
            sun_elevation_deg: 40.0,
            texture_seed: 1,
            max_corners: 1000,
        }
    }
}

/// `[altimeter]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct AltimeterConfig {
    pub sigma_m: f64,
    pub bias_m: f64,
}

impl Default for AltimeterConfig {
    fn default() -> Self {
        AltimeterConfig {
            sigma_m: 5.0,
            bias_m: 0.7,
        }
    }
}

/// Where the VO gets its attitude.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum AttitudeSource {
    /// Chained from the homography rotations (the paper).
    #[default]
    Homography,
    /// An attitude sensor with `ahrs_sigma_deg` noise per axis.
    Ahrs,
}

/// `[attitude]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct AttitudeConfig {
    pub source: AttitudeSource,
    pub ahrs_sigma_deg: f64,
}

impl Default for AttitudeConfig {
    fn default() -> Self {
        AttitudeConfig {
            source: AttitudeSource::Homography,
            ahrs_sigma_deg: 0.1,
        }
    }
}

/// Where the pure-INS and vision-only baselines start.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum BaselineStart {
    /// At the run's initial fix, the TRN prior mean drawn around the true start with the
    /// `[filter.prior]` sigmas: every navigator knows only the fix GPS last gave, so the
    /// baselines carry its error (plus their drift) and the comparison is like for like.
    #[default]
    Fix,
    /// At the true start: the baselines' error is their drift alone (the paper's figures),
    /// while the TRN still starts from the drawn fix.
    Truth,
}

/// `[baselines]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
#[serde(deny_unknown_fields, default)]
pub struct BaselinesConfig {
    pub start: BaselineStart,
}

/// `[montecarlo]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct MonteCarloConfig {
    pub runs: usize,
    pub seed: u64,
}

impl Default for MonteCarloConfig {
    fn default() -> Self {
        MonteCarloConfig { runs: 200, seed: 1 }
    }
}

/// The built-in scenarios, by name (the files in `scenarios/`).
pub const BUILTIN: [(&str, &str); 2] = [
    (
        "paper-rough",
        include_str!("../../scenarios/paper-rough.toml"),
    ),
    (
        "paper-smooth",
        include_str!("../../scenarios/paper-smooth.toml"),
    ),
];

/// The terrain of a scenario: the DEM and its map-frame centre. The DEM is shared
/// (`Arc`): every run of a Monte Carlo and every backend uses the same one, so a GPU
/// uploads it once per process.
#[derive(Debug, Clone)]
pub struct Terrain {
    pub dem: Arc<Dem>,
    /// Map-frame centre of the scenario's window (m).
    pub center: [f64; 2],
    /// Mean terrain height of the map (m), the reference of `trajectory.altitude_m`.
    pub mean_height_m: f64,
    /// The albedo texels over the flight's corridor, computed on the first rendered
    /// flight and shared by the others (a cache: the texture is a pure function of
    /// the texture seed, see [`crate::sim::frames::AlbedoCache`]).
    pub albedo: Arc<std::sync::OnceLock<Arc<crate::sim::frames::AlbedoCache>>>,
}

impl Scenario {
    /// Parses and validates scenario TOML; `path` names it in errors and is the base
    /// for relative terrain paths.
    pub fn parse(text: &str, path: &Path) -> Result<Scenario> {
        let mut s: Scenario = parse_toml(text, path)?;
        check_shapes(text, path)?;
        s.base_dir = path.parent().map(Path::to_path_buf).unwrap_or_default();
        s.validate(path)?;
        Ok(s)
    }

    /// Reads a scenario file, or a built-in scenario by name (`paper-rough`,
    /// `paper-smooth`) when no file of that name exists.
    pub fn load(path: &Path) -> Result<Scenario> {
        if !path.exists() {
            if let Some((_, text)) = BUILTIN.iter().find(|(n, _)| Path::new(n) == path) {
                return Scenario::parse(
                    text,
                    Path::new("scenarios")
                        .join(format!("{}.toml", path.display()))
                        .as_path(),
                );
            }
        }
        if !path.exists() && path.extension().is_none() && path.components().count() == 1 {
            let names: Vec<&str> = BUILTIN.iter().map(|(n, _)| *n).collect();
            return Err(Error::invalid(
                "scenario",
                format!(
                    "`{}` is neither a file nor a built-in scenario ({}){}",
                    path.display(),
                    names.join(", "),
                    scenario_files_hint(path)
                ),
            ));
        }
        let text = crate::fsio::read_text(path)?;
        Scenario::parse(&text, path)
    }

    /// The built-in paper-rough scenario.
    pub fn builtin_default() -> Scenario {
        Scenario::parse(BUILTIN[0].1, Path::new("scenarios/paper-rough.toml"))
            .expect("the built-in scenario is valid")
    }

    fn validate(&self, path: &Path) -> Result<()> {
        self.terrain.validate(path)?;
        self.trajectory.validate(path)?;
        self.camera.validate(path)?;
        AltimeterConfig::SIGMA.check(path, "altimeter.sigma_m", self.altimeter.sigma_m)?;
        AltimeterConfig::BIAS.check(path, "altimeter.bias_m", self.altimeter.bias_m)?;
        self.faults.validate(path)?;
        AttitudeConfig::AHRS_SIGMA.check(
            path,
            "attitude.ahrs_sigma_deg",
            self.attitude.ahrs_sigma_deg,
        )?;
        self.ins.validate(path)?;
        if self.camera.scale == VoScale::Depth && self.attitude.source != AttitudeSource::Ahrs {
            return Err(key_error(
                path,
                "camera.scale",
                "\"depth\" needs both frames' attitudes: set [attitude] source = \"ahrs\"",
            ));
        }
        if self.filter.prior.has_mean() {
            return Err(key_error(
                path,
                "filter.prior",
                "the prior mean is drawn per run around the true start; give only sigma_x, sigma_y",
            ));
        }
        if self.filter.frame.is_some() {
            return Err(key_error(
                path,
                "filter.frame",
                "the local frame of a scenario is its terrain's (center_lat/center_lon)",
            ));
        }
        self.filter.validate_tuning_prefixed(path, "filter.")?;
        MonteCarloConfig::RUNS.check(path, "montecarlo.runs", self.montecarlo.runs as f64)
    }

    /// Resolves a terrain file name: `data:NAME` in `$VTRN_DATA_DIR` when it is set and
    /// not empty;
    /// otherwise in `../shared/data` beside the working directory, then beside the
    /// repository the scenario file sits in (`<scenario dir>/../../shared/data`), the
    /// first that has the file. An absolute path is taken as is, anything else relative
    /// to the scenario file's directory. A `data:` file found nowhere is an error that
    /// lists where it looked and names `VTRN_DATA_DIR`.
    pub fn resolve_file(&self, f: &str) -> Result<PathBuf> {
        let Some(name) = f.strip_prefix("data:") else {
            let p = PathBuf::from(f);
            return Ok(if p.is_absolute() {
                p
            } else {
                self.base_dir.join(p)
            });
        };
        let tried: Vec<PathBuf> = match data_dir_env() {
            Some(d) => vec![d.join(name)],
            None => vec![
                PathBuf::from("../shared/data").join(name),
                self.base_dir.join("../../shared/data").join(name),
            ],
        };
        if let Some(p) = tried.iter().find(|p| p.is_file()) {
            return Ok(p.clone());
        }
        let list: Vec<String> = tried.iter().map(|p| p.display().to_string()).collect();
        Err(Error::invalid(
            "terrain.file",
            format!(
                "`{f}`: no such file in {}{}; set VTRN_DATA_DIR to the folder that holds {name}",
                list.join(" or "),
                if data_dir_env().is_some() {
                    " (from VTRN_DATA_DIR)"
                } else {
                    ""
                }
            ),
        ))
    }

    /// Builds (synthetic) or reads and crops (file) the terrain.
    pub fn terrain(&self) -> Result<Terrain> {
        let t = &self.terrain;
        let dem = if let Some(preset) = &t.preset {
            let p = if preset == "smooth" {
                synth::Preset::Smooth
            } else {
                synth::Preset::Rough
            };
            let [w, h] = t.size_m.unwrap_or(TerrainConfig::DEFAULT_SIZE_M);
            let params = p
                .params()
                .with_overrides(t.hurst, t.rolloff_m, t.std_m, t.base_m);
            synth::generate_from(
                p,
                &params,
                w,
                h,
                t.cell_m.unwrap_or(TerrainConfig::DEFAULT_CELL_M),
                t.seed.unwrap_or(1),
            )?
        } else {
            let file = self.resolve_file(t.file.as_deref().unwrap_or_default())?;
            let dem = io::open(&file)?;
            let [w, h] = t.window_m.unwrap_or(TerrainConfig::DEFAULT_WINDOW_M);
            let (dem, c) = match (t.center_lat, t.center_lon, t.center_x, t.center_y) {
                (Some(lat), Some(lon), None, None) => {
                    let dem = dem.with_frame(LocalFrame::new(lat, lon))?;
                    (dem, [0.0, 0.0])
                }
                (None, None, Some(x), Some(y)) => (dem, [x, y]),
                (None, None, None, None) => {
                    let (xa, xb, ya, yb) = dem.map_extent();
                    (dem, [(xa + xb) / 2.0, (ya + yb) / 2.0])
                }
                _ => {
                    return Err(Error::invalid(
                        "terrain centre",
                        "give both center_lat and center_lon, or both center_x and center_y",
                    ))
                }
            };
            dem.crop(c[0], c[1], w / 2.0, h / 2.0)?
        };
        let (xa, xb, ya, yb) = dem.map_extent();
        let stats = dem.stats();
        if stats.void_fraction > 0.5 {
            return Err(Error::invalid(
                "terrain",
                format!("{:.0} % of the window is void", stats.void_fraction * 100.0),
            ));
        }
        Ok(Terrain {
            center: [(xa + xb) / 2.0, (ya + yb) / 2.0],
            mean_height_m: stats.mean_m,
            dem: Arc::new(dem),
            albedo: Arc::default(),
        })
    }
}

/// A bad value of `key` in `path`.
fn key_error(path: &Path, key: &str, why: impl Into<String>) -> Error {
    Error::format(path, Location::Key(key.into()), FormatKind::BadValue, why)
}

impl TerrainConfig {
    /// Synthetic map sizes: 100 m (a few DEM cells) to 1000 km per side.
    pub const SIZE: Range = Range::closed(100.0, 1e6, "m");
    /// Synthetic cell size: 0.1 m (finer is no DEM) to 10 km.
    pub const CELL: Range = Range::closed(0.1, 1e4, "m");
    /// Default synthetic map size (m), east and north.
    pub const DEFAULT_SIZE_M: [f64; 2] = [5000.0, 5000.0];
    /// Default synthetic cell size (m): the paper's 3″ DTED.
    pub const DEFAULT_CELL_M: f64 = 90.0;
    /// Default crop window around the centre of a DEM file (m).
    pub const DEFAULT_WINDOW_M: [f64; 2] = [7000.0, 7000.0];
    /// fBm Hurst exponent: positive (fractal), at most 2 (smoother is no longer fBm).
    pub const HURST: Range = Range::above(0.0, 2.0, "");
    /// fBm roll-off wavelength.
    pub const ROLLOFF: Range = Range::closed(1.0, 1e7, "m");
    /// Height standard deviation.
    pub const STD: Range = Range::above(0.0, 1e4, "m");
    /// Base height.
    pub const BASE: Range = Range::closed(-1e4, 1e4, "m");

    fn validate(&self, path: &Path) -> Result<()> {
        match (&self.file, &self.preset) {
            (Some(_), None) => self.validate_file(path),
            (None, Some(p)) => self.validate_synthetic(path, p),
            (Some(_), Some(_)) => Err(key_error(
                path,
                "terrain",
                "give either `preset` (synthetic) or `file` (a DEM), not both",
            )),
            (None, None) => Err(Error::format(
                path,
                Location::Key("terrain".into()),
                FormatKind::Missing,
                "give either `preset` (synthetic) or `file` (a DEM)",
            )),
        }
    }

    fn validate_file(&self, path: &Path) -> Result<()> {
        if self.seed.is_some()
            || self.size_m.is_some()
            || self.cell_m.is_some()
            || self.hurst.is_some()
            || self.rolloff_m.is_some()
            || self.std_m.is_some()
            || self.base_m.is_some()
        {
            return Err(key_error(
                path,
                "terrain",
                "seed/size_m/cell_m/hurst/rolloff_m/std_m/base_m are for synthetic terrain; a file has its own",
            ));
        }
        let geo = self.center_lat.is_some() || self.center_lon.is_some();
        let proj = self.center_x.is_some() || self.center_y.is_some();
        if geo && proj {
            return Err(key_error(
                path,
                "terrain",
                "give center_lat/lon or center_x/y, not both",
            ));
        }
        if let Some(la) = self.center_lat {
            FrameConfig::LAT.check(path, "terrain.center_lat", la)?;
        }
        if let Some(w) = self.window_m {
            TerrainConfig::SIZE.check(path, "terrain.window_m", w[0])?;
            TerrainConfig::SIZE.check(path, "terrain.window_m", w[1])?;
        }
        Ok(())
    }

    fn validate_synthetic(&self, path: &Path, preset: &str) -> Result<()> {
        if preset != "smooth" && preset != "rough" {
            return Err(key_error(
                path,
                "terrain.preset",
                format!("`{preset}`: expected smooth or rough"),
            ));
        }
        for (k, v, range) in [
            ("terrain.hurst", self.hurst, TerrainConfig::HURST),
            ("terrain.rolloff_m", self.rolloff_m, TerrainConfig::ROLLOFF),
            ("terrain.std_m", self.std_m, TerrainConfig::STD),
            ("terrain.base_m", self.base_m, TerrainConfig::BASE),
        ] {
            if let Some(v) = v {
                range.check(path, k, v)?;
            }
        }
        let [w, h] = self.size_m.unwrap_or(TerrainConfig::DEFAULT_SIZE_M);
        TerrainConfig::SIZE.check(path, "terrain.size_m", w)?;
        TerrainConfig::SIZE.check(path, "terrain.size_m", h)?;
        TerrainConfig::CELL.check(
            path,
            "terrain.cell_m",
            self.cell_m.unwrap_or(TerrainConfig::DEFAULT_CELL_M),
        )
    }
}

impl TrajectoryConfig {
    /// Heading, clockwise from north.
    pub const HEADING: Range = Range::closed(0.0, 360.0, "degrees");
    /// Ground speed: positive, at most 400 m/s (beyond any UAV).
    pub const SPEED: Range = Range::above(0.0, 400.0, "m/s");
    /// Altitude above the map's mean height: positive, at most 20 km.
    pub const ALTITUDE: Range = Range::above(0.0, 20_000.0, "m");
    /// Duration: positive, at most 10 h.
    pub const DURATION: Range = Range::above(0.0, 36_000.0, "s");
    /// A waypoint's distance from the map's centre along each axis: at most 1000 km
    /// (the largest synthetic map, [`TerrainConfig::SIZE`]).
    pub const WAYPOINT_M: Range = Range::closed(0.0, 1e6, "m");

    fn validate(&self, path: &Path) -> Result<()> {
        TrajectoryConfig::HEADING.check(path, "trajectory.heading_deg", self.heading_deg)?;
        TrajectoryConfig::SPEED.check(path, "trajectory.speed_mps", self.speed_mps)?;
        TrajectoryConfig::ALTITUDE.check(path, "trajectory.altitude_m", self.altitude_m)?;
        TrajectoryConfig::DURATION.check(path, "trajectory.duration_s", self.duration_s)?;
        if let Some(w) = &self.waypoints_m {
            if w.len() < 2 {
                return Err(key_error(
                    path,
                    "trajectory.waypoints_m",
                    "need at least 2 waypoints",
                ));
            }
            self.validate_waypoints(path, w)?;
        }
        Ok(())
    }

    /// Waypoints within ±[`TrajectoryConfig::WAYPOINT_M`] of the map's centre, and a
    /// path that takes at most [`TrajectoryConfig::DURATION`]'s 10 h at `speed_mps`
    /// (checked before the track's samples are allocated).
    fn validate_waypoints(&self, path: &Path, w: &[[f64; 2]]) -> Result<()> {
        let key = "trajectory.waypoints_m";
        for p in w {
            for v in p {
                TrajectoryConfig::WAYPOINT_M.check(path, key, v.abs())?;
            }
        }
        let length: f64 = w
            .windows(2)
            .map(|s| (s[1][0] - s[0][0]).hypot(s[1][1] - s[0][1]))
            .sum();
        let secs = length / self.speed_mps;
        if !TrajectoryConfig::DURATION.contains(secs) && secs > 0.0 {
            return Err(key_error(
                path,
                key,
                format!(
                    "the path is {length:.0} m long: {secs:.0} s at speed_mps = {}, more than the 36000 s a flight may last",
                    self.speed_mps
                ),
            ));
        }
        Ok(())
    }
}

/// The keys of `[trajectory]` that a `waypoints_m` path replaces (they would be
/// silently ignored beside it).
const NOT_WITH_WAYPOINTS: [&str; 3] = ["start_m", "heading_deg", "duration_s"];

/// What the typed parse lets through: a pair (`size_m`, `window_m`, `start_m`, each
/// waypoint) of another length than 2 (serde reads the first two and drops the rest),
/// and `waypoints_m` beside the keys it replaces.
fn check_shapes(text: &str, path: &Path) -> Result<()> {
    let Ok(table) = text.parse::<toml::Table>() else {
        return Ok(());
    };
    let pair = |key: &str, v: &toml::Value| match v.as_array() {
        Some(a) if a.len() != 2 => Err(key_error(
            path,
            key,
            format!("{} numbers: expected 2 (east, north)", a.len()),
        )),
        _ => Ok(()),
    };
    for (section, key) in [
        ("terrain", "size_m"),
        ("terrain", "window_m"),
        ("trajectory", "start_m"),
    ] {
        if let Some(v) = table.get(section).and_then(|t| t.get(key)) {
            pair(&format!("{section}.{key}"), v)?;
        }
    }
    let Some(tr) = table.get("trajectory") else {
        return Ok(());
    };
    if let Some(w) = tr.get("waypoints_m").and_then(|w| w.as_array()) {
        for p in w {
            pair("trajectory.waypoints_m", p)?;
        }
        if let Some(k) = NOT_WITH_WAYPOINTS.iter().find(|k| tr.get(**k).is_some()) {
            return Err(key_error(
                path,
                &format!("trajectory.{k}"),
                "waypoints_m gives the path (start, direction and length): remove one of them",
            ));
        }
    }
    Ok(())
}

impl CameraConfig {
    /// Image width and height: 16 px (enough for a homography) to 16384 px.
    pub const SIZE: Range = Range::closed(16.0, 16384.0, "px");
    /// Horizontal field of view.
    pub const FOV: Range = Range::closed(1.0, 150.0, "degrees");
    /// Frame rate: one frame per 100 s to 100 Hz.
    pub const RATE: Range = Range::closed(0.01, 100.0, "Hz");
    /// Pixel noise 1σ: none up to 20 px.
    pub const PIXEL_SIGMA: Range = Range::closed(0.0, 20.0, "px");
    /// Feature density: positive, at most 1e5 per km² (one per 10 m²).
    pub const FEATURE_DENSITY: Range = Range::above(0.0, 1e5, "per km²");
    /// Supersampling: 1 to 4 rays per pixel along each axis.
    pub const SUPERSAMPLE: Range = Range::closed(1.0, 4.0, "");
    /// Sensor noise: none up to 50 counts of 255.
    pub const NOISE_DN: Range = Range::closed(0.0, 50.0, "counts");
    /// Sun azimuth.
    pub const SUN_AZIMUTH: Range = Range::closed(0.0, 360.0, "degrees");
    /// Sun elevation: 5° (long shadows, no cast shadows are rendered) to the zenith.
    pub const SUN_ELEVATION: Range = Range::closed(5.0, 90.0, "degrees");
    /// Corners per frame: a homography needs a dozen; beyond 10000 only time grows.
    pub const MAX_CORNERS: Range = Range::closed(16.0, 10000.0, "");

    fn validate(&self, path: &Path) -> Result<()> {
        CameraConfig::SIZE.check(path, "camera.width_px", self.width_px as f64)?;
        CameraConfig::SIZE.check(path, "camera.height_px", self.height_px as f64)?;
        CameraConfig::FOV.check(path, "camera.fov_deg", self.fov_deg)?;
        CameraConfig::RATE.check(path, "camera.rate_hz", self.rate_hz)?;
        CameraConfig::PIXEL_SIGMA.check(path, "camera.pixel_sigma_px", self.pixel_sigma_px)?;
        CameraConfig::FEATURE_DENSITY.check(
            path,
            "camera.feature_density_per_km2",
            self.feature_density_per_km2,
        )?;
        CameraConfig::SUPERSAMPLE.check(path, "camera.supersample", self.supersample as f64)?;
        CameraConfig::NOISE_DN.check(path, "camera.noise_dn", self.noise_dn)?;
        CameraConfig::SUN_AZIMUTH.check(path, "camera.sun_azimuth_deg", self.sun_azimuth_deg)?;
        CameraConfig::SUN_ELEVATION.check(
            path,
            "camera.sun_elevation_deg",
            self.sun_elevation_deg,
        )?;
        CameraConfig::MAX_CORNERS.check(path, "camera.max_corners", self.max_corners as f64)
    }
}

impl AltimeterConfig {
    /// Altimeter noise 1σ: 1 mm (the filter divides by σ²) to 1 km.
    pub const SIGMA: Range = Range::closed(1e-3, 1000.0, "m");
    /// Altimeter bias: ±1 km.
    pub const BIAS: Range = Range::closed(-1000.0, 1000.0, "m");
}

impl AttitudeConfig {
    /// AHRS noise 1σ per axis: none up to 30°.
    pub const AHRS_SIGMA: Range = Range::closed(0.0, 30.0, "degrees");
}

impl MonteCarloConfig {
    /// Runs: at least 1, at most a million.
    pub const RUNS: Range = Range::closed(1.0, 1e6, "runs");

    /// Checks a number of runs given elsewhere (`vtrn montecarlo --runs`) against
    /// [`MonteCarloConfig::RUNS`].
    pub fn check_runs(runs: usize) -> Result<()> {
        if (1..=1_000_000).contains(&runs) {
            return Ok(());
        }
        Err(Error::invalid(
            "--runs",
            format!("{runs}: expected 1..=1000000 runs"),
        ))
    }
}

/// For a name that is neither a file nor a built-in: `; did you mean
/// scenarios/NAME.toml?` when that file exists in `./scenarios`, else the scenario files
/// found there (`; scenarios/ has a.toml, b.toml`), else nothing.
fn scenario_files_hint(name: &Path) -> String {
    let dir = Path::new("scenarios");
    let guess = dir.join(name).with_extension("toml");
    if guess.is_file() {
        return format!("; did you mean {}?", guess.display());
    }
    let mut files: Vec<String> = std::fs::read_dir(dir)
        .into_iter()
        .flatten()
        .flatten()
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .filter(|f| f.ends_with(".toml"))
        .collect();
    files.sort();
    if files.is_empty() {
        String::new()
    } else {
        format!("; scenarios/ has {}", files.join(", "))
    }
}

/// `$VTRN_DATA_DIR`, when it is set and not empty (an empty value counts as unset).
pub fn data_dir_env() -> Option<PathBuf> {
    std::env::var_os("VTRN_DATA_DIR")
        .filter(|d| !d.is_empty())
        .map(PathBuf::from)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn builtins_parse_and_errors_name_keys() {
        for (name, text) in BUILTIN {
            let s = Scenario::parse(text, Path::new(name)).unwrap();
            assert!(s.camera.fov_deg == 45.0, "{name}");
        }
        let p = Path::new("s.toml");
        let e = Scenario::parse(
            "[terrain]\npreset = \"rough\"\n[camera]\nfov_deg = 500\n",
            p,
        )
        .unwrap_err();
        assert!(e.to_string().contains("camera.fov_deg"), "{e}");
        let e = Scenario::parse("[terrain]\npreset = \"bumpy\"\n", p).unwrap_err();
        assert!(e.to_string().contains("terrain.preset"), "{e}");
        let e =
            Scenario::parse("[terrain]\npreset = \"rough\"\n[camera]\nzoom = 2\n", p).unwrap_err();
        assert!(
            e.to_string().contains("zoom") && e.to_string().contains("line 4"),
            "{e}"
        );
        let e = Scenario::parse("[trajectory]\nspeed_mps = 30\n", p).unwrap_err();
        assert!(e.to_string().contains("terrain"), "{e}");
        let e = Scenario::parse(
            "[terrain]\npreset = \"rough\"\n[filter.prior]\nx = 1\ny = 2\n",
            p,
        )
        .unwrap_err();
        assert!(e.to_string().contains("filter.prior"), "{e}");
        let e = Scenario::parse(
            "[baselines]\nstart = \"gps\"\n[terrain]\npreset = \"rough\"\n",
            p,
        )
        .unwrap_err();
        assert!(e.to_string().contains("gps"), "{e}");
    }

    #[test]
    fn terrain_overrides_are_checked_and_change_the_map() {
        let p = Path::new("s.toml");
        for (k, v) in [
            ("hurst", "2.5"),
            ("rolloff_m", "0.5"),
            ("std_m", "0"),
            ("base_m", "2e4"),
        ] {
            let e = Scenario::parse(&format!("[terrain]\npreset = \"smooth\"\n{k} = {v}\n"), p)
                .unwrap_err();
            assert!(e.to_string().contains(&format!("terrain.{k}")), "{e}");
        }
        let e = Scenario::parse("[terrain]\nfile = \"a.hgt\"\nstd_m = 10\n", p).unwrap_err();
        assert!(e.to_string().contains("synthetic"), "{e}");
        let base = "[terrain]\npreset = \"smooth\"\nsize_m = [2000.0, 2000.0]\n";
        let plain = Scenario::parse(base, p).unwrap().terrain().unwrap();
        let same = Scenario::parse(&format!("{base}std_m = 22.0\n"), p)
            .unwrap()
            .terrain()
            .unwrap();
        assert_eq!(
            plain.dem.format, same.dem.format,
            "an override equal to the preset"
        );
        let t = Scenario::parse(&format!("{base}std_m = 44.0\nhurst = 0.9\n"), p)
            .unwrap()
            .terrain()
            .unwrap();
        let (a, b) = (plain.dem.stats(), t.dem.stats());
        assert!((b.std_m - 44.0).abs() < 1e-3, "{}", b.std_m);
        assert!(b.mean_slope_deg > 2.0 * a.mean_slope_deg);
        assert!(
            t.dem.format.contains("H 0.9") && t.dem.format.contains("std 44"),
            "{}",
            t.dem.format
        );
    }
}
