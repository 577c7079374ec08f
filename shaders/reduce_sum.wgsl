// reduce_sum: second pass of a sum reduction. One workgroup folds the partials into
// scalars[out_index]. CPU port: port::reduce_sum.

struct Item {
    p: ReduceParams,
    b: Bases,
}

@group(0) @binding(0) var<uniform> items: array<Item, MAX_ITEMS>;
@group(0) @binding(1) var<storage, read> partials: array<f32>;
@group(0) @binding(2) var<storage, read_write> scalars: array<f32>;

@compute @workgroup_size(WG)
fn main(
    @builtin(local_invocation_index) lid: u32,
    @builtin(workgroup_id) wid: vec3<u32>,
) {
    let P = items[wid.y].p;
    let B = items[wid.y].b;
    var acc = 0.0;
    for (var k = lid; k < P.n_partials; k += WG) {
        acc += partials[B.partials + k];
    }
    let r = tree_sum(lid, acc);
    if (lid == 0u) {
        scalars[B.scalars + P.out_index] = r;
    }
}
