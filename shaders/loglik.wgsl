// loglik: per-cell log-likelihood ℓ_k = −½ r² / σ², r = y − h(x_k) − b_k, of one
// terrain-height measurement, h the bilinear DEM height and b_k the offset plane
// (b_c + plane_i·di + plane_j·dj, b_c folded into y); with an outlier component
// (out_range ≠ 0) ℓ_k = ln(exp(ℓ_k) + c) where r lies in its support (see
// crate::pmf::altimetry); NO_LL outside the DEM or next to a void.
// Writes ℓ to `ll` and, per workgroup, (max ℓ, max ℓ + ln p) over the cells with mass
// (p > 0) to `partials` (NO_LL where none). CPU port: port::loglik.

// Keep in sync with `LoglikParams` in src/pmf/backend/gpu/params.rs.
// DEM (col, row) of cell (i, j): base + frac + di·(ci, ri) + dj·(cj, rj), with
// di = i − hx, dj = j − hy the offsets from the grid's centre cell and each step split
// into a 12-bit head and a tail (see `cell_coord`).
struct LoglikParams {
    nx: u32,
    ny: u32,
    hx: u32,
    hy: u32,
    dem_cols: u32,
    dem_rows: u32,
    base_col: i32,
    base_row: i32,
    frac_col: f32,
    frac_row: f32,
    ci_hi: f32,
    ci_lo: f32,
    cj_hi: f32,
    cj_lo: f32,
    ri_hi: f32,
    ri_lo: f32,
    rj_hi: f32,
    rj_lo: f32,
    // Measured terrain height minus the DEM's reference height (m).
    y: f32,
    // 1 / (2σ²) (1/m²).
    inv_2s2: f32,
    // The offset plane's step per cell along i and j (m).
    plane_i: f32,
    plane_j: f32,
    // ln c of the outlier component.
    log_c: f32,
    // Its support: [0, W] when W > 0, [−|W|, |W|] when W < 0; 0: no outliers.
    out_range: f32,
}

struct Item {
    p: LoglikParams,
    b: Bases,
}

// The density is cells[b.a ..], ℓ goes to cells[b.b ..].
@group(0) @binding(0) var<uniform> items: array<Item, MAX_ITEMS>;
@group(0) @binding(1) var<storage, read> dem: array<f32>;
@group(0) @binding(2) var<storage, read_write> cells: array<f32>;
@group(0) @binding(3) var<storage, read_write> partials: array<vec2<f32>>;

// Bilinear DEM height (relative to the reference height) at cell (i, j), or NO_LL.
// Same semantics as Dem::bilinear: valid on [0, cols−1] × [0, rows−1] only.
fn cell_loglik(P: LoglikParams, i: u32, j: u32) -> f32 {
    let di = offset_of(i, P.hx);
    let dj = offset_of(j, P.hy);
    let cc = cell_coord(P.frac_col, di, dj, P.ci_hi, P.ci_lo, P.cj_hi, P.cj_lo);
    let rr = cell_coord(P.frac_row, di, dj, P.ri_hi, P.ri_lo, P.rj_hi, P.rj_lo);
    if (abs(cc.x) > 1.0e9 || abs(rr.x) > 1.0e9) {
        return NO_LL;
    }
    var c0 = P.base_col + i32(cc.x);
    var r0 = P.base_row + i32(rr.x);
    var fc = cc.y;
    var fr = rr.y;
    let cmax = i32(P.dem_cols) - 1;
    let rmax = i32(P.dem_rows) - 1;
    if (c0 < 0 || r0 < 0 || c0 > cmax || r0 > rmax) {
        return NO_LL;
    }
    if (c0 == cmax) {
        if (fc > 0.0) {
            return NO_LL;
        }
        c0 = cmax - 1;
        fc = 1.0;
    }
    if (r0 == rmax) {
        if (fr > 0.0) {
            return NO_LL;
        }
        r0 = rmax - 1;
        fr = 1.0;
    }
    let k00 = u32(r0) * P.dem_cols + u32(c0);
    let h00 = dem[k00];
    let h01 = dem[k00 + 1u];
    let h10 = dem[k00 + P.dem_cols];
    let h11 = dem[k00 + P.dem_cols + 1u];
    if (min(min(h00, h01), min(h10, h11)) < VOID_TEST) {
        return NO_LL;
    }
    let top = h00 + (h01 - h00) * fc;
    let bot = h10 + (h11 - h10) * fc;
    let h = top + (bot - top) * fr;
    let r = P.y - h - (P.plane_i * di + P.plane_j * dj);
    return max(mixed(P, r, -(r * r) * P.inv_2s2), LL_FLOOR);
}

// ln(exp(g) + c·q) − ln(1 + c), q = Φ((r − lo)/√S) − Φ((r − W)/√S) the outlier
// component's smoothed support (crate::pmf::altimetry::Outlier::mix); g without
// outliers.
fn mixed(P: LoglikParams, r: f32, g: f32) -> f32 {
    if (P.out_range == 0.0) {
        return g;
    }
    let w = abs(P.out_range);
    let lo = select(-w, 0.0, P.out_range > 0.0);
    let isd = sqrt(2.0 * P.inv_2s2);
    // ln(1 + c): keeps the result ≤ 0, as the Gaussian's (the driver adds it back).
    let l = log(1.0 + exp(P.log_c));
    let q = normal_band((r - lo) * isd, (r - w) * isd);
    if (!(q > 0.0)) {
        return g - l;
    }
    let b = P.log_c + log(q);
    let hi = max(g, b);
    return hi + log(1.0 + exp(min(g, b) - hi)) - l;
}

// Upper tail Q(z) = ½ erfc(z/√2), z ≥ 0 (Abramowitz & Stegun 7.1.26, as
// crate::pmf::altimetry::normal_tail).
fn normal_tail(z: f32) -> f32 {
    let x = z * 0.70710678;
    let t = 1.0 / (1.0 + 0.3275911 * x);
    let p = t * (0.25482959 + t * (-0.28449674 + t * (1.4214138 + t * (-1.4531521 + t * 1.0614054))));
    return 0.5 * p * exp(-x * x);
}

// Φ(a) − Φ(b) for a ≥ b from upper tails only.
fn normal_band(a: f32, b: f32) -> f32 {
    if (b >= 0.0) {
        return normal_tail(b) - normal_tail(a);
    }
    if (a <= 0.0) {
        return normal_tail(-a) - normal_tail(-b);
    }
    return 1.0 - normal_tail(a) - normal_tail(-b);
}

@compute @workgroup_size(WG)
fn main(
    @builtin(local_invocation_index) lid: u32,
    @builtin(workgroup_id) wid: vec3<u32>,
) {
    let P = items[wid.y].p;
    let B = items[wid.y].b;
    if (wid.x >= B.groups) {
        return;
    }
    let n = P.nx * P.ny;
    let stride = B.groups * WG;
    var best = vec2<f32>(NO_LL, NO_LL);
    for (var k = wid.x * WG + lid; k < n; k += stride) {
        let i = k % P.nx;
        let j = k / P.nx;
        let l = cell_loglik(P, i, j);
        cells[B.b + k] = l;
        let p = cells[B.a + k];
        if (p > 0.0 && l > NO_LL) {
            best.x = max(best.x, l);
            best.y = max(best.y, l + log(p));
        }
    }
    let r = tree_max2(lid, best);
    if (lid == 0u) {
        partials[B.partials + wid.x] = r;
    }
}
