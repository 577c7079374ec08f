// reduce_max: second pass of the (max ℓ, max ℓ + ln p) reduction. One workgroup folds
// the first pass's partials into scalars[out_index] and scalars[out_index + 1].
// CPU port: port::reduce_max.

@group(0) @binding(0) var<uniform> P: ReduceParams;
@group(0) @binding(1) var<storage, read> partials: array<vec2<f32>>;
@group(0) @binding(2) var<storage, read_write> scalars: array<f32>;

@compute @workgroup_size(WG)
fn main(@builtin(local_invocation_index) lid: u32) {
    var best = vec2<f32>(NO_LL, NO_LL);
    for (var k = lid; k < P.n_partials; k += WG) {
        best = max(best, partials[k]);
    }
    let r = tree_max2(lid, best);
    if (lid == 0u) {
        scalars[P.out_index] = r.x;
        scalars[P.out_index + 1u] = r.y;
    }
}
