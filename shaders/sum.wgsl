// sum: first pass of a sum reduction; one partial sum of `src` per workgroup.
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
@group(0) @binding(1) var<storage, read> cells: array<f32>;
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
    var acc = 0.0;
    for (var k = wid.x * WG + lid; k < P.n; k += stride) {
        acc += cells[B.a + k];
    }
    let r = tree_sum(lid, acc);
    if (lid == 0u) {
        partials[B.partials + wid.x] = r;
    }
}
