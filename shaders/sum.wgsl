// sum: first pass of a sum reduction; one partial sum of `src` per workgroup. Each
// invocation sums its quads lane by lane and folds the lanes (fold4) at the end.
// CPU port: port::sum.

// Keep in sync with `SumParams` in src/pmf/backend/gpu/params.rs.
struct SumParams {
    n: u32,
    _pad0: u32,
    _pad1: u32,
    _pad2: u32,
}

struct Item {
    p: SumParams,
    b: Bases,
}

// The values summed are cells[b.a ..].
@group(0) @binding(0) var<uniform> items: array<Item, MAX_ITEMS>;
@group(0) @binding(1) var<storage, read> cells: array<vec4<f32>>;
@group(0) @binding(2) var<storage, read_write> partials: array<f32>;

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
    let stride = B.groups * WG;
    let nq = (P.n + 3u) / 4u;
    let a = B.a / 4u;
    var acc = vec4<f32>(0.0);
    for (var q = wid.x * WG + lid; q < nq; q += stride) {
        acc += select(vec4<f32>(0.0), cells[a + q], quad_lanes(q, P.n));
    }
    let r = tree_sum(lid, fold4(acc));
    if (lid == 0u) {
        partials[B.partials + wid.x] = r;
    }
}
