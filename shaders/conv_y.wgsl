// conv_y: the separable diffusion's pass along grid y with zero padding,
// dst(i, j) = Σ_{d=−R..R} k[R + d] · src(i, j + d), R = rx ≤ GPU_SEPARABLE_TILE_RADIUS,
// taps at taps[tap_offset ..]. Each tile is CONV_Y_COLS × CONV_Y_ROWS outputs; its
// CONV_Y_COLS × (CONV_Y_ROWS + 2R) inputs are staged in workgroup memory (12 KiB at
// R = 64), and so are the taps (once per workgroup, ordered by the first tile's barrier).
// CPU port: port::conv_y.

// The source is cells[b.a ..], the result goes to cells[b.b ..] (disjoint regions).
@group(0) @binding(0) var<uniform> items: array<ConvItem, MAX_ITEMS>;
@group(0) @binding(1) var<storage, read_write> cells: array<f32>;
@group(0) @binding(2) var<storage, read> taps: array<f32>;

var<workgroup> tile: array<f32, CONV_Y_COLS * (CONV_Y_ROWS + 2u * GPU_SEPARABLE_TILE_RADIUS)>;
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
    let lx = lid % CONV_Y_COLS;
    let ly = lid / CONV_Y_COLS;
    let tiles_x = (P.nx + CONV_Y_COLS - 1u) / CONV_Y_COLS;
    let tiles_y = (P.ny + CONV_Y_ROWS - 1u) / CONV_Y_ROWS;
    let ntiles = tiles_x * tiles_y;
    let rows_in = CONV_Y_ROWS + 2u * r;
    for (var s = lid; s <= 2u * r; s += WG) {
        ktaps[s] = taps[B.taps + P.tap_offset + s];
    }
    for (var t = wid.x; t < ntiles; t += B.groups) {
        let x0 = (t % tiles_x) * CONV_Y_COLS;
        let y0 = (t / tiles_x) * CONV_Y_ROWS;
        for (var s = lid; s < CONV_Y_COLS * rows_in; s += WG) {
            let x = x0 + s % CONV_Y_COLS;
            let y = i32(y0 + s / CONV_Y_COLS) - i32(r);
            var v = 0.0;
            if (x < P.nx && y >= 0 && y < i32(P.ny)) {
                v = cells[B.a + u32(y) * P.nx + x];
            }
            tile[s] = v;
        }
        workgroupBarrier();
        let x = x0 + lx;
        for (var q = 0u; q < CONV_Y_ROWS; q += WG / CONV_Y_COLS) {
            let ry = ly + q;
            let y = y0 + ry;
            if (x < P.nx && y < P.ny) {
                var acc = 0.0;
                for (var d = 0u; d <= 2u * r; d++) {
                    acc += ktaps[d] * tile[(ry + d) * CONV_Y_COLS + lx];
                }
                cells[B.b + y * P.nx + x] = acc;
            }
        }
        workgroupBarrier();
    }
}
