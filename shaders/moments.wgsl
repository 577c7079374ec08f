// moments: first pass of the moment reduction. Per workgroup: Σp, Σp·u, Σp·v, Σp·u²,
// Σp·u·v, Σp·v² with (u, v) = (i − hx, j − hy) in cells from the centre cell, the mass
// in the outer `border` rings, and the largest p with its flat index (smallest index
// on ties). CPU port: port::moments.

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
@group(0) @binding(1) var<storage, read> cells: array<f32>;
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
    var a = moment_zero();
    for (var k = wid.x * WG + lid; k < n; k += stride) {
        let i = k % P.nx;
        let j = k / P.nx;
        let p = cells[B.a + k];
        let u = offset_of(i, P.hx);
        let v = offset_of(j, P.hy);
        let pu = p * u;
        let pv = p * v;
        a.s0 += p;
        a.su += pu;
        a.sv += pv;
        a.suu += pu * u;
        a.suv += pu * v;
        a.svv += pv * v;
        if (i < P.border || i + P.border >= P.nx || j < P.border || j + P.border >= P.ny) {
            a.border += p;
        }
        if (p > a.pmax) {
            a.pmax = p;
            a.imax = k;
        }
    }
    let r = tree_moments(lid, a);
    if (lid == 0u) {
        partials[B.partials + wid.x] = r;
    }
}
