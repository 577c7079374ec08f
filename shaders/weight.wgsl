// weight: the unnormalised posterior of the update, in place over the log-likelihoods:
// mode 0: w_k = p_k · exp(ℓ_k − m), mode 1: w_k = exp(ℓ_k + ln p_k − m), with
// m = scalars[shift_index]; w_k = 0 where p_k = 0 or ℓ_k = NO_LL. Writes one partial
// sum of w per workgroup. CPU port: port::weight.

// Keep in sync with `WeightParams` in src/pmf/backend/gpu/params.rs.
struct WeightParams {
    n: u32,
    // 0: w = p·exp(ℓ − scalars[shift_index]); 1: w = exp(ℓ + ln p − scalars[shift_index]).
    mode: u32,
    shift_index: u32,
    _pad: u32,
}

@group(0) @binding(0) var<uniform> P: WeightParams;
@group(0) @binding(1) var<storage, read> density: array<f32>;
@group(0) @binding(2) var<storage, read_write> w: array<f32>;
@group(0) @binding(3) var<storage, read> scalars: array<f32>;
@group(0) @binding(4) var<storage, read_write> partials: array<f32>;

@compute @workgroup_size(WG)
fn main(
    @builtin(local_invocation_index) lid: u32,
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
) {
    let shift = scalars[P.shift_index];
    let stride = nwg.x * WG;
    var acc = 0.0;
    for (var k = wid.x * WG + lid; k < P.n; k += stride) {
        let l = w[k];
        let p = density[k];
        var v = 0.0;
        if (p > 0.0 && l > NO_LL) {
            if (P.mode == 0u) {
                v = p * exp(l - shift);
            } else {
                v = exp(l + log(p) - shift);
            }
        }
        w[k] = v;
        acc += v;
    }
    let r = tree_sum(lid, acc);
    if (lid == 0u) {
        partials[wid.x] = r;
    }
}
