// reduce_moments: second pass of the moment reduction; one workgroup folds the
// partials into result[0]. CPU port: port::reduce_moments.

struct Item {
    p: ReduceParams,
    b: Bases,
}

@group(0) @binding(0) var<uniform> items: array<Item, MAX_ITEMS>;
@group(0) @binding(1) var<storage, read> partials: array<MomentPartial>;
@group(0) @binding(2) var<storage, read_write> moments: array<MomentPartial>;

@compute @workgroup_size(WG)
fn main(
    @builtin(local_invocation_index) lid: u32,
    @builtin(workgroup_id) wid: vec3<u32>,
) {
    let P = items[wid.y].p;
    let B = items[wid.y].b;
    var a = moment_zero();
    for (var k = lid; k < P.n_partials; k += WG) {
        a = moment_merge(a, partials[B.partials + k]);
    }
    let r = tree_moments(lid, a);
    if (lid == 0u) {
        moments[B.moments + P.out_index] = r;
    }
}
