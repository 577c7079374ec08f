// posterior: the update's result, written over the log-likelihoods in `out`:
//   mode 0: out_k = p_k · exp(ℓ_k − m) / S0,
//   mode 1: out_k = exp(ℓ_k + ln p_k − m') / S1,
//   mode 2: out_k = p_k (the evidence collapsed: the density is carried over unchanged),
// and out_k = 0 in modes 0 and 1 where p_k = 0 or ℓ_k = NO_LL. The mode is
// `update_mode(m, m', S0, S1)` of the scalars, evaluated identically by every invocation
// (and by the host on the read-back, through its port). One quad per iteration; the
// padding of the last quad is written back unchanged (quad_lanes). CPU port:
// port::posterior.

// Keep in sync with `PosteriorParams` in src/pmf/backend/gpu/params.rs.
struct PosteriorParams {
    n: u32,
    // m = scalars[shift_index], m' = scalars[shift_index + 1].
    shift_index: u32,
    // S0 = scalars[sum_index], S1 = scalars[sum_index + 1].
    sum_index: u32,
    _pad0: u32,
}

struct Item {
    p: PosteriorParams,
    b: Bases,
}

// The density is cells[b.a ..]; ℓ is read from, and the result written to, cells[b.b ..].
@group(0) @binding(0) var<uniform> items: array<Item, MAX_ITEMS>;
@group(0) @binding(1) var<storage, read_write> cells: array<vec4<f32>>;
@group(0) @binding(2) var<storage, read> scalars: array<f32>;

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
    let s0 = scalars[B.scalars + P.sum_index];
    let s1 = scalars[B.scalars + P.sum_index + 1u];
    let mode = update_mode(m0, m1, s0, s1);
    let inv = 1.0 / select(s1, s0, mode == 0u);
    let stride = B.groups * WG;
    let nq = (P.n + 3u) / 4u;
    let a = B.a / 4u;
    let b = B.b / 4u;
    for (var q = wid.x * WG + lid; q < nq; q += stride) {
        let l = cells[b + q];
        let p = cells[a + q];
        var v = p;
        if (mode != 2u) {
            let w = update_weight(mode, p, l, m0, m1) * inv;
            v = select(vec4<f32>(0.0), w, has_weight(p, l));
        }
        cells[b + q] = select(l, v, quad_lanes(q, P.n));
    }
}
