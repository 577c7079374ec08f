// reduce_moments: second pass of the moment reduction; one workgroup folds the
// partials into result[0]. CPU port: port::reduce_moments.

@group(0) @binding(0) var<uniform> P: ReduceParams;
@group(0) @binding(1) var<storage, read> partials: array<MomentPartial>;
@group(0) @binding(2) var<storage, read_write> result: array<MomentPartial>;

@compute @workgroup_size(WG)
fn main(@builtin(local_invocation_index) lid: u32) {
    var a = moment_zero();
    for (var k = lid; k < P.n_partials; k += WG) {
        a = moment_merge(a, partials[k]);
    }
    let r = tree_moments(lid, a);
    if (lid == 0u) {
        result[P.out_index] = r;
    }
}
