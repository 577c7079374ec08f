// normalize: data_k ← data_k · (1 / S), S = scalars[sum_index], in place; writes
// nothing unless min_sum < S < 3e38 and (guard_index == NONE or
// scalars[guard_index] > NO_LL), so a collapsed update or an empty grid leaves the
// buffer as it was. One quad per iteration (see quad_lanes). CPU port: port::normalize.

// Keep in sync with `NormParams` in src/pmf/backend/gpu/params.rs.
struct NormParams {
    n: u32,
    // The sum S to divide by is scalars[sum_index]; nothing is written unless
    // min_sum < S < 3e38 and (guard_index == NONE or scalars[guard_index] > NO_LL).
    sum_index: u32,
    guard_index: u32,
    min_sum: f32,
}

struct Item {
    p: NormParams,
    b: Bases,
}

// The data are cells[b.a ..].
@group(0) @binding(0) var<uniform> items: array<Item, MAX_ITEMS>;
@group(0) @binding(1) var<storage, read_write> cells: array<vec4<f32>>;
@group(0) @binding(2) var<storage, read> scalars: array<f32>;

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
    let s = scalars[B.scalars + P.sum_index];
    var ok = s > P.min_sum && s < 3.0e38;
    if (P.guard_index != NONE) {
        ok = ok && scalars[B.scalars + P.guard_index] > NO_LL;
    }
    if (!ok) {
        return;
    }
    let inv = 1.0 / s;
    let stride = B.groups * WG;
    let nq = (P.n + 3u) / 4u;
    let a = B.a / 4u;
    for (var q = wid.x * WG + lid; q < nq; q += stride) {
        let v = cells[a + q];
        cells[a + q] = select(v, v * inv, quad_lanes(q, P.n));
    }
}
