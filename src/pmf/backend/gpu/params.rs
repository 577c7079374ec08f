//! Rust copies of the shaders' parameter structs (in `shaders/common.wgsl` when several
//! shaders share one, else in the shader's file), of [`Bases`], and of `common.wgsl`'s
//! constants.
//!
//! Every struct here is `#[repr(C)]`, made of 4-byte scalars only, and padded to a
//! multiple of 16 bytes, so its WGSL uniform layout (as the first field of an item,
//! whose second field must start at a multiple of 16) is the plain field order. Each says
//! which WGSL struct it mirrors: keep the two in sync (the naga test checks the sizes).

use bytemuck::{Pod, Zeroable};

/// Invocations per workgroup of every shader. Keep in sync with `WG` in
/// `shaders/common.wgsl`.
pub const WG: u32 = 256;
/// "No likelihood" (outside the DEM or next to a void). Keep in sync with `NO_LL`.
pub const NO_LL: f32 = -3.0e38;
/// Valid log-likelihoods are clamped to at least this. Keep in sync with `LL_FLOOR`.
pub const LL_FLOOR: f32 = -1.0e37;
/// Sentinel of a void DEM post after upload. Any post below [`VOID_TEST`] is a void.
pub const VOID_POST: f32 = -1.0e30;
/// Keep in sync with `VOID_TEST`.
pub const VOID_TEST: f32 = -1.0e29;
/// "No index". Keep in sync with `NONE`.
pub const NONE: u32 = u32::MAX;
/// Largest half-width (taps per side) the separable shaders' workgroup tiles hold:
/// 64 keeps `conv_y`'s tile, `CONV_Y_COLS × (CONV_Y_ROWS + 2R)` f32 = 12 KiB, within
/// the 16 KiB of workgroup memory vtrn requires of an adapter. Keep in sync with
/// `GPU_SEPARABLE_TILE_RADIUS` in `shaders/common.wgsl`.
pub const GPU_SEPARABLE_TILE_RADIUS: usize = 64;
/// Columns × rows of one `conv_y` output tile. Keep in sync with `CONV_Y_COLS/ROWS`.
pub const CONV_Y_COLS: u32 = 16;
/// See [`CONV_Y_COLS`].
pub const CONV_Y_ROWS: u32 = 64;
/// Side of one `conv2d` output tile. Keep in sync with `CONV2D_TILE`.
pub const CONV2D_TILE: u32 = 16;
/// Workgroup-memory values of one `conv2d` input tile: `(TILE + 2rx)·(TILE + 2ry)` must
/// not exceed this (radius 22 for a round kernel). Keep in sync with `CONV2D_SHARED`.
pub const CONV2D_SHARED: usize = 3600;
/// Taps of a `conv2d` kernel staged in workgroup memory beside its tile (up to 21 × 21;
/// larger kernels are read from storage). Keep in sync with `CONV2D_TAPS`.
pub const CONV2D_TAPS: usize = 496;

/// Below this f32 sum S0 the update normalises with the `ln p` shift instead (see
/// [`update_mode`]). Keep in sync with `MIN_UPDATE_SUM` in `shaders/common.wgsl`.
pub const MIN_UPDATE_SUM: f32 = 1e-20;

/// Indices into the scalars buffer (f32 × [`N_SCALARS`]).
pub mod slot {
    /// max ℓ over cells with mass (written with [`MAX_LL_PLUS_LN_P`] by `reduce_max`).
    pub const MAX_LL: u32 = 0;
    /// max (ℓ + ln p) over cells with mass.
    pub const MAX_LL_PLUS_LN_P: u32 = 1;
    /// S0 = Σ p·exp(ℓ − max ℓ) of the update (written with [`UPDATE_SUM_LN_P`] by
    /// `reduce_sum2`).
    pub const UPDATE_SUM: u32 = 2;
    /// S1 = Σ exp(ℓ + ln p − max(ℓ + ln p)), the fallback normaliser.
    pub const UPDATE_SUM_LN_P: u32 = 3;
    /// Σ p before the prediction's convolution (only when the host does not know it
    /// from the last moments).
    pub const SUM_BEFORE: u32 = 4;
    /// Σ p after the prediction's convolution, or of a re-gridded density.
    pub const SUM_AFTER: u32 = 5;
    /// Σ p of the `mass_outside` check (written with [`MASS_OUT`] by `reduce_sum2`).
    pub const MASS_TOTAL: u32 = 6;
    /// Σ p over the cells outside the kept region.
    pub const MASS_OUT: u32 = 7;
}
/// Length of the scalars buffer.
pub const N_SCALARS: usize = 8;

/// Mirrors `Bases` in `shaders/common.wgsl` (keep in sync): where one item of a
/// dispatch (one filter) finds its data in the engine's shared buffers. Each shader's
/// binding 0 is an array of `Item { p: <its params>, b: Bases }`; the indices inside the
/// params (`out_index`, `tap_offset`, `sum_index`, …) are relative to these bases.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Pod, Zeroable)]
pub struct Bases {
    /// The item's workgroups (its grid-stride); the dispatch's x count is the largest
    /// item's, and workgroups with `wid.x ≥ groups` return at once.
    pub groups: u32,
    /// First cell, in the `cells` buffer, of the op's first density region.
    pub a: u32,
    /// First cell of the op's second density region.
    pub b: u32,
    /// First partial, in units of the shader's partial type (f32, vec2 or
    /// [`MomentPartial`]).
    pub partials: u32,
    /// First of the item's [`N_SCALARS`] scalars.
    pub scalars: u32,
    /// Index of the item's reduced [`MomentPartial`] in the moments buffer.
    pub moments: u32,
    /// First of the item's taps.
    pub taps: u32,
    pub _pad0: u32,
}

/// Bytes of one [`Bases`].
pub const BASES_BYTES: usize = std::mem::size_of::<Bases>();

/// Most items of one dispatch (the item table is a uniform array of this length; 64
/// KiB of the largest items). Keep in sync with `MAX_ITEMS` in `shaders/common.wgsl`.
pub const MAX_ITEMS: usize = 512;

/// Mirrors `LoglikParams` in `shaders/loglik.wgsl` (keep in sync).
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Pod, Zeroable)]
pub struct LoglikParams {
    pub nx: u32,
    pub ny: u32,
    pub hx: u32,
    pub hy: u32,
    pub dem_cols: u32,
    pub dem_rows: u32,
    pub base_col: i32,
    pub base_row: i32,
    pub frac_col: f32,
    pub frac_row: f32,
    pub ci_hi: f32,
    pub ci_lo: f32,
    pub cj_hi: f32,
    pub cj_lo: f32,
    pub ri_hi: f32,
    pub ri_lo: f32,
    pub rj_hi: f32,
    pub rj_lo: f32,
    pub y: f32,
    pub inv_2s2: f32,
    /// The offset plane's step per cell along i and j (m; its value at the centre cell
    /// is in `y`); 0 without an offset.
    pub plane_i: f32,
    pub plane_j: f32,
    /// `ln c` of the outlier component ([`crate::pmf::altimetry::Outlier`]).
    pub log_c: f32,
    /// The outlier component's support: `[0, W]` when positive, `[−|W|, |W|]` when
    /// negative; 0 without outliers (the Gaussian alone, today's shader).
    pub out_range: f32,
}

/// Mirrors `WeightParams` in `shaders/weight.wgsl` (keep in sync).
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Pod, Zeroable)]
pub struct WeightParams {
    pub n: u32,
    /// The shifts are scalars `shift_index` (max ℓ) and `shift_index + 1` (max ℓ + ln p).
    pub shift_index: u32,
    pub _pad0: u32,
    pub _pad1: u32,
}

/// Mirrors `PosteriorParams` in `shaders/posterior.wgsl` (keep in sync).
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Pod, Zeroable)]
pub struct PosteriorParams {
    pub n: u32,
    /// The maxima: scalars `shift_index` and `shift_index + 1`.
    pub shift_index: u32,
    /// The sums S0, S1: scalars `sum_index` and `sum_index + 1`.
    pub sum_index: u32,
    pub _pad0: u32,
}

/// Mirrors `MassOutsideParams` in `shaders/mass_outside.wgsl` (keep in sync): the
/// offset of cell (i, j) along the kept region's axes is `u = u0 + di·ui + dj·uj`,
/// `v = v0 + di·vi + dj·vj` (m, di = i − hx, dj = j − hy); outside when `|u| > sx` or
/// `|v| > sy`.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Pod, Zeroable)]
pub struct MassOutsideParams {
    pub nx: u32,
    pub ny: u32,
    pub hx: u32,
    pub hy: u32,
    pub u0: f32,
    pub ui: f32,
    pub uj: f32,
    pub sx: f32,
    pub v0: f32,
    pub vi: f32,
    pub vj: f32,
    pub sy: f32,
}

/// Mirrors `ReduceParams` in `shaders/common.wgsl` (keep in sync).
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Pod, Zeroable)]
pub struct ReduceParams {
    pub n_partials: u32,
    pub out_index: u32,
    pub _pad0: u32,
    pub _pad1: u32,
}

/// Mirrors `SumParams` in `shaders/sum.wgsl` (keep in sync).
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Pod, Zeroable)]
pub struct SumParams {
    pub n: u32,
    pub _pad0: u32,
    pub _pad1: u32,
    pub _pad2: u32,
}

/// Mirrors `NormParams` in `shaders/normalize.wgsl` (keep in sync).
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Pod, Zeroable)]
pub struct NormParams {
    pub n: u32,
    pub sum_index: u32,
    pub guard_index: u32,
    pub min_sum: f32,
}

/// Mirrors `MomentParams` in `shaders/moments.wgsl` (keep in sync).
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Pod, Zeroable)]
pub struct MomentParams {
    pub nx: u32,
    pub ny: u32,
    pub hx: u32,
    pub hy: u32,
    pub border: u32,
    pub _pad0: u32,
    pub _pad1: u32,
    pub _pad2: u32,
}

/// Mirrors `ConvParams` in `shaders/common.wgsl` (keep in sync).
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Pod, Zeroable)]
pub struct ConvParams {
    pub nx: u32,
    pub ny: u32,
    pub rx: u32,
    pub ry: u32,
    pub tap_offset: u32,
    pub _pad0: u32,
    pub _pad1: u32,
    pub _pad2: u32,
}

/// Mirrors `RegridParams` in `shaders/regrid.wgsl` (keep in sync).
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Pod, Zeroable)]
pub struct RegridParams {
    pub nx: u32,
    pub ny: u32,
    pub hx: u32,
    pub hy: u32,
    pub old_nx: u32,
    pub old_ny: u32,
    pub base_i: i32,
    pub base_j: i32,
    pub frac_i: f32,
    pub frac_j: f32,
    pub ai_hi: f32,
    pub ai_lo: f32,
    pub aj_hi: f32,
    pub aj_lo: f32,
    pub bi_hi: f32,
    pub bi_lo: f32,
    pub bj_hi: f32,
    pub bj_lo: f32,
    pub _pad0: u32,
    pub _pad1: u32,
}

/// Mirrors `MomentPartial` in `shaders/common.wgsl` (keep in sync): moment sums in
/// cell units relative to the centre cell, border mass, and the argmax.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Pod, Zeroable)]
pub struct MomentPartial {
    pub s0: f32,
    pub su: f32,
    pub sv: f32,
    pub suu: f32,
    pub suv: f32,
    pub svv: f32,
    pub border: f32,
    pub pmax: f32,
    pub imax: u32,
}

impl MomentPartial {
    /// The identity of [`MomentPartial::merge`] (`moment_zero` in WGSL).
    pub fn zero() -> Self {
        MomentPartial {
            s0: 0.0,
            su: 0.0,
            sv: 0.0,
            suu: 0.0,
            suv: 0.0,
            svv: 0.0,
            border: 0.0,
            pmax: -1.0,
            imax: NONE,
        }
    }

    /// Sums add; the argmax keeps the larger value, the smaller index on ties
    /// (`moment_merge` in WGSL).
    pub fn merge(a: Self, b: Self) -> Self {
        let mut r = a;
        r.s0 = a.s0 + b.s0;
        r.su = a.su + b.su;
        r.sv = a.sv + b.sv;
        r.suu = a.suu + b.suu;
        r.suv = a.suv + b.suv;
        r.svv = a.svv + b.svv;
        r.border = a.border + b.border;
        if b.pmax > a.pmax || (b.pmax == a.pmax && b.imax < a.imax) {
            r.pmax = b.pmax;
            r.imax = b.imax;
        }
        r
    }
}

/// `update_mode` of `common.wgsl`: which normaliser the update uses, from the maxima
/// `m0 = max ℓ`, `m1 = max(ℓ + ln p)` and the sums `s0`, `s1` of the `weight` shader —
/// 0: `s0` (the usual max-ℓ shift), 1: `s1` (the ln p shift, when `s0` underflowed
/// below [`MIN_UPDATE_SUM`]), 2: neither (the update is skipped).
/// The host applies it to the read-back scalars, so it decides exactly as the GPU did.
// `!(x > y)`-style comparisons: NaN sums fail every test, as in the WGSL.
pub fn update_mode(m0: f32, m1: f32, s0: f32, s1: f32) -> u32 {
    if m0 > NO_LL && s0 > MIN_UPDATE_SUM && s0 < 3.0e38 {
        return 0;
    }
    if m1 > NO_LL && s1 > 0.0 && s1 < 3.0e38 {
        return 1;
    }
    2
}

/// `update_weight` in WGSL, for one cell: `p·exp(ℓ − m0)` in mode 0, `exp(ℓ + ln p −
/// m1)` in mode 1 (of [`update_mode`]); `has_weight` is `p > 0 && ℓ > NO_LL`.
#[inline]
pub fn update_weight(mode: u32, p: f32, l: f32, m0: f32, m1: f32) -> f32 {
    if mode == 0 {
        p * (l - m0).exp()
    } else {
        (l + p.ln() - m1).exp()
    }
}

/// `offset_of` in WGSL: signed offset of index `i` from the centre index `h`, as f32.
#[inline]
pub fn offset_of(i: u32, h: u32) -> f32 {
    (i as i32 - h as i32) as f32
}

/// `cell_coord` in WGSL: `frac + di·(s_hi + s_lo) + dj·(t_hi + t_lo)` as (integer part,
/// fraction in [0, 1)).
#[inline]
#[allow(clippy::too_many_arguments)]
pub fn cell_coord(
    frac: f32,
    di: f32,
    dj: f32,
    s_hi: f32,
    s_lo: f32,
    t_hi: f32,
    t_lo: f32,
) -> [f32; 2] {
    let a = di * s_hi;
    let b = dj * t_hi;
    let ia = a.floor();
    let ib = b.floor();
    let f = frac + (a - ia) + (b - ib) + (di * s_lo + dj * t_lo);
    let ff = f.floor();
    [ia + ib + ff, f - ff]
}

/// Splits a per-cell step into a head of at most 12 significant bits (so that its
/// products with cell offsets below 4096 are exact in f32) and an f32 tail.
pub fn split_step(x: f64) -> (f32, f32) {
    if !x.is_finite() || x.abs() < 1e-30 {
        return (0.0, x as f32);
    }
    let q = 2f64.powi(x.abs().log2().floor() as i32 - 11);
    let hi = (x / q).round() * q;
    (hi as f32, (x - hi) as f32)
}
