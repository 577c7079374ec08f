//! The values a backend's stages take and return (measurement, prediction, the update's
//! and the step's outcomes, moments), how a prediction diffuses ([`DiffusionMethod`])
//! and what a backend runs on ([`DeviceClass`]).

use serde::Serialize;

/// One terrain-height measurement: `y = alt − (agl − bias)` and its standard deviation
/// `σ = √(σ_alt² + σ_map²)` (m).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Measurement {
    /// Measured terrain height below the vehicle (m, DEM vertical datum).
    pub terrain_height_m: f64,
    /// Standard deviation of the terrain-height residual (m, > 0).
    pub sigma_m: f64,
}

/// What an update did.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct UpdateOutcome {
    /// False when the evidence collapsed and the density was left unchanged.
    pub applied: bool,
    /// `ln p(y | Y_{t−1})` (natural log of a density in 1/m); −∞ when not applied.
    pub log_evidence: f64,
    /// The largest log-likelihood over cells with mass, `m` above (≤ 0). Below about
    /// −12.5 (5σ) no cell explains the measurement well.
    pub max_log_likelihood: f64,
}

/// How the prediction's diffusion is computed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, serde::Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum DiffusionMethod {
    /// Separable passes for diagonal (in grid axes) covariances with kernels of at
    /// most [`AUTO_SEPARABLE_MAX_RADIUS`] taps per side; the FFT otherwise.
    #[default]
    Auto,
    /// Two 1-D passes (grid x then y). Errors for a correlated covariance.
    Separable,
    /// Zero-padded 2-D FFT convolution (any covariance).
    Fft,
    /// The literal O(N²) double sum of the paper's eq. 11; a test oracle for small
    /// grids (refused above [`MAX_DIRECT_CELLS`]).
    Direct,
}

/// The largest half-width (taps per side) for which `Auto` uses separable passes on
/// the CPU: the passes cost 2·(2r + 1) multiply-adds per cell against the FFT's
/// O(log N) per cell, so they win for short kernels only: up to about 20 taps.
pub const AUTO_SEPARABLE_MAX_RADIUS: usize = 20;
/// The largest grid the direct O(N²) prediction accepts.
pub const MAX_DIRECT_CELLS: usize = 20_000;

/// The moments of the density.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Moments {
    /// MMSE estimate (posterior mean), map frame (m).
    pub mean: [f64; 2],
    /// Covariance in the map frame (m²), `[[var_x, cov_xy], [cov_xy, var_y]]`.
    pub cov: [[f64; 2]; 2],
    /// Centre of the most probable cell, the maximum a posteriori (MAP) estimate on the
    /// grid (m, map frame). Named `mode`: "map" means the map frame everywhere else.
    pub mode: [f64; 2],
    /// Probability mass in the outer [`BORDER_CELLS`] rings of the grid.
    pub border_mass: f64,
    /// Backend-specific total of the unnormalised density (the CPU backend carries a
    /// scale factor instead of normalising; the GPU's f32 sum): diagnostic only, the
    /// other moments are normalised by it.
    pub mass: f64,
}

/// Width (cells) of the border ring whose mass [`Moments::border_mass`] reports.
pub const BORDER_CELLS: usize = 2;

/// What a backend computes on ([`Backend::kind`](super::Backend::kind)).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
#[non_exhaustive]
pub enum DeviceClass {
    /// The host's CPU: the f64 backend, or the f32 CPU ports of the shaders.
    Cpu,
    /// A GPU adapter other than a software one (discrete, integrated, virtual).
    HardwareGpu,
    /// A software GPU adapter that runs on the CPU (wgpu device type `Cpu`, e.g.
    /// lavapipe): correct, but slower than the CPU backend.
    SoftwareGpu,
}

impl std::fmt::Display for DeviceClass {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            DeviceClass::Cpu => "cpu",
            DeviceClass::HardwareGpu => "hardware gpu",
            DeviceClass::SoftwareGpu => "software gpu",
        })
    }
}

/// The inputs of one [`Backend::predict`](super::Backend::predict).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Prediction {
    /// Translation (m, map frame).
    pub shift: [f64; 2],
    /// Diffusion covariance (m², map frame).
    pub q: [[f64; 2]; 2],
    /// How the diffusion is computed.
    pub method: DiffusionMethod,
}

/// What [`Backend::run_step`](super::Backend::run_step) returns.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StepOutcome {
    /// The prediction's lost mass ([`Backend::predict`](super::Backend::predict)), when
    /// one was run.
    pub lost: Option<f64>,
    /// The update's outcome ([`Backend::update`](super::Backend::update)), when a
    /// measurement was given.
    pub update: Option<UpdateOutcome>,
    /// The moments after both ([`Backend::estimate`](super::Backend::estimate)).
    pub moments: Moments,
}
