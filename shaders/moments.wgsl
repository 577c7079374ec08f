// moments: first pass of the moment reduction. Per workgroup: Σp, Σp·u, Σp·v, Σp·u²,
// Σp·u·v, Σp·v² with (u, v) = (i − hx, j − hy) in cells from the centre cell, the mass
// in the outer `border` rings, and the largest p with its flat index (smallest index
// on ties). One quad per iteration with lane-wise accumulators; the four lanes are
// merged at the end, ((lane 0 ⊕ lane 1) ⊕ (lane 2 ⊕ lane 3)) with moment_merge.
// CPU port: port::moments.

// Keep in sync with `MomentParams` in src/pmf/backend/gpu/params.rs.
struct MomentParams {
    nx: u32,
    ny: u32,
    hx: u32,
    hy: u32,
    border: u32,
    _pad0: u32,
    _pad1: u32,
    _pad2: u32,
}

struct Item {
    p: MomentParams,
    b: Bases,
}

// The density is cells[b.a ..].
@group(0) @binding(0) var<uniform> items: array<Item, MAX_ITEMS>;
@group(0) @binding(1) var<storage, read> cells: array<vec4<f32>>;
@group(0) @binding(2) var<storage, read_write> partials: array<MomentPartial>;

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
    let nq = (n + 3u) / 4u;
    let base = B.a / 4u;
    let zero = vec4<f32>(0.0);
    var s0 = zero;
    var su = zero;
    var sv = zero;
    var suu = zero;
    var suv = zero;
    var svv = zero;
    var border = zero;
    var pmax = vec4<f32>(-1.0);
    var imax = vec4<u32>(NONE);
    let nx4 = vec4<u32>(P.nx);
    let ny4 = vec4<u32>(P.ny);
    let bd4 = vec4<u32>(P.border);
    for (var q = wid.x * WG + lid; q < nq; q += stride) {
        let lanes = quad_lanes(q, n);
        let k = vec4<u32>(4u * q) + vec4<u32>(0u, 1u, 2u, 3u);
        let i = k % nx4;
        let j = k / nx4;
        let p = select(zero, cells[base + q], lanes);
        let u = offset4(i, P.hx);
        let v = offset4(j, P.hy);
        let pu = p * u;
        let pv = p * v;
        s0 += p;
        su += pu;
        sv += pv;
        suu += pu * u;
        suv += pu * v;
        svv += pv * v;
        let edge = (i < bd4) | (i + bd4 >= nx4) | (j < bd4) | (j + bd4 >= ny4);
        border += select(zero, p, edge);
        let better = lanes & (p > pmax);
        pmax = select(pmax, p, better);
        imax = select(imax, k, better);
    }
    var lane: array<MomentPartial, 4>;
    for (var c = 0u; c < 4u; c++) {
        lane[c] = MomentPartial(s0[c], su[c], sv[c], suu[c], suv[c], svv[c], border[c], pmax[c], imax[c]);
    }
    let a = moment_merge(moment_merge(lane[0], lane[1]), moment_merge(lane[2], lane[3]));
    let r = tree_moments(lid, a);
    if (lid == 0u) {
        partials[B.partials + wid.x] = r;
    }
}
