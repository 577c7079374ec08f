//! Corner detection with spatial spread: Shi–Tomasi (minimum eigenvalue) corners,
//! bucketed on a grid with a minimum distance.
//!
//! # What is computed
//!
//! On a luminance image `I` (values in `[0, 1]`), the gradients are central
//! differences `Iₓ = (I(x+1) − I(x−1))/2`, `I_y` likewise (per pixel). The structure
//! tensor `M = Σ_w [Iₓ² IₓI_y; IₓI_y I_y²]` is summed over a `(2r+1)²` box (`r =`
//! [`DetectOptions::block_radius`]) and its smaller eigenvalue
//! `λ_min = (a + c)/2 − √(((a − c)/2)² + b²)` is the corner response (Shi & Tomasi,
//! *Good features to track*, 1994; intensity² per px², clamped at 0). Borders are
//! replicated: gradients use the nearest pixel inside, and the box takes the products
//! of the nearest row or column inside. It is computed row by row
//! ([`min_eigen_response`]): a row's products, their horizontal box sums into a ring of
//! the last `2r+1` rows, the vertical sums and `λ_min`, elementwise along rows
//! (vectorised, AVX2 where the CPU has it, [`crate::simd`]); each box is summed
//! directly in a fixed order, so a pixel's response does not depend on where it lies.
//!
//! A pixel is a candidate when its response is a strict 3 × 3 local maximum and at
//! least `quality · max λ_min`. Candidates are taken strongest first; one is kept when
//! no kept corner lies within `min_distance_px` of it and its grid cell
//! (`cell_px × cell_px`) holds fewer than `⌈2 · max_features / cells⌉` corners, until
//! `max_features` are kept: the strongest corners, spread over the image (no cell takes
//! more than twice its share). Corners closer than `border_px` to the image edge are
//! skipped. A flat, black or saturated image has no candidates: the result is empty,
//! never an error.
//!
//! Corner positions are pixel centres (`i + ½, j + ½`) of the image's own level.

use super::image::Gray;

/// Options of [`detect`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DetectOptions {
    /// Most corners returned, ≥ 1. Default 3000.
    pub max_features: usize,
    /// Relative response threshold, in (0, 1). Default 0.001 (OpenCV and VINS-Mono use
    /// 0.01; a lower one keeps the weaker corners of grass and road next to the strong
    /// ones of tree canopy, which matters on the Brighton frames).
    pub quality: f64,
    /// Minimum distance between corners (px), ≥ 0. Default 6.
    pub min_distance_px: f64,
    /// Grid cell size (px) of the spread constraint, ≥ 8. Default 24.
    pub cell_px: usize,
    /// Half-size of the structure-tensor box, ≥ 1. Default 2 (5 × 5).
    pub block_radius: usize,
    /// Corners closer than this to the edge (px) are skipped, ≥ 1. Default 20 (room for
    /// the descriptor patch).
    pub border_px: usize,
}

impl Default for DetectOptions {
    fn default() -> Self {
        DetectOptions {
            max_features: 3000,
            quality: 0.001,
            min_distance_px: 6.0,
            cell_px: 24,
            block_radius: 2,
            border_px: 20,
        }
    }
}

/// A detected corner: position (px, pixel centres of its level) and response.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Corner {
    pub x: f32,
    pub y: f32,
    /// `λ_min` of the structure tensor.
    pub response: f32,
}

/// The minimum-eigenvalue response image (see the module docs). Computed row by row:
/// the gradient products of a row, their horizontal `2r+1` box sums (border
/// replicated) into a ring of the last `2r+1` rows, then per output row the vertical
/// sums of the ring's rows and `λ_min`, all elementwise along rows (vectorised). Each
/// box is summed directly, not by running sums, so every pixel's value is the same
/// sum in the same order wherever it lies.
pub fn min_eigen_response(img: &Gray, block_radius: usize) -> Gray {
    let (w, h) = (img.width, img.height);
    let mut out = Gray::filled(w, h, 0.0);
    if w == 0 || h == 0 || img.data.len() < w * h {
        return out;
    }
    let r = block_radius.max(1);
    let k = 2 * r + 1;
    // ring[c][slot]: horizontal box sums of channel c (xx, xy, yy) of row `slot`'s
    // image row; `ext`: one product row with r replicated values on each side.
    let mut ring = vec![vec![0f32; k * w]; 3];
    let mut ext = [
        vec![0f32; w + 2 * r],
        vec![0f32; w + 2 * r],
        vec![0f32; w + 2 * r],
    ];
    let mut gx = vec![0f32; w];
    let mut gy = vec![0f32; w];
    let mut sums = [vec![0f32; w], vec![0f32; w], vec![0f32; w]];
    let mut done = 0; // image rows whose box sums are in the ring
    for y in 0..h {
        let last = (y + r).min(h - 1);
        while done <= last {
            let yy = done;
            let row = &img.data[yy * w..(yy + 1) * w];
            let up = &img.data[yy.saturating_sub(1) * w..][..w];
            let down = &img.data[(yy + 1).min(h - 1) * w..][..w];
            gradient_products(row, up, down, &mut gx, &mut gy, &mut ext, r);
            let slot = yy % k;
            for (c, e) in ext.iter().enumerate() {
                box_row(e, k, &mut ring[c][slot * w..(slot + 1) * w]);
            }
            done += 1;
        }
        for (c, acc) in sums.iter_mut().enumerate() {
            acc.fill(0.0);
            for d in 0..k {
                let yy = (y + d).saturating_sub(r).min(h - 1);
                let slot = yy % k;
                add_row(acc, &ring[c][slot * w..(slot + 1) * w]);
            }
        }
        let [a, b, c] = &sums;
        min_eigen_row(a, b, c, &mut out.data[y * w..(y + 1) * w]);
    }
    out
}

/// The gradient products of one image row (`row`, with the rows above and below,
/// border replicated) into `ext` (`[Iₓ², IₓI_y, I_y²]`, each with `r` replicated values
/// on both sides). `gx`, `gy`: scratch of the row's length.
fn gradient_products(
    row: &[f32],
    up: &[f32],
    down: &[f32],
    gx: &mut [f32],
    gy: &mut [f32],
    ext: &mut [Vec<f32>; 3],
    r: usize,
) {
    let w = row.len();
    gx[0] = 0.5 * (row[1.min(w - 1)] - row[0]);
    gx[w - 1] = 0.5 * (row[w - 1] - row[w.saturating_sub(2)]);
    if w > 2 {
        central_row(&row[..w - 2], &row[2..], &mut gx[1..w - 1]);
    }
    central_row(up, down, gy);
    let [xx, xy, yy] = ext;
    products_row(
        gx,
        gy,
        &mut xx[r..r + w],
        &mut xy[r..r + w],
        &mut yy[r..r + w],
    );
    for e in ext.iter_mut() {
        let (first, last) = (e[r], e[r + w - 1]);
        e[..r].fill(first);
        e[r + w..].fill(last);
    }
}

crate::simd::avx2_dispatch! {
    /// `out[i] = (b[i] − a[i]) / 2`.
    fn central_row(a: &[f32], b: &[f32], out: &mut [f32]) {
        for ((o, &a), &b) in out.iter_mut().zip(a).zip(b) {
            *o = 0.5 * (b - a);
        }
    }
}

crate::simd::avx2_dispatch! {
    /// `xx = gx²`, `xy = gx gy`, `yy = gy²`, elementwise.
    fn products_row(gx: &[f32], gy: &[f32], xx: &mut [f32], xy: &mut [f32], yy: &mut [f32]) {
        let n = gx.len();
        let (gy, xx, xy, yy) = (&gy[..n], &mut xx[..n], &mut xy[..n], &mut yy[..n]);
        for i in 0..n {
            xx[i] = gx[i] * gx[i];
            xy[i] = gx[i] * gy[i];
            yy[i] = gy[i] * gy[i];
        }
    }
}

crate::simd::avx2_dispatch! {
    /// `out[i] = Σ_{d<k} e[i + d]` (`e` holds `out.len() + k − 1` values), summed in
    /// order of `d`.
    fn box_row(e: &[f32], k: usize, out: &mut [f32]) {
        let n = out.len();
        out.copy_from_slice(&e[..n]);
        for d in 1..k {
            for (o, &v) in out.iter_mut().zip(&e[d..d + n]) {
                *o += v;
            }
        }
    }
}

crate::simd::avx2_dispatch! {
    /// `acc[i] += v[i]`.
    fn add_row(acc: &mut [f32], v: &[f32]) {
        for (a, &v) in acc.iter_mut().zip(v) {
            *a += v;
        }
    }
}

crate::simd::avx2_dispatch! {
    /// `out[i] = max(0, λ_min([a b; b c]))` per pixel.
    fn min_eigen_row(a: &[f32], b: &[f32], c: &[f32], out: &mut [f32]) {
        let n = out.len();
        let (a, b, c) = (&a[..n], &b[..n], &c[..n]);
        for i in 0..n {
            let m = 0.5 * (a[i] + c[i]);
            let e = a[i] - c[i];
            let d = (0.25 * e * e + b[i] * b[i]).sqrt();
            out[i] = (m - d).max(0.0);
        }
    }
}

crate::simd::avx2_dispatch! {
    /// `mask[i]`: whether pixel `x = x0 + i` of the row `mid` is a candidate: at least
    /// `thr` and a strict 3 × 3 local maximum, ties going to the neighbour first in
    /// row-major order (strictly above the left and upper neighbours, at least the
    /// right and lower ones), so a plateau keeps exactly one pixel. `x0 ≥ 1` and the
    /// rows reach `x0 + mask.len()`.
    fn local_max_row(up: &[f32], mid: &[f32], down: &[f32], thr: f32, mask: &mut [bool], x0: usize) {
        let n = mask.len();
        let (up, mid, down) = (
            &up[x0 - 1..x0 + n + 1],
            &mid[x0 - 1..x0 + n + 1],
            &down[x0 - 1..x0 + n + 1],
        );
        for i in 0..n {
            let v = mid[i + 1];
            mask[i] = (v >= thr)
                & (v > mid[i])
                & (v >= mid[i + 2])
                & (v > up[i])
                & (v > up[i + 1])
                & (v > up[i + 2])
                & (v >= down[i])
                & (v >= down[i + 1])
                & (v >= down[i + 2]);
        }
    }
}

/// A candidate corner: its response and pixel `(x, y)`.
type Candidate = (f32, usize, usize);

/// The candidates' order: strongest first, then by row and column (a total order: the
/// responses are finite and positive).
fn candidate_order(a: &Candidate, b: &Candidate) -> std::cmp::Ordering {
    b.0.total_cmp(&a.0).then(a.2.cmp(&b.2)).then(a.1.cmp(&b.1))
}

/// The pixels of the response image at least `border` px from its edges that are
/// candidates (see [`local_max_row`]), in row-major order.
fn local_maxima(resp: &Gray, thr: f32, border: usize) -> Vec<Candidate> {
    let (w, h, b) = (resp.width, resp.height, border);
    let mut cands: Vec<Candidate> = Vec::new();
    let mut mask = vec![false; w];
    for y in b..h - b {
        let row = |yy: usize| &resp.data[yy * w..(yy + 1) * w];
        local_max_row(row(y - 1), row(y), row(y + 1), thr, &mut mask[b..w - b], b);
        for (x, _) in mask
            .iter()
            .enumerate()
            .skip(b)
            .take(w - 2 * b)
            .filter(|m| *m.1)
        {
            cands.push((resp.data[y * w + x], x, y));
        }
    }
    cands
}

/// The kept corners on a grid of cells of side `min_distance` (≥ 1 px), for the
/// minimum-distance test. Corners at least that far apart fit at most four to a square
/// of that side (one per corner of it), so four slots per cell suffice.
struct Occupancy {
    /// The minimum distance (px, ≥ 0); 0 turns the test off.
    md: f64,
    /// The cells' side (px).
    side: f64,
    ow: usize,
    oh: usize,
    cells: Vec<([(f32, f32); 4], u8)>,
}

impl Occupancy {
    /// An empty grid over a `w × h` image.
    fn new(w: usize, h: usize, min_distance_px: f64) -> Occupancy {
        let md = min_distance_px.max(0.0);
        let side = md.max(1.0);
        let (ow, oh) = (
            (w as f64 / side).ceil() as usize + 1,
            (h as f64 / side).ceil() as usize + 1,
        );
        Occupancy {
            md,
            side,
            ow,
            oh,
            cells: vec![([(0.0, 0.0); 4], 0); ow * oh],
        }
    }

    /// The cell of the position `(px, py)`.
    fn cell_of(&self, px: f32, py: f32) -> (isize, isize) {
        (
            (px as f64 / self.side) as isize,
            (py as f64 / self.side) as isize,
        )
    }

    /// Whether no kept corner in the 3 × 3 cells around `(ox, oy)` is closer than the
    /// minimum distance to `(px, py)`.
    fn is_free(&self, (ox, oy): (isize, isize), px: f32, py: f32) -> bool {
        let md = self.md;
        if md > 0.0 {
            for dy in -1..=1 {
                for dx in -1..=1 {
                    let (cx, cy) = (ox + dx, oy + dy);
                    if cx < 0 || cy < 0 || cx >= self.ow as isize || cy >= self.oh as isize {
                        continue;
                    }
                    let (slots, n) = &self.cells[cy as usize * self.ow + cx as usize];
                    for &(qx, qy) in &slots[..*n as usize] {
                        let d2 = ((qx - px) as f64).powi(2) + ((qy - py) as f64).powi(2);
                        if d2 < md * md {
                            return false;
                        }
                    }
                }
            }
        }
        true
    }

    /// Keeps the corner `(px, py)` in its cell `(ox, oy)`.
    fn insert(&mut self, (ox, oy): (isize, isize), px: f32, py: f32) {
        let (slots, n) = &mut self.cells[oy as usize * self.ow + ox as usize];
        // With md = 0 (no minimum distance) the grid is not consulted.
        if (*n as usize) < slots.len() {
            slots[*n as usize] = (px, py);
            *n += 1;
        }
    }
}

/// The corners kept from the candidates in [`candidate_order`] (the first `head`
/// already sorted, the rest sorted only if the selection gets to them): at most
/// `max_features`, at most a cap per spread cell, none closer than the minimum
/// distance to one kept before.
fn select_spread(
    cands: &mut [Candidate],
    head: usize,
    w: usize,
    h: usize,
    opts: &DetectOptions,
) -> Vec<Corner> {
    let cell = opts.cell_px.max(8);
    let (gw, gh) = (w.div_ceil(cell), h.div_ceil(cell));
    let cap = (2 * opts.max_features).div_ceil(gw * gh).max(1);
    let mut per_cell = vec![0usize; gw * gh];
    let mut occ = Occupancy::new(w, h, opts.min_distance_px);
    let mut out = Vec::with_capacity(opts.max_features);
    let mut k = 0;
    while k < cands.len() && out.len() < opts.max_features {
        if k == head {
            cands[head..].sort_unstable_by(candidate_order);
        }
        let (v, x, y) = cands[k];
        k += 1;
        let c = (y / cell) * gw + x / cell;
        if per_cell[c] >= cap {
            continue;
        }
        let (px, py) = (x as f32 + 0.5, y as f32 + 0.5);
        let o = occ.cell_of(px, py);
        if !occ.is_free(o, px, py) {
            continue;
        }
        occ.insert(o, px, py);
        per_cell[c] += 1;
        out.push(Corner {
            x: px,
            y: py,
            response: v,
        });
    }
    out
}

/// Shi–Tomasi corners with spread (see the module docs).
pub fn detect(img: &Gray, opts: &DetectOptions) -> Vec<Corner> {
    let (w, h) = (img.width, img.height);
    let b = opts.border_px.max(1);
    if w <= 2 * b + 2 || h <= 2 * b + 2 || opts.max_features == 0 {
        return Vec::new();
    }
    let resp = min_eigen_response(img, opts.block_radius.max(1));
    let max_r = resp.data.iter().cloned().fold(0f32, f32::max);
    // A flat image: nothing to detect (also below any meaningful texture).
    if !(max_r > 1e-10) {
        return Vec::new();
    }
    let thr = (opts.quality as f32) * max_r;
    let mut cands = local_maxima(&resp, thr, b);
    // Only the strongest few times `max_features` are sorted at first, the rest only
    // if the selection gets to them: the same order.
    let head = (4 * opts.max_features).min(cands.len());
    if head < cands.len() {
        cands.select_nth_unstable_by(head, candidate_order);
    }
    cands[..head].sort_unstable_by(candidate_order);
    select_spread(&mut cands, head, w, h, opts)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A checkerboard of 16-px squares: corners at multiples of 16.
    fn checker(w: usize, h: usize) -> Gray {
        let mut g = Gray::filled(w, h, 0.0);
        for y in 0..h {
            for x in 0..w {
                g.data[y * w + x] = if ((x / 16) + (y / 16)) % 2 == 0 {
                    0.2
                } else {
                    0.8
                };
            }
        }
        g
    }

    #[test]
    fn box_sums_match_direct_sums() {
        // λ_min of a random image equals the direct 5 × 5 computation.
        let w = 23;
        let mut g = Gray::filled(w, 17, 0.0);
        for (i, v) in g.data.iter_mut().enumerate() {
            *v = ((i * 7919) % 101) as f32 / 101.0;
        }
        let fast = min_eigen_response(&g, 2);
        for &(x, y) in &[(0usize, 0usize), (5, 7), (22, 16), (11, 0), (3, 16)] {
            let (mut a, mut b, mut c) = (0f32, 0f32, 0f32);
            for dy in -2isize..=2 {
                for dx in -2isize..=2 {
                    let (xx, yy) = (x as isize + dx, y as isize + dy);
                    let (px, py) = (xx.clamp(0, 22), yy.clamp(0, 16));
                    let gx = 0.5 * (g.at((px + 1).min(22), py) - g.at((px - 1).max(0), py));
                    let gy = 0.5 * (g.at(px, (py + 1).min(16)) - g.at(px, (py - 1).max(0)));
                    a += gx * gx;
                    b += gx * gy;
                    c += gy * gy;
                }
            }
            let want = (0.5 * (a + c) - (0.25 * (a - c).powi(2) + b * b).sqrt()).max(0.0);
            assert!((fast.data[y * w + x] - want).abs() < 1e-5, "({x}, {y})");
        }
    }

    #[test]
    fn corners_are_spread_and_apart() {
        let g = checker(320, 240);
        let opts = DetectOptions {
            max_features: 100,
            min_distance_px: 10.0,
            quality: 0.01,
            cell_px: 48,
            ..Default::default()
        };
        let c = detect(&g, &opts);
        assert!(c.len() >= 80, "{} corners", c.len());
        for (i, a) in c.iter().enumerate() {
            // Each corner is at a checker corner (within the 5 × 5 block).
            let fx = (a.x / 16.0).round() * 16.0;
            let fy = (a.y / 16.0).round() * 16.0;
            assert!((a.x - fx).abs() <= 2.5 && (a.y - fy).abs() <= 2.5, "{a:?}");
            for b in &c[i + 1..] {
                assert!(((a.x - b.x).powi(2) + (a.y - b.y).powi(2)).sqrt() >= 10.0);
            }
        }
        // Spread: corners in all four quadrants.
        for (qx, qy) in [(0, 0), (1, 0), (0, 1), (1, 1)] {
            assert!(c
                .iter()
                .any(|a| (a.x > 160.0) as i32 == qx && (a.y > 120.0) as i32 == qy));
        }
        // A flat image has none.
        assert!(detect(&Gray::filled(320, 240, 1.0), &opts).is_empty());
    }
    /// The selection of the module docs, by brute force: every candidate (3 × 3
    /// maximum at or above the threshold) in the total order, each checked against
    /// all kept corners.
    fn detect_brute_force(img: &Gray, opts: &DetectOptions) -> Vec<Corner> {
        let (w, h, b) = (img.width, img.height, opts.border_px.max(1));
        let resp = min_eigen_response(img, opts.block_radius.max(1));
        let at = |x: usize, y: usize| resp.data[y * w + x];
        let max_r = resp.data.iter().cloned().fold(0f32, f32::max);
        let thr = opts.quality as f32 * max_r;
        let mut cands = Vec::new();
        for y in b..h - b {
            for x in b..w - b {
                let v = at(x, y);
                // Above the neighbours before it in row-major order, at least those
                // after (a plateau keeps its first pixel).
                let strict = (0..9).filter(|&k| k != 4).all(|k| {
                    let n = at(x + k % 3 - 1, y + k / 3 - 1);
                    if k < 4 {
                        v > n
                    } else {
                        v >= n
                    }
                });
                if v >= thr && strict {
                    cands.push((v, x, y));
                }
            }
        }
        cands.sort_by(|a, b| b.0.total_cmp(&a.0).then(a.2.cmp(&b.2)).then(a.1.cmp(&b.1)));
        let cell = opts.cell_px.max(8);
        let (gw, gh) = (w.div_ceil(cell), h.div_ceil(cell));
        let cap = (2 * opts.max_features).div_ceil(gw * gh).max(1);
        let mut per_cell = vec![0usize; gw * gh];
        let mut out: Vec<Corner> = Vec::new();
        for (v, x, y) in cands {
            let (px, py) = (x as f32 + 0.5, y as f32 + 0.5);
            let c = (y / cell) * gw + x / cell;
            let near = out.iter().any(|q| {
                ((q.x - px) as f64).powi(2) + ((q.y - py) as f64).powi(2)
                    < opts.min_distance_px.powi(2)
            });
            if per_cell[c] < cap && !near && out.len() < opts.max_features {
                per_cell[c] += 1;
                out.push(Corner {
                    x: px,
                    y: py,
                    response: v,
                });
            }
        }
        out
    }

    #[test]
    fn selection_equals_the_brute_force_one() {
        // The partial sort and the occupancy grid pick exactly the corners, in the
        // order, of the direct rule: few corners (the sorted head suffices), a wide
        // minimum distance that rejects most of the head (the selection reaches the
        // rest, sorted then), more corners than candidates, and minimum distances that
        // are not whole pixels or are zero.
        let g = crate::vision::image::test_frame(320, 240, 0.0, 0.0);
        for (n, md) in [
            (50, 6.0),
            (50, 40.0),
            (400, 6.0),
            (5000, 6.0),
            (300, 2.5),
            (300, 0.0),
        ] {
            let opts = DetectOptions {
                max_features: n,
                min_distance_px: md,
                ..Default::default()
            };
            let fast = detect(&g, &opts);
            assert!(
                fast.len() >= n.min(400) / 2 || md > 30.0,
                "{n}: {} corners",
                fast.len()
            );
            assert_eq!(fast, detect_brute_force(&g, &opts), "{n} corners, {md} px");
        }
    }
}
