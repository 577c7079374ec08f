// reduce_sum: second pass of a sum reduction. One workgroup folds the partials into
// scalars[out_index]. CPU port: port::reduce_sum.

@group(0) @binding(0) var<uniform> P: ReduceParams;
@group(0) @binding(1) var<storage, read> partials: array<f32>;
@group(0) @binding(2) var<storage, read_write> scalars: array<f32>;

@compute @workgroup_size(WG)
fn main(@builtin(local_invocation_index) lid: u32) {
    var acc = 0.0;
    for (var k = lid; k < P.n_partials; k += WG) {
        acc += partials[k];
    }
    let r = tree_sum(lid, acc);
    if (lid == 0u) {
        scalars[P.out_index] = r;
    }
}
