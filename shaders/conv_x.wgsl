// conv_x: the separable diffusion's pass along grid x with zero padding,
// dst(i, j) = Σ_{d=−R..R} k[R + d] · src(i + d, j), R = rx ≤ GPU_SEPARABLE_TILE_RADIUS,
// taps at taps[tap_offset ..]. Each tile is WG outputs of one row; its WG + 2R inputs are
// staged in workgroup memory, and so are the taps (once per workgroup; the first tile's
// barrier orders their stores before any read). CPU port: port::conv_x.

// The source is cells[b.a ..], the result goes to cells[b.b ..] (disjoint regions).
@group(0) @binding(0) var<uniform> items: array<ConvItem, MAX_ITEMS>;
@group(0) @binding(1) var<storage, read_write> cells: array<f32>;
@group(0) @binding(2) var<storage, read> taps: array<f32>;

var<workgroup> tile: array<f32, WG + 2u * GPU_SEPARABLE_TILE_RADIUS>;
// The 2R + 1 taps, staged once per workgroup (read 2R + 1 times per output).
var<workgroup> ktaps: array<f32, 2u * GPU_SEPARABLE_TILE_RADIUS + 1u>;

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
    let r = P.rx;
    let tiles_per_row = (P.nx + WG - 1u) / WG;
    let ntiles = tiles_per_row * P.ny;
    for (var s = lid; s <= 2u * r; s += WG) {
        ktaps[s] = taps[B.taps + P.tap_offset + s];
    }
    for (var t = wid.x; t < ntiles; t += B.groups) {
        let j = t / tiles_per_row;
        let x0 = (t % tiles_per_row) * WG;
        let row = j * P.nx;
        for (var s = lid; s < WG + 2u * r; s += WG) {
            let x = i32(x0 + s) - i32(r);
            var v = 0.0;
            if (x >= 0 && x < i32(P.nx)) {
                v = cells[B.a + row + u32(x)];
            }
            tile[s] = v;
        }
        workgroupBarrier();
        let i = x0 + lid;
        if (i < P.nx) {
            var acc = 0.0;
            for (var d = 0u; d <= 2u * r; d++) {
                acc += ktaps[d] * tile[lid + d];
            }
            cells[B.b + row + i] = acc;
        }
        workgroupBarrier();
    }
}
