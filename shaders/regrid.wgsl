// regrid: bilinear resampling of the old density onto a new grid, zero outside the old
// grid, negatives clamped to 0 (no renormalisation here). New cell (i, j) reads the old
// fractional cell (fi, fj) = base + frac + di·(ai, bi) + dj·(aj, bj), di = i − hx,
// dj = j − hy. CPU port: port::regrid.

// Keep in sync with `RegridParams` in src/pmf/backend/gpu/params.rs.
// Old fractional cell of new cell (i, j): base + frac + di·(ai, bi) + dj·(aj, bj), with
// di = i − hx, dj = j − hy the offsets from the new grid's centre cell and each step
// split into a 12-bit head and a tail (see `cell_coord`).
struct RegridParams {
    nx: u32,
    ny: u32,
    hx: u32,
    hy: u32,
    old_nx: u32,
    old_ny: u32,
    base_i: i32,
    base_j: i32,
    frac_i: f32,
    frac_j: f32,
    ai_hi: f32,
    ai_lo: f32,
    aj_hi: f32,
    aj_lo: f32,
    bi_hi: f32,
    bi_lo: f32,
    bj_hi: f32,
    bj_lo: f32,
    _pad0: u32,
    _pad1: u32,
}

struct Item {
    p: RegridParams,
    b: Bases,
}

// The old density is cells[b.a ..], the new one goes to cells[b.b ..] (disjoint).
@group(0) @binding(0) var<uniform> items: array<Item, MAX_ITEMS>;
@group(0) @binding(1) var<storage, read_write> cells: array<f32>;

fn at(P: RegridParams, src: u32, i: i32, j: i32) -> f32 {
    if (i < 0 || j < 0 || i >= i32(P.old_nx) || j >= i32(P.old_ny)) {
        return 0.0;
    }
    return cells[src + u32(j) * P.old_nx + u32(i)];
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
    for (var k = wid.x * WG + lid; k < n; k += stride) {
        let di = offset_of(k % P.nx, P.hx);
        let dj = offset_of(k / P.nx, P.hy);
        let ci = cell_coord(P.frac_i, di, dj, P.ai_hi, P.ai_lo, P.aj_hi, P.aj_lo);
        let cj = cell_coord(P.frac_j, di, dj, P.bi_hi, P.bi_lo, P.bj_hi, P.bj_lo);
        var v = 0.0;
        if (abs(ci.x) < 1.0e9 && abs(cj.x) < 1.0e9) {
            let i0 = P.base_i + i32(ci.x);
            let j0 = P.base_j + i32(cj.x);
            if (i0 >= -1 && j0 >= -1 && i0 < i32(P.old_nx) && j0 < i32(P.old_ny)) {
                let a = ci.y;
                let b = cj.y;
                v = (1.0 - a) * (1.0 - b) * at(P, B.a, i0, j0)
                    + a * (1.0 - b) * at(P, B.a, i0 + 1, j0)
                    + (1.0 - a) * b * at(P, B.a, i0, j0 + 1)
                    + a * b * at(P, B.a, i0 + 1, j0 + 1);
                v = max(v, 0.0);
            }
        }
        cells[B.b + k] = v;
    }
}
