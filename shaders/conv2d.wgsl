// conv2d: direct 2-D convolution with zero padding for correlated diffusion kernels,
// dst(i, j) = Σ_{dj=−ry..ry} Σ_{di=−rx..rx} k(di, dj) · src(i − di, j − dj), taps
// row-major (2ry+1) × (2rx+1) at taps[tap_offset ..], centre (rx, ry). Each tile is
// CONV2D_TILE² outputs; its (TILE + 2rx) × (TILE + 2ry) inputs (≤ CONV2D_SHARED values)
// are staged in workgroup memory (the taps too, see `ktaps`; the first tile's barrier
// orders their stores before any read). CPU port: port::conv2d.

// The source is cells[b.a ..], the result goes to cells[b.b ..] (disjoint regions).
@group(0) @binding(0) var<uniform> items: array<ConvItem, MAX_ITEMS>;
@group(0) @binding(1) var<storage, read_write> cells: array<f32>;
@group(0) @binding(2) var<storage, read> taps: array<f32>;

var<workgroup> tile: array<f32, CONV2D_SHARED>;
// The taps, staged once per workgroup when they fit beside the tile in the 16 KiB of
// workgroup memory (kernels up to 21 × 21 taps, the VO's small correlated kernels);
// larger kernels are read from storage.
var<workgroup> ktaps: array<f32, CONV2D_TAPS>;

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
    let lx = lid % CONV2D_TILE;
    let ly = lid / CONV2D_TILE;
    let tw = CONV2D_TILE + 2u * P.rx;
    let th = CONV2D_TILE + 2u * P.ry;
    let kw = 2u * P.rx + 1u;
    let tiles_x = (P.nx + CONV2D_TILE - 1u) / CONV2D_TILE;
    let tiles_y = (P.ny + CONV2D_TILE - 1u) / CONV2D_TILE;
    let ntiles = tiles_x * tiles_y;
    let kn = kw * (2u * P.ry + 1u);
    let cached = kn <= CONV2D_TAPS;
    if (cached) {
        for (var s = lid; s < kn; s += WG) {
            ktaps[s] = taps[B.taps + P.tap_offset + s];
        }
    }
    for (var t = wid.x; t < ntiles; t += B.groups) {
        let x0 = (t % tiles_x) * CONV2D_TILE;
        let y0 = (t / tiles_x) * CONV2D_TILE;
        for (var s = lid; s < tw * th; s += WG) {
            let x = i32(x0 + s % tw) - i32(P.rx);
            let y = i32(y0 + s / tw) - i32(P.ry);
            var v = 0.0;
            if (x >= 0 && x < i32(P.nx) && y >= 0 && y < i32(P.ny)) {
                v = cells[B.a + u32(y) * P.nx + u32(x)];
            }
            tile[s] = v;
        }
        workgroupBarrier();
        let x = x0 + lx;
        let y = y0 + ly;
        if (x < P.nx && y < P.ny) {
            var acc = 0.0;
            for (var a = 0u; a <= 2u * P.ry; a++) {
                // Kernel row a is dj = a − ry; the source row is y − dj, tile row ly + 2ry − a.
                let trow = (ly + 2u * P.ry - a) * tw;
                if (cached) {
                    let krow = a * kw;
                    for (var b = 0u; b <= 2u * P.rx; b++) {
                        acc += ktaps[krow + b] * tile[trow + lx + 2u * P.rx - b];
                    }
                } else {
                    let krow = B.taps + P.tap_offset + a * kw;
                    for (var b = 0u; b <= 2u * P.rx; b++) {
                        acc += taps[krow + b] * tile[trow + lx + 2u * P.rx - b];
                    }
                }
            }
            cells[B.b + y * P.nx + x] = acc;
        }
        workgroupBarrier();
    }
}
