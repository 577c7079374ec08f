// vtrn shared WGSL: constants, the params structs several shaders share (a shader's
// own params struct is in its file), the item bases, the reduction trees and small
// pure functions.
//
// This file is prepended to every shader in this folder at load time (see
// `src/pmf/backend/gpu/shaders.rs`). Each shader file holds exactly one entry point,
// `main`, and has a same-named CPU twin (a line-by-line f32 port) in
// `src/pmf/backend/gpu/port.rs`.
//
// Conventions: the density is a row-major f32 array, flat index k = j·nx + i (grid row j
// contiguous). Every kernel is a grid-stride loop over its items. Reductions are
// two-pass trees: each workgroup writes one partial (tree_sum and friends below), then
// a single workgroup reduces the partials. No atomics, no subgroups, no f64.
//
// Batches: one dispatch runs the same shader for several independent filters (items).
// Binding 0 is the dispatch's item table, `items: array<Item, MAX_ITEMS>` with
// `Item { p: <the shader's params>, b: Bases }` (`ConvItem` below for the three
// convolutions), a uniform (llvmpipe loads a uniform
// once per workgroup; from storage it cost ~7 µs per workgroup); item wid.y runs in
// workgroups (wid.x, wid.y), wid.x < b.groups (the dispatch's x count is the largest
// item's, the rest return at once). Every filter's density regions live in one `cells`
// buffer and its partials, scalars, moment result and taps in shared buffers, at the
// bases of its Bases; the params' own indices (out_index, tap_offset, …) are relative
// to those bases. A single filter is a batch of one. Loads of `items` at the uniform
// index wid.y are uniform, so the tile loops' barriers stay in uniform control flow.

// Most items of one dispatch: a table of the largest items (128 bytes) is 64 KiB, the
// uniform binding every WebGPU adapter offers. Keep in sync with `MAX_ITEMS` in
// params.rs; larger batches are dispatched in chunks of MAX_ITEMS.
const MAX_ITEMS: u32 = 512u;

// Invocations per workgroup (all shaders). Keep in sync with `WG` in params.rs.
const WG: u32 = 256u;

// "No likelihood": outside the DEM or next to a void. Valid log-likelihoods are
// clamped to LL_FLOOR, so any value > NO_LL is valid.
const NO_LL: f32 = -3.0e38;
const LL_FLOOR: f32 = -1.0e37;

// Void posts of the uploaded DEM are VOID_POST; any post below VOID_TEST is a void.
const VOID_TEST: f32 = -1.0e29;

// "No index" (u32::MAX).
const NONE: u32 = 0xffffffffu;

// Below this Σ p·exp(ℓ − max ℓ) the update uses the ln p shift instead (see
// `update_mode`). Keep in sync with `MIN_UPDATE_SUM` in src/pmf/backend/gpu/params.rs.
const MIN_UPDATE_SUM: f32 = 1.0e-20;

// Tap limits of the convolution shaders (keep in sync with params.rs).
const GPU_SEPARABLE_TILE_RADIUS: u32 = 64u;
const CONV_Y_COLS: u32 = 16u;
const CONV_Y_ROWS: u32 = 64u;
const CONV2D_TILE: u32 = 16u;
const CONV2D_SHARED: u32 = 3600u;
const CONV2D_TAPS: u32 = 496u;

// Where one item's data lie in the shared buffers. Keep in sync with `Bases` in
// src/pmf/backend/gpu/params.rs.
struct Bases {
    // The item's workgroups: its grid-stride loops step by groups·WG (or by groups
    // tiles), and the dispatch's workgroups with wid.x ≥ groups return at once.
    groups: u32,
    // First cell, in `cells`, of the op's first and second density regions.
    a: u32,
    b: u32,
    // First partial of the item, in units of the shader's partial type.
    partials: u32,
    // First of its N_SCALARS scalars.
    scalars: u32,
    // Its reduced MomentPartial, in `moments`.
    moments: u32,
    // Its first tap, in `taps`.
    taps: u32,
    _pad0: u32,
}

// Keep in sync with `ReduceParams` in src/pmf/backend/gpu/params.rs.
struct ReduceParams {
    // Number of partials to reduce (the first pass's workgroup count).
    n_partials: u32,
    // Where in `scalars` the result goes.
    out_index: u32,
    _pad0: u32,
    _pad1: u32,
}

// Keep in sync with `ConvParams` in src/pmf/backend/gpu/params.rs.
struct ConvParams {
    nx: u32,
    ny: u32,
    // Half-widths (taps per side) along x and y; the 1-D passes use rx only.
    rx: u32,
    ry: u32,
    // Index of the first tap in the taps buffer.
    tap_offset: u32,
    _pad0: u32,
    _pad1: u32,
    _pad2: u32,
}

// The item of the three convolution shaders (conv_x, conv_y, conv2d).
struct ConvItem {
    p: ConvParams,
    b: Bases,
}

// One workgroup's (or the final) moment sums, in cell units relative to the centre
// cell. Keep in sync with `MomentPartial` in src/pmf/backend/gpu/params.rs.
struct MomentPartial {
    s0: f32,
    su: f32,
    sv: f32,
    suu: f32,
    suv: f32,
    svv: f32,
    border: f32,
    pmax: f32,
    imax: u32,
}

fn moment_zero() -> MomentPartial {
    return MomentPartial(0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, -1.0, NONE);
}

// Sums add; the argmax keeps the larger value, the smaller flat index on ties.
fn moment_merge(a: MomentPartial, b: MomentPartial) -> MomentPartial {
    var r = a;
    r.s0 = a.s0 + b.s0;
    r.su = a.su + b.su;
    r.sv = a.sv + b.sv;
    r.suu = a.suu + b.suu;
    r.suv = a.suv + b.suv;
    r.svv = a.svv + b.svv;
    r.border = a.border + b.border;
    if (b.pmax > a.pmax || (b.pmax == a.pmax && b.imax < a.imax)) {
        r.pmax = b.pmax;
        r.imax = b.imax;
    }
    return r;
}

// The workgroup tree of every reduction, one function per reduced type (WGSL has no
// generics and no workgroup pointers as arguments, hence one workgroup array per type;
// a shader reserves only the arrays its entry point uses): invocation `lid` stores its
// value `v`, then halving strides fold element lid with element lid + s until element
// 0 holds the workgroup's result, which every invocation returns. It has barriers: call
// it from uniform control flow, with every invocation of the workgroup.
// CPU port: port::tree.
var<workgroup> red_sum: array<f32, WG>;
var<workgroup> red_sum2: array<vec2<f32>, WG>;
var<workgroup> red_max2: array<vec2<f32>, WG>;
var<workgroup> red_moments: array<MomentPartial, WG>;

// The tree with +.
fn tree_sum(lid: u32, v: f32) -> f32 {
    red_sum[lid] = v;
    workgroupBarrier();
    for (var s = WG / 2u; s > 0u; s >>= 1u) {
        if (lid < s) {
            red_sum[lid] = red_sum[lid] + red_sum[lid + s];
        }
        workgroupBarrier();
    }
    return red_sum[0];
}

// The tree with a component-wise +.
fn tree_sum2(lid: u32, v: vec2<f32>) -> vec2<f32> {
    red_sum2[lid] = v;
    workgroupBarrier();
    for (var s = WG / 2u; s > 0u; s >>= 1u) {
        if (lid < s) {
            red_sum2[lid] = red_sum2[lid] + red_sum2[lid + s];
        }
        workgroupBarrier();
    }
    return red_sum2[0];
}

// The tree with a component-wise max.
fn tree_max2(lid: u32, v: vec2<f32>) -> vec2<f32> {
    red_max2[lid] = v;
    workgroupBarrier();
    for (var s = WG / 2u; s > 0u; s >>= 1u) {
        if (lid < s) {
            red_max2[lid] = max(red_max2[lid], red_max2[lid + s]);
        }
        workgroupBarrier();
    }
    return red_max2[0];
}

// The tree with moment_merge.
fn tree_moments(lid: u32, v: MomentPartial) -> MomentPartial {
    red_moments[lid] = v;
    workgroupBarrier();
    for (var s = WG / 2u; s > 0u; s >>= 1u) {
        if (lid < s) {
            red_moments[lid] = moment_merge(red_moments[lid], red_moments[lid + s]);
        }
        workgroupBarrier();
    }
    return red_moments[0];
}

// Which normaliser the update uses, from the maxima m = max ℓ, m' = max (ℓ + ln p) and
// the sums S0 = Σ p·exp(ℓ − m), S1 = Σ exp(ℓ + ln p − m') (over cells with mass and a
// likelihood): 0 when S0 is usable (m valid, MIN_UPDATE_SUM < S0 < 3e38), else 1 when
// S1 is (m' valid, 0 < S1 < 3e38), else 2: the evidence collapsed and the update is
// skipped. The host reads the same four scalars back and decides with the port of this
// function (params::update_mode), so both always agree.
fn update_mode(m0: f32, m1: f32, s0: f32, s1: f32) -> u32 {
    if (m0 > NO_LL && s0 > MIN_UPDATE_SUM && s0 < 3.0e38) {
        return 0u;
    }
    if (m1 > NO_LL && s1 > 0.0 && s1 < 3.0e38) {
        return 1u;
    }
    return 2u;
}

// Quads: the element-wise passes (sum, normalize, weight, posterior, moments,
// mass_outside) view `cells` as vec4<f32> and give each invocation whole quads, cells
// 4q .. 4q + 3, one 16-byte load per region per iteration. A region's first cell is a
// multiple of 64 and its capacity a multiple of 64 cells (CELL_ALIGN in arena.rs), so
// quad b/4 + q of a region of n cells lies inside it for every q < ceil(n / 4); the
// cells 4q + c ≥ n of the last quad are the region's own padding, masked by quad_lanes:
// never summed, and written back unchanged.

// Which cells of quad q are below n.
fn quad_lanes(q: u32, n: u32) -> vec4<bool> {
    return (vec4<u32>(4u * q) + vec4<u32>(0u, 1u, 2u, 3u)) < vec4<u32>(n);
}

// A lane-wise accumulator's total, in one fixed order.
fn fold4(v: vec4<f32>) -> f32 {
    return (v.x + v.y) + (v.z + v.w);
}

// The update's weight of cells with mass p and log-likelihood l, for `update_mode`'s
// mode 0 (p·exp(l − m0)) or 1 (exp(l + ln p − m1)), and which cells have one (p > 0
// and l valid): `weight` sums both candidates and `posterior` divides the chosen one by
// its sum, so both form them here, identically. CPU port: params::update_weight.
fn update_weight(mode: u32, p: vec4<f32>, l: vec4<f32>, m0: f32, m1: f32) -> vec4<f32> {
    if (mode == 0u) {
        return p * exp(l - m0);
    }
    return exp(l + log(p) - m1);
}

fn has_weight(p: vec4<f32>, l: vec4<f32>) -> vec4<bool> {
    return (p > vec4<f32>(0.0)) & (l > vec4<f32>(NO_LL));
}

// Signed offset of index `i` from the centre index `h`, as f32 (exact below 2^24).
fn offset_of(i: u32, h: u32) -> f32 {
    return f32(i32(i) - i32(h));
}

// offset_of for the four cells of a quad.
fn offset4(i: vec4<u32>, h: u32) -> vec4<f32> {
    return vec4<f32>(vec4<i32>(i) - vec4<i32>(i32(h)));
}

// frac + di·(s_hi + s_lo) + dj·(t_hi + t_lo) as (integer part, fraction in [0, 1)),
// without losing the fraction's bits to the integer part's magnitude: s_hi and t_hi
// carry at most 12 significant bits, so di·s_hi and dj·t_hi are exact for |di|, |dj| <
// 4096, and their integer parts are split off before anything is added.
fn cell_coord(frac: f32, di: f32, dj: f32, s_hi: f32, s_lo: f32, t_hi: f32, t_lo: f32) -> vec2<f32> {
    let a = di * s_hi;
    let b = dj * t_hi;
    let ia = floor(a);
    let ib = floor(b);
    let f = frac + (a - ia) + (b - ib) + (di * s_lo + dj * t_lo);
    let ff = floor(f);
    return vec2<f32>(ia + ib + ff, f - ff);
}
