//! The shaders' CPU twins ("ports": line-by-line f32 CPU versions of the WGSL shaders,
//! one function per shader file with the shader's name) and [`PortEngine`], the
//! [`Engine`] that runs them, so tests can check the host logic and every shader
//! without an adapter and compare the GPU with them op by op.
//!
//! Each port simulates the shader's dispatch exactly: the same grid-stride loop per
//! invocation, the same per-invocation accumulation order and the same workgroup tree,
//! in f32. The only differences from a GPU are the last bits of `exp`/`log`, fused
//! multiply-adds the GPU compiler may form, and denormals a GPU may flush; the per-op
//! parity tests bound those. Invocations of one workgroup that communicate through
//! workgroup memory are simulated phase by phase between the barriers.

use super::engine::{
    check_in_range, dem_posts, Capacities, Engine, EngineLimits, Op, Readback, Resource, Slot,
};
use super::error::GpuError;
use super::params::*;
use super::shaders::Shader;
use super::workgroups::SOFTWARE_TARGET_GROUPS;
use crate::error::Result;
use crate::pmf::backend::DeviceClass;
use crate::terrain::Dem;
use std::sync::Arc;

const W: usize = WG as usize;

/// Port of the workgroup tree of `common.wgsl` (`tree_sum`, `tree_max2` and
/// `tree_moments`, one per reduced type): halving strides fold `red[lid]` with
/// `red[lid + s]` until `red[0]` (length WG) holds the result.
fn tree<T: Copy>(red: &mut [T], f: impl Fn(T, T) -> T) -> T {
    let mut s = W / 2;
    while s > 0 {
        for lid in 0..s {
            red[lid] = f(red[lid], red[lid + s]);
        }
        s >>= 1;
    }
    red[0]
}

/// The first pass of a reduction: invocation `lid` of workgroup `wid` computes its
/// value with `invocation(wid, lid)` (its grid-stride loop), then the workgroup's tree
/// folds the values with `f` into `partials[wid]`.
fn per_workgroup<T: Copy>(
    groups: u32,
    partials: &mut [T],
    mut invocation: impl FnMut(u32, u32) -> T,
    f: impl Fn(T, T) -> T,
) {
    let mut red = Vec::with_capacity(W);
    for wid in 0..groups {
        red.clear();
        red.extend((0..WG).map(|lid| invocation(wid, lid)));
        partials[wid as usize] = tree(&mut red, &f);
    }
}

/// The second pass of a reduction: one workgroup folds the first `n` partials with
/// `f`, invocation `lid` taking `lid, lid + WG, …` from `init`, then the tree.
fn fold_partials<T: Copy>(partials: &[T], n: u32, init: T, f: impl Fn(T, T) -> T) -> T {
    let mut red: Vec<T> = (0..WG)
        .map(|lid| {
            let mut a = init;
            let mut k = lid;
            while k < n {
                a = f(a, partials[k as usize]);
                k += WG;
            }
            a
        })
        .collect();
    tree(&mut red, f)
}

/// The cells of one invocation of an element-wise shader, which views `cells` as
/// quads (`quad_lanes` in common.wgsl): `f(lane, k)` for every cell `k = 4q + lane < n`
/// of the quads `q = wid·WG + lid, + stride, …`, in that order. The shader's masked
/// lanes (k ≥ n) add exact zeros or write back what they read, so skipping them here
/// is the same arithmetic.
fn for_quads(n: u32, wid: u32, lid: u32, stride: u32, mut f: impl FnMut(usize, u32)) {
    let nq = n.div_ceil(4);
    let mut q = wid * WG + lid;
    while q < nq {
        for lane in 0..4 {
            let k = 4 * q + lane;
            if k < n {
                f(lane as usize, k);
            }
        }
        q += stride;
    }
}

/// `fold4` of common.wgsl.
fn fold4(v: [f32; 4]) -> f32 {
    (v[0] + v[1]) + (v[2] + v[3])
}

fn vmax(a: [f32; 2], b: [f32; 2]) -> [f32; 2] {
    [a[0].max(b[0]), a[1].max(b[1])]
}

/// `cell_loglik` of `loglik.wgsl`.
fn cell_loglik(p: &LoglikParams, dem: &[f32], i: u32, j: u32) -> f32 {
    let di = offset_of(i, p.hx);
    let dj = offset_of(j, p.hy);
    let cc = cell_coord(p.frac_col, di, dj, p.ci_hi, p.ci_lo, p.cj_hi, p.cj_lo);
    let rr = cell_coord(p.frac_row, di, dj, p.ri_hi, p.ri_lo, p.rj_hi, p.rj_lo);
    if cc[0].abs() > 1.0e9 || rr[0].abs() > 1.0e9 {
        return NO_LL;
    }
    let mut c0 = p.base_col + cc[0] as i32;
    let mut r0 = p.base_row + rr[0] as i32;
    let mut fc = cc[1];
    let mut fr = rr[1];
    let cmax = p.dem_cols as i32 - 1;
    let rmax = p.dem_rows as i32 - 1;
    if c0 < 0 || r0 < 0 || c0 > cmax || r0 > rmax {
        return NO_LL;
    }
    if c0 == cmax {
        if fc > 0.0 {
            return NO_LL;
        }
        c0 = cmax - 1;
        fc = 1.0;
    }
    if r0 == rmax {
        if fr > 0.0 {
            return NO_LL;
        }
        r0 = rmax - 1;
        fr = 1.0;
    }
    let k00 = (r0 as u32 * p.dem_cols + c0 as u32) as usize;
    let cols = p.dem_cols as usize;
    let h00 = dem[k00];
    let h01 = dem[k00 + 1];
    let h10 = dem[k00 + cols];
    let h11 = dem[k00 + cols + 1];
    if h00.min(h01).min(h10.min(h11)) < VOID_TEST {
        return NO_LL;
    }
    let top = h00 + (h01 - h00) * fc;
    let bot = h10 + (h11 - h10) * fc;
    let h = top + (bot - top) * fr;
    let r = p.y - h - (p.plane_i * di + p.plane_j * dj);
    mixed(p, r, -(r * r) * p.inv_2s2).max(LL_FLOOR)
}

/// `mixed` of `loglik.wgsl`.
#[allow(clippy::neg_cmp_op_on_partial_ord)] // `!(q > 0)`: also true for NaN
fn mixed(p: &LoglikParams, r: f32, g: f32) -> f32 {
    if p.out_range == 0.0 {
        return g;
    }
    let w = p.out_range.abs();
    let lo = if p.out_range > 0.0 { 0.0 } else { -w };
    let isd = (2.0 * p.inv_2s2).sqrt();
    let l = (1.0 + p.log_c.exp()).ln();
    let q = normal_band((r - lo) * isd, (r - w) * isd);
    if !(q > 0.0) {
        return g - l;
    }
    let b = p.log_c + q.ln();
    let hi = g.max(b);
    hi + (1.0 + (g.min(b) - hi).exp()).ln() - l
}

/// `normal_tail` of `loglik.wgsl`.
fn normal_tail(z: f32) -> f32 {
    let x = z * std::f32::consts::FRAC_1_SQRT_2;
    let t = 1.0 / (1.0 + 0.327_591_1 * x);
    let p = t
        * (0.254_829_6
            + t * (-0.284_496_74 + t * (1.421_413_8 + t * (-1.453_152_1 + t * 1.061_405_4))));
    0.5 * p * (-x * x).exp()
}

/// `normal_band` of `loglik.wgsl`.
fn normal_band(a: f32, b: f32) -> f32 {
    if b >= 0.0 {
        normal_tail(b) - normal_tail(a)
    } else if a <= 0.0 {
        normal_tail(-a) - normal_tail(-b)
    } else {
        1.0 - normal_tail(a) - normal_tail(-b)
    }
}

/// Port of `loglik.wgsl`.
pub fn loglik(
    p: &LoglikParams,
    dem: &[f32],
    density: &[f32],
    ll: &mut [f32],
    partials: &mut [[f32; 2]],
    groups: u32,
) {
    let n = p.nx * p.ny;
    let stride = groups * WG;
    let invocation = |wid: u32, lid: u32| {
        let mut best = [NO_LL, NO_LL];
        let mut k = wid * WG + lid;
        while k < n {
            let i = k % p.nx;
            let j = k / p.nx;
            let l = cell_loglik(p, dem, i, j);
            ll[k as usize] = l;
            let pk = density[k as usize];
            if pk > 0.0 && l > NO_LL {
                best[0] = best[0].max(l);
                best[1] = best[1].max(l + pk.ln());
            }
            k += stride;
        }
        best
    };
    per_workgroup(groups, partials, invocation, vmax);
}

/// Port of `reduce_max.wgsl`.
pub fn reduce_max(p: &ReduceParams, partials: &[[f32; 2]], scalars: &mut [f32]) {
    let r = fold_partials(partials, p.n_partials, [NO_LL, NO_LL], vmax);
    scalars[p.out_index as usize] = r[0];
    scalars[p.out_index as usize + 1] = r[1];
}

/// Port of `weight.wgsl`.
pub fn weight(
    p: &WeightParams,
    density: &[f32],
    ll: &[f32],
    scalars: &[f32],
    partials: &mut [[f32; 2]],
    groups: u32,
) {
    let m0 = scalars[p.shift_index as usize];
    let m1 = scalars[p.shift_index as usize + 1];
    let stride = groups * WG;
    let invocation = |wid: u32, lid: u32| {
        let (mut acc0, mut acc1) = ([0.0f32; 4], [0.0f32; 4]);
        for_quads(p.n, wid, lid, stride, |c, k| {
            let l = ll[k as usize];
            let pk = density[k as usize];
            if pk > 0.0 && l > NO_LL {
                acc0[c] += update_weight(0, pk, l, m0, m1);
                acc1[c] += update_weight(1, pk, l, m0, m1);
            }
        });
        [fold4(acc0), fold4(acc1)]
    };
    per_workgroup(groups, partials, invocation, vadd);
}

fn vadd(a: [f32; 2], b: [f32; 2]) -> [f32; 2] {
    [a[0] + b[0], a[1] + b[1]]
}

/// Port of `reduce_sum2.wgsl`.
pub fn reduce_sum2(p: &ReduceParams, partials: &[[f32; 2]], scalars: &mut [f32]) {
    let r = fold_partials(partials, p.n_partials, [0.0, 0.0], vadd);
    scalars[p.out_index as usize] = r[0];
    scalars[p.out_index as usize + 1] = r[1];
}

/// Port of `posterior.wgsl`.
pub fn posterior(
    p: &PosteriorParams,
    density: &[f32],
    out: &mut [f32],
    scalars: &[f32],
    groups: u32,
) {
    let m0 = scalars[p.shift_index as usize];
    let m1 = scalars[p.shift_index as usize + 1];
    let s0 = scalars[p.sum_index as usize];
    let s1 = scalars[p.sum_index as usize + 1];
    let mode = update_mode(m0, m1, s0, s1);
    let inv = 1.0f32 / if mode == 0 { s0 } else { s1 };
    let stride = groups * WG;
    for wid in 0..groups {
        for lid in 0..WG {
            for_quads(p.n, wid, lid, stride, |_, k| {
                let l = out[k as usize];
                let pk = density[k as usize];
                let mut v = 0.0f32;
                if mode == 2 {
                    v = pk;
                } else if pk > 0.0 && l > NO_LL {
                    v = update_weight(mode, pk, l, m0, m1) * inv;
                }
                out[k as usize] = v;
            });
        }
    }
}

/// Port of `mass_outside.wgsl`.
pub fn mass_outside(
    p: &MassOutsideParams,
    density: &[f32],
    partials: &mut [[f32; 2]],
    groups: u32,
) {
    let n = p.nx * p.ny;
    let stride = groups * WG;
    let invocation = |wid: u32, lid: u32| {
        let (mut all, mut out) = ([0.0f32; 4], [0.0f32; 4]);
        for_quads(n, wid, lid, stride, |c, k| {
            let di = offset_of(k % p.nx, p.hx);
            let dj = offset_of(k / p.nx, p.hy);
            let u = p.u0 + di * p.ui + dj * p.uj;
            let v = p.v0 + di * p.vi + dj * p.vj;
            let pk = density[k as usize];
            all[c] += pk;
            if u.abs() > p.sx || v.abs() > p.sy {
                out[c] += pk;
            }
        });
        [fold4(all), fold4(out)]
    };
    per_workgroup(groups, partials, invocation, vadd);
}

fn add(a: f32, b: f32) -> f32 {
    a + b
}

/// Port of `sum.wgsl`.
pub fn sum(p: &SumParams, src: &[f32], partials: &mut [f32], groups: u32) {
    let stride = groups * WG;
    let invocation = |wid: u32, lid: u32| {
        let mut acc = [0.0f32; 4];
        for_quads(p.n, wid, lid, stride, |c, k| acc[c] += src[k as usize]);
        fold4(acc)
    };
    per_workgroup(groups, partials, invocation, add);
}

/// Port of `reduce_sum.wgsl`.
pub fn reduce_sum(p: &ReduceParams, partials: &[f32], scalars: &mut [f32]) {
    scalars[p.out_index as usize] = fold_partials(partials, p.n_partials, 0.0, add);
}

/// Port of `normalize.wgsl`.
pub fn normalize(p: &NormParams, data: &mut [f32], scalars: &[f32], groups: u32) {
    let s = scalars[p.sum_index as usize];
    let mut ok = s > p.min_sum && s < 3.0e38;
    if p.guard_index != NONE {
        ok = ok && scalars[p.guard_index as usize] > NO_LL;
    }
    if !ok {
        return;
    }
    let inv = 1.0f32 / s;
    let stride = groups * WG;
    for wid in 0..groups {
        for lid in 0..WG {
            for_quads(p.n, wid, lid, stride, |_, k| data[k as usize] *= inv);
        }
    }
}

/// Port of `moments.wgsl`.
pub fn moments(p: &MomentParams, density: &[f32], partials: &mut [MomentPartial], groups: u32) {
    let n = p.nx * p.ny;
    let stride = groups * WG;
    let invocation = |wid: u32, lid: u32| {
        let mut lanes = [MomentPartial::zero(); 4];
        for_quads(n, wid, lid, stride, |c, k| {
            let a = &mut lanes[c];
            let i = k % p.nx;
            let j = k / p.nx;
            let pk = density[k as usize];
            let u = offset_of(i, p.hx);
            let v = offset_of(j, p.hy);
            let pu = pk * u;
            let pv = pk * v;
            a.s0 += pk;
            a.su += pu;
            a.sv += pv;
            a.suu += pu * u;
            a.suv += pu * v;
            a.svv += pv * v;
            if i < p.border || i + p.border >= p.nx || j < p.border || j + p.border >= p.ny {
                a.border += pk;
            }
            if pk > a.pmax {
                a.pmax = pk;
                a.imax = k;
            }
        });
        let m = MomentPartial::merge;
        m(m(lanes[0], lanes[1]), m(lanes[2], lanes[3]))
    };
    per_workgroup(groups, partials, invocation, MomentPartial::merge);
}

/// Port of `reduce_moments.wgsl`.
pub fn reduce_moments(p: &ReduceParams, partials: &[MomentPartial], result: &mut [MomentPartial]) {
    result[p.out_index as usize] = fold_partials(
        partials,
        p.n_partials,
        MomentPartial::zero(),
        MomentPartial::merge,
    );
}

/// Port of `conv_x.wgsl` (each tile: load phase, barrier, compute phase). The shader
/// stages the taps in workgroup memory first; the port reads the same values from the
/// taps buffer (likewise in [`conv_y`] and [`conv2d`]).
pub fn conv_x(p: &ConvParams, src: &[f32], dst: &mut [f32], taps: &[f32], groups: u32) {
    let r = p.rx;
    let tiles_per_row = p.nx.div_ceil(WG);
    let ntiles = tiles_per_row * p.ny;
    let mut tile = vec![0.0f32; W + 2 * GPU_SEPARABLE_TILE_RADIUS];
    for wid in 0..groups {
        let mut t = wid;
        while t < ntiles {
            let j = t / tiles_per_row;
            let x0 = (t % tiles_per_row) * WG;
            let row = j * p.nx;
            for lid in 0..WG {
                let mut s = lid;
                while s < WG + 2 * r {
                    let x = (x0 + s) as i32 - r as i32;
                    let mut v = 0.0f32;
                    if x >= 0 && x < p.nx as i32 {
                        v = src[(row + x as u32) as usize];
                    }
                    tile[s as usize] = v;
                    s += WG;
                }
            }
            for lid in 0..WG {
                let i = x0 + lid;
                if i < p.nx {
                    let mut acc = 0.0f32;
                    for d in 0..=2 * r {
                        acc += taps[(p.tap_offset + d) as usize] * tile[(lid + d) as usize];
                    }
                    dst[(row + i) as usize] = acc;
                }
            }
            t += groups;
        }
    }
}

/// Port of `conv_y.wgsl`.
pub fn conv_y(p: &ConvParams, src: &[f32], dst: &mut [f32], taps: &[f32], groups: u32) {
    let r = p.rx;
    let tiles_x = p.nx.div_ceil(CONV_Y_COLS);
    let tiles_y = p.ny.div_ceil(CONV_Y_ROWS);
    let ntiles = tiles_x * tiles_y;
    let rows_in = CONV_Y_ROWS + 2 * r;
    let mut tile = vec![
        0.0f32;
        (CONV_Y_COLS as usize)
            * (CONV_Y_ROWS as usize + 2 * GPU_SEPARABLE_TILE_RADIUS)
    ];
    for wid in 0..groups {
        let mut t = wid;
        while t < ntiles {
            let x0 = (t % tiles_x) * CONV_Y_COLS;
            let y0 = (t / tiles_x) * CONV_Y_ROWS;
            for lid in 0..WG {
                let mut s = lid;
                while s < CONV_Y_COLS * rows_in {
                    let x = x0 + s % CONV_Y_COLS;
                    let y = (y0 + s / CONV_Y_COLS) as i32 - r as i32;
                    let mut v = 0.0f32;
                    if x < p.nx && y >= 0 && y < p.ny as i32 {
                        v = src[(y as u32 * p.nx + x) as usize];
                    }
                    tile[s as usize] = v;
                    s += WG;
                }
            }
            for lid in 0..WG {
                let lx = lid % CONV_Y_COLS;
                let ly = lid / CONV_Y_COLS;
                let x = x0 + lx;
                let mut q = 0;
                while q < CONV_Y_ROWS {
                    let ry = ly + q;
                    let y = y0 + ry;
                    if x < p.nx && y < p.ny {
                        let mut acc = 0.0f32;
                        for d in 0..=2 * r {
                            acc += taps[(p.tap_offset + d) as usize]
                                * tile[((ry + d) * CONV_Y_COLS + lx) as usize];
                        }
                        dst[(y * p.nx + x) as usize] = acc;
                    }
                    q += WG / CONV_Y_COLS;
                }
            }
            t += groups;
        }
    }
}

/// Port of `conv2d.wgsl`.
pub fn conv2d(p: &ConvParams, src: &[f32], dst: &mut [f32], taps: &[f32], groups: u32) {
    let tw = CONV2D_TILE + 2 * p.rx;
    let th = CONV2D_TILE + 2 * p.ry;
    let kw = 2 * p.rx + 1;
    let tiles_x = p.nx.div_ceil(CONV2D_TILE);
    let tiles_y = p.ny.div_ceil(CONV2D_TILE);
    let ntiles = tiles_x * tiles_y;
    let mut tile = vec![0.0f32; CONV2D_SHARED];
    for wid in 0..groups {
        let mut t = wid;
        while t < ntiles {
            let x0 = (t % tiles_x) * CONV2D_TILE;
            let y0 = (t / tiles_x) * CONV2D_TILE;
            for lid in 0..WG {
                let mut s = lid;
                while s < tw * th {
                    let x = (x0 + s % tw) as i32 - p.rx as i32;
                    let y = (y0 + s / tw) as i32 - p.ry as i32;
                    let mut v = 0.0f32;
                    if x >= 0 && x < p.nx as i32 && y >= 0 && y < p.ny as i32 {
                        v = src[(y as u32 * p.nx + x as u32) as usize];
                    }
                    tile[s as usize] = v;
                    s += WG;
                }
            }
            for lid in 0..WG {
                let lx = lid % CONV2D_TILE;
                let ly = lid / CONV2D_TILE;
                let x = x0 + lx;
                let y = y0 + ly;
                if x < p.nx && y < p.ny {
                    let mut acc = 0.0f32;
                    for a in 0..=2 * p.ry {
                        let trow = (ly + 2 * p.ry - a) * tw;
                        let krow = p.tap_offset + a * kw;
                        for b in 0..=2 * p.rx {
                            acc += taps[(krow + b) as usize]
                                * tile[(trow + lx + 2 * p.rx - b) as usize];
                        }
                    }
                    dst[(y * p.nx + x) as usize] = acc;
                }
            }
            t += groups;
        }
    }
}

/// `at` of `regrid.wgsl`.
fn regrid_at(p: &RegridParams, src: &[f32], i: i32, j: i32) -> f32 {
    if i < 0 || j < 0 || i >= p.old_nx as i32 || j >= p.old_ny as i32 {
        return 0.0;
    }
    src[(j as u32 * p.old_nx + i as u32) as usize]
}

/// Port of `regrid.wgsl`.
pub fn regrid(p: &RegridParams, src: &[f32], dst: &mut [f32], groups: u32) {
    let n = p.nx * p.ny;
    let stride = groups * WG;
    for wid in 0..groups {
        for lid in 0..WG {
            let mut k = wid * WG + lid;
            while k < n {
                let di = offset_of(k % p.nx, p.hx);
                let dj = offset_of(k / p.nx, p.hy);
                let ci = cell_coord(p.frac_i, di, dj, p.ai_hi, p.ai_lo, p.aj_hi, p.aj_lo);
                let cj = cell_coord(p.frac_j, di, dj, p.bi_hi, p.bi_lo, p.bj_hi, p.bj_lo);
                let mut v = 0.0f32;
                if ci[0].abs() < 1.0e9 && cj[0].abs() < 1.0e9 {
                    let i0 = p.base_i + ci[0] as i32;
                    let j0 = p.base_j + cj[0] as i32;
                    if i0 >= -1 && j0 >= -1 && i0 < p.old_nx as i32 && j0 < p.old_ny as i32 {
                        let a = ci[1];
                        let b = cj[1];
                        v = (1.0 - a) * (1.0 - b) * regrid_at(p, src, i0, j0)
                            + a * (1.0 - b) * regrid_at(p, src, i0 + 1, j0)
                            + (1.0 - a) * b * regrid_at(p, src, i0, j0 + 1)
                            + a * b * regrid_at(p, src, i0 + 1, j0 + 1);
                        v = v.max(0.0);
                    }
                }
                dst[k as usize] = v;
                k += stride;
            }
        }
    }
}

/// Partials capacity in 32-bit words: [`MomentPartial`] per workgroup.
fn partial_words(max_groups: u32) -> usize {
    max_groups as usize * std::mem::size_of::<MomentPartial>() / 4
}

/// The "port" engine: an [`Engine`] that runs the shaders' CPU twins (the line-by-line
/// f32 CPU versions of the WGSL shaders in this file) on host vectors, so the shader
/// pipeline runs without a GPU. Used by tests; deterministic and single-threaded (a
/// correctness check, not a fast path).
pub struct PortEngine {
    limits: EngineLimits,
    slots: [Vec<f32>; 2],
    dem: Vec<f32>,
    taps: Vec<f32>,
    partials: Vec<u32>,
    scalars: [f32; N_SCALARS],
    moments: [MomentPartial; 1],
}

impl PortEngine {
    /// A port engine enforcing `limits` (e.g. an adapter's, to test refusals).
    pub fn new(limits: EngineLimits) -> Self {
        PortEngine {
            limits,
            slots: [Vec::new(), Vec::new()],
            dem: vec![0.0; 4],
            taps: vec![1.0],
            partials: vec![0; partial_words(limits.target_groups)],
            scalars: [0.0; N_SCALARS],
            moments: [MomentPartial::zero()],
        }
    }
}

impl Default for PortEngine {
    /// The WebGPU default limits: 128 MiB bindings, 65 535 workgroups.
    fn default() -> Self {
        Self::new(EngineLimits {
            max_storage_binding_bytes: 128 << 20,
            max_groups: 65_535,
            target_groups: SOFTWARE_TARGET_GROUPS,
        })
    }
}

impl Engine for PortEngine {
    fn name(&self) -> String {
        "shader ports (f32 CPU ports of the WGSL shaders)".into()
    }

    fn kind(&self) -> DeviceClass {
        DeviceClass::Cpu
    }

    fn limits(&self) -> EngineLimits {
        self.limits
    }

    fn ensure_slot(&mut self, slot: Slot, cells: usize) -> Result<()> {
        self.limits
            .check_binding(&format!("{cells} f32 density values"), cells)?;
        // Whole quads, as the element-wise passes read them (the arena rounds to 64).
        let cells = cells.next_multiple_of(4);
        let v = &mut self.slots[slot.index()];
        if v.len() < cells {
            v.resize(cells, 0.0);
        }
        Ok(())
    }

    fn write_slot(&mut self, slot: Slot, data: &[f32]) -> Result<()> {
        let v = &mut self.slots[slot.index()];
        if v.len() < data.len() {
            return Err(GpuError::Misuse(format!(
                "slot {slot:?} holds {} values, {} written",
                v.len(),
                data.len()
            ))
            .into());
        }
        v[..data.len()].copy_from_slice(data);
        Ok(())
    }

    fn set_dem(&mut self, dem: &Arc<Dem>) -> Result<f64> {
        let (posts, href) = dem_posts(dem);
        self.dem = posts;
        Ok(href)
    }

    fn write_taps(&mut self, taps: &[f32]) -> Result<()> {
        self.taps = taps.to_vec();
        Ok(())
    }

    fn read_words(&mut self, res: Resource, n: usize) -> Result<Vec<u32>> {
        let words: Vec<u32> = match res {
            Resource::Slot(s) => bytemuck::cast_slice(&self.slots[s.index()]).to_vec(),
            Resource::Dem => bytemuck::cast_slice(&self.dem).to_vec(),
            Resource::Partials => self.partials.clone(),
            Resource::Scalars => bytemuck::cast_slice(&self.scalars).to_vec(),
            Resource::Moments => bytemuck::cast_slice(&self.moments).to_vec(),
            Resource::Taps => bytemuck::cast_slice(&self.taps).to_vec(),
        };
        if words.len() < n {
            return Err(GpuError::Misuse(format!(
                "{res:?} holds {} words, {n} requested",
                words.len()
            ))
            .into());
        }
        Ok(words[..n].to_vec())
    }

    fn run(&mut self, ops: &[Op]) -> Result<Readback> {
        for op in ops {
            self.limits.check_groups(op)?;
        }
        // Partials grow to the largest first pass (as the wgpu engine's do).
        let need = ops
            .iter()
            .map(|o| partial_words(o.groups()))
            .max()
            .unwrap_or(0);
        if self.partials.len() < need {
            self.partials.resize(need, 0);
        }
        let caps = Capacities {
            slots: [self.slots[0].len(), self.slots[1].len()],
            dem: self.dem.len(),
            taps: self.taps.len(),
            partial_groups: (self.partials.len() * 4 / std::mem::size_of::<MomentPartial>()) as u32,
        };
        for op in ops {
            check_in_range(op, &caps)?;
        }
        for op in ops {
            port_of(op.shader())(self, op)?;
        }
        Ok(Readback {
            scalars: self.scalars,
            moments: self.moments[0],
        })
    }
}

/// Runs one [`Op`] of a shader on a [`PortEngine`]'s buffers (see [`port_of`]).
pub type PortFn = fn(&mut PortEngine, &Op) -> Result<()>;

/// The CPU twin that runs `shader`'s ops on a [`PortEngine`]: one `run_<shader>` per
/// row of the shader table ([`super::shaders::SHADERS`]).
pub fn port_of(shader: Shader) -> PortFn {
    match shader {
        Shader::Loglik => run_loglik,
        Shader::ReduceMax => run_reduce_max,
        Shader::Weight => run_weight,
        Shader::ReduceSum2 => run_reduce_sum2,
        Shader::Posterior => run_posterior,
        Shader::Sum => run_sum,
        Shader::ReduceSum => run_reduce_sum,
        Shader::Normalize => run_normalize,
        Shader::Moments => run_moments,
        Shader::ReduceMoments => run_reduce_moments,
        Shader::ConvX => run_conv_x,
        Shader::ConvY => run_conv_y,
        Shader::Conv2d => run_conv2d,
        Shader::Regrid => run_regrid,
        Shader::MassOutside => run_mass_outside,
    }
}

/// The density slot at position `binding` (≥ 1) of `op`'s logical buffers.
fn slot(op: &Op, binding: usize) -> Result<Slot> {
    match op.resources().get(binding - 1) {
        Some(Resource::Slot(s)) => Ok(*s),
        other => Err(GpuError::Misuse(format!(
            "{} binding {binding} is {other:?}, not a density slot",
            op.shader().label()
        ))
        .into()),
    }
}

// The CPU twins of `port_of`: each resolves the op's logical buffers (numbered
// from 1 in the order of the op's constructor in engine.rs; on the GPU the density
// slots among them are regions of one `cells` binding) to the engine's buffers and
// calls the port. A port engine holds one filter, so its bases are all 0.

/// `loglik`: 1 dem, 2 density, 3 ll, 4 partials.
fn run_loglik(e: &mut PortEngine, op: &Op) -> Result<()> {
    let (d, l) = two(&mut e.slots, slot(op, 2)?, slot(op, 3)?)?;
    let partials = bytemuck::cast_slice_mut(&mut e.partials);
    loglik(&op.params(), &e.dem, d, l, partials, op.groups());
    Ok(())
}

/// `reduce_max`: 1 partials, 2 scalars.
fn run_reduce_max(e: &mut PortEngine, op: &Op) -> Result<()> {
    let partials = bytemuck::cast_slice(&e.partials);
    reduce_max(&op.params(), partials, &mut e.scalars);
    Ok(())
}

/// `weight`: 1 density, 2 ll, 3 scalars, 4 partials.
fn run_weight(e: &mut PortEngine, op: &Op) -> Result<()> {
    let (d, l) = (
        &e.slots[slot(op, 1)?.index()],
        &e.slots[slot(op, 2)?.index()],
    );
    let partials = bytemuck::cast_slice_mut(&mut e.partials);
    weight(&op.params(), d, l, &e.scalars, partials, op.groups());
    Ok(())
}

/// `reduce_sum2`: 1 partials, 2 scalars.
fn run_reduce_sum2(e: &mut PortEngine, op: &Op) -> Result<()> {
    let partials = bytemuck::cast_slice(&e.partials);
    reduce_sum2(&op.params(), partials, &mut e.scalars);
    Ok(())
}

/// `posterior`: 1 density, 2 out, 3 scalars.
fn run_posterior(e: &mut PortEngine, op: &Op) -> Result<()> {
    let (d, o) = two(&mut e.slots, slot(op, 1)?, slot(op, 2)?)?;
    posterior(&op.params(), d, o, &e.scalars, op.groups());
    Ok(())
}

/// `mass_outside`: 1 density, 2 partials.
fn run_mass_outside(e: &mut PortEngine, op: &Op) -> Result<()> {
    let density = &e.slots[slot(op, 1)?.index()];
    let partials = bytemuck::cast_slice_mut(&mut e.partials);
    mass_outside(&op.params(), density, partials, op.groups());
    Ok(())
}

/// `sum`: 1 src, 2 partials.
fn run_sum(e: &mut PortEngine, op: &Op) -> Result<()> {
    let src = &e.slots[slot(op, 1)?.index()];
    sum(
        &op.params(),
        src,
        bytemuck::cast_slice_mut(&mut e.partials),
        op.groups(),
    );
    Ok(())
}

/// `reduce_sum`: 1 partials, 2 scalars.
fn run_reduce_sum(e: &mut PortEngine, op: &Op) -> Result<()> {
    reduce_sum(
        &op.params(),
        bytemuck::cast_slice(&e.partials),
        &mut e.scalars,
    );
    Ok(())
}

/// `normalize`: 1 data, 2 scalars.
fn run_normalize(e: &mut PortEngine, op: &Op) -> Result<()> {
    let data = &mut e.slots[slot(op, 1)?.index()];
    normalize(&op.params(), data, &e.scalars, op.groups());
    Ok(())
}

/// `moments`: 1 density, 2 partials.
fn run_moments(e: &mut PortEngine, op: &Op) -> Result<()> {
    let density = &e.slots[slot(op, 1)?.index()];
    let partials = bytemuck::cast_slice_mut(&mut e.partials);
    moments(&op.params(), density, partials, op.groups());
    Ok(())
}

/// `reduce_moments`: 1 partials, 2 result.
fn run_reduce_moments(e: &mut PortEngine, op: &Op) -> Result<()> {
    let partials = bytemuck::cast_slice(&e.partials);
    reduce_moments(&op.params(), partials, &mut e.moments);
    Ok(())
}

/// `conv_x`: 1 src, 2 dst, 3 taps.
fn run_conv_x(e: &mut PortEngine, op: &Op) -> Result<()> {
    let (s, d) = two(&mut e.slots, slot(op, 1)?, slot(op, 2)?)?;
    conv_x(&op.params(), s, d, &e.taps, op.groups());
    Ok(())
}

/// `conv_y`: 1 src, 2 dst, 3 taps.
fn run_conv_y(e: &mut PortEngine, op: &Op) -> Result<()> {
    let (s, d) = two(&mut e.slots, slot(op, 1)?, slot(op, 2)?)?;
    conv_y(&op.params(), s, d, &e.taps, op.groups());
    Ok(())
}

/// `conv2d`: 1 src, 2 dst, 3 taps.
fn run_conv2d(e: &mut PortEngine, op: &Op) -> Result<()> {
    let (s, d) = two(&mut e.slots, slot(op, 1)?, slot(op, 2)?)?;
    conv2d(&op.params(), s, d, &e.taps, op.groups());
    Ok(())
}

/// `regrid`: 1 src, 2 dst.
fn run_regrid(e: &mut PortEngine, op: &Op) -> Result<()> {
    let (s, d) = two(&mut e.slots, slot(op, 1)?, slot(op, 2)?)?;
    regrid(&op.params(), s, d, op.groups());
    Ok(())
}

/// A read view of slot `r` and a write view of slot `w` (which must differ, as a GPU
/// cannot bind one buffer both ways in one dispatch).
fn two(slots: &mut [Vec<f32>; 2], r: Slot, w: Slot) -> Result<(&[f32], &mut [f32])> {
    if r == w {
        return Err(GpuError::Misuse(format!(
            "slot {r:?} bound as both input and output of one dispatch"
        ))
        .into());
    }
    let [a, b] = slots;
    Ok(if r == Slot::A {
        (&a[..], &mut b[..])
    } else {
        (&b[..], &mut a[..])
    })
}
