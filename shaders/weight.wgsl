// weight: the two candidate normalisers of the update, without writing anything but the
// partial sums: per workgroup (S0, S1) with
//   S0 = Σ_k p_k · exp(ℓ_k − m),        m  = scalars[shift_index]     (max ℓ),
//   S1 = Σ_k exp(ℓ_k + ln p_k − m'),    m' = scalars[shift_index + 1] (max ℓ + ln p),
// over the cells with p_k > 0 and ℓ_k > NO_LL. The `posterior` shader then picks the
// first usable one on the GPU (`update_mode`), so the rare underflow fallback (S0 below
// MIN_UPDATE_SUM) needs no round trip to the host. One quad per iteration, lane-wise
// sums folded at the end (quad_lanes, fold4). CPU port: port::weight.

// Keep in sync with `WeightParams` in src/pmf/backend/gpu/params.rs.
struct WeightParams {
    n: u32,
    // The two shifts are scalars[shift_index] and scalars[shift_index + 1].
    shift_index: u32,
    _pad0: u32,
    _pad1: u32,
}

struct Item {
    p: WeightParams,
    b: Bases,
}

// The density is cells[b.a ..], ℓ is cells[b.b ..].
@group(0) @binding(0) var<uniform> items: array<Item, MAX_ITEMS>;
@group(0) @binding(1) var<storage, read> cells: array<vec4<f32>>;
@group(0) @binding(2) var<storage, read> scalars: array<f32>;
@group(0) @binding(3) var<storage, read_write> partials: array<vec2<f32>>;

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
    let m0 = scalars[B.scalars + P.shift_index];
    let m1 = scalars[B.scalars + P.shift_index + 1u];
    let stride = B.groups * WG;
    let nq = (P.n + 3u) / 4u;
    let a = B.a / 4u;
    let b = B.b / 4u;
    var acc0 = vec4<f32>(0.0);
    var acc1 = vec4<f32>(0.0);
    for (var q = wid.x * WG + lid; q < nq; q += stride) {
        let l = cells[b + q];
        let p = cells[a + q];
        let ok = quad_lanes(q, P.n) & has_weight(p, l);
        acc0 += select(vec4<f32>(0.0), update_weight(0u, p, l, m0, m1), ok);
        acc1 += select(vec4<f32>(0.0), update_weight(1u, p, l, m0, m1), ok);
    }
    let r = tree_sum2(lid, vec2<f32>(fold4(acc0), fold4(acc1)));
    if (lid == 0u) {
        partials[B.partials + wid.x] = r;
    }
}
