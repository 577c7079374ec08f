// mass_outside: first pass of the re-grid's cut check. Per workgroup (Σ p, Σ p outside)
// where cell (i, j) is outside when |u| > sx or |v| > sy, with its offset along the
// axes of the kept region (m) u = u0 + di·ui + dj·uj, v = v0 + di·vi + dj·vj,
// di = i − hx, dj = j − hy. One quad per iteration, lane-wise sums folded at the end
// (quad_lanes, fold4). `reduce_sum2` folds the partials. CPU port: port::mass_outside.

// Keep in sync with `MassOutsideParams` in src/pmf/backend/gpu/params.rs.
struct MassOutsideParams {
    nx: u32,
    ny: u32,
    hx: u32,
    hy: u32,
    u0: f32,
    ui: f32,
    uj: f32,
    sx: f32,
    v0: f32,
    vi: f32,
    vj: f32,
    sy: f32,
}

struct Item {
    p: MassOutsideParams,
    b: Bases,
}

// The density is cells[b.a ..].
@group(0) @binding(0) var<uniform> items: array<Item, MAX_ITEMS>;
@group(0) @binding(1) var<storage, read> cells: array<vec4<f32>>;
@group(0) @binding(2) var<storage, read_write> partials: array<vec2<f32>>;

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
    let a = B.a / 4u;
    var all = vec4<f32>(0.0);
    var out = vec4<f32>(0.0);
    for (var q = wid.x * WG + lid; q < nq; q += stride) {
        let k = vec4<u32>(4u * q) + vec4<u32>(0u, 1u, 2u, 3u);
        let di = offset4(k % vec4<u32>(P.nx), P.hx);
        let dj = offset4(k / vec4<u32>(P.nx), P.hy);
        let u = P.u0 + di * P.ui + dj * P.uj;
        let v = P.v0 + di * P.vi + dj * P.vj;
        let p = select(vec4<f32>(0.0), cells[a + q], quad_lanes(q, n));
        all += p;
        out += select(vec4<f32>(0.0), p, (abs(u) > vec4<f32>(P.sx)) | (abs(v) > vec4<f32>(P.sy)));
    }
    let r = tree_sum2(lid, vec2<f32>(fold4(all), fold4(out)));
    if (lid == 0u) {
        partials[B.partials + wid.x] = r;
    }
}
