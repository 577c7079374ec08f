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
//! *Good features to track*, 1994).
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

/// The minimum-eigenvalue response image (see the module docs).
pub fn min_eigen_response(img: &Gray, block_radius: usize) -> Gray {
    let (w, h) = (img.width, img.height);
    let mut gxx = vec![0f32; w * h];
    let mut gxy = vec![0f32; w * h];
    let mut gyy = vec![0f32; w * h];
    for y in 0..h {
        let ym = y.saturating_sub(1);
        let yp = (y + 1).min(h - 1);
        for x in 0..w {
            let xm = x.saturating_sub(1);
            let xp = (x + 1).min(w - 1);
            let ix = 0.5 * (img.data[y * w + xp] - img.data[y * w + xm]);
            let iy = 0.5 * (img.data[yp * w + x] - img.data[ym * w + x]);
            let i = y * w + x;
            gxx[i] = ix * ix;
            gxy[i] = ix * iy;
            gyy[i] = iy * iy;
        }
    }
    let r = block_radius as isize;
    let bx = |v: &[f32]| -> Vec<f32> {
        // Box sum, separable, by running sums over the border-replicated line.
        let ru = r as usize;
        let mut t = vec![0f32; w * h];
        let mut ext = Vec::with_capacity(w.max(h) + 2 * ru);
        for y in 0..h {
            let row = &v[y * w..(y + 1) * w];
            ext.clear();
            ext.extend(
                (0..w + 2 * ru).map(|i| row[(i as isize - r).clamp(0, w as isize - 1) as usize]),
            );
            let mut acc: f32 = ext[..2 * ru + 1].iter().sum();
            for x in 0..w {
                t[y * w + x] = acc;
                if x + 2 * ru + 1 < ext.len() {
                    acc += ext[x + 2 * ru + 1] - ext[x];
                }
            }
        }
        let mut o = vec![0f32; w * h];
        let mut acc = vec![0f32; w];
        let rowi = |y: isize| (y.clamp(0, h as isize - 1) as usize) * w;
        for d in -r..=r {
            let src = &t[rowi(d)..rowi(d) + w];
            for (a, s) in acc.iter_mut().zip(src) {
                *a += s;
            }
        }
        for y in 0..h {
            o[y * w..(y + 1) * w].copy_from_slice(&acc);
            let (add, sub) = (rowi(y as isize + r + 1), rowi(y as isize - r));
            for x in 0..w {
                acc[x] += t[add + x] - t[sub + x];
            }
        }
        o
    };
    let (a, b, c) = (bx(&gxx), bx(&gxy), bx(&gyy));
    let data = (0..w * h)
        .map(|i| {
            let m = 0.5 * (a[i] + c[i]);
            let d = (0.25 * (a[i] - c[i]).powi(2) + b[i] * b[i]).sqrt();
            (m - d).max(0.0)
        })
        .collect();
    Gray {
        width: w,
        height: h,
        data,
    }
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
    let mut cands: Vec<(f32, usize, usize)> = Vec::new();
    for y in b..h - b {
        for x in b..w - b {
            let v = resp.data[y * w + x];
            if v < thr {
                continue;
            }
            let mut is_max = true;
            'n: for dy in -1isize..=1 {
                for dx in -1isize..=1 {
                    if dx == 0 && dy == 0 {
                        continue;
                    }
                    let u = resp.data[(y as isize + dy) as usize * w + (x as isize + dx) as usize];
                    // Strict on one side, so a plateau keeps exactly one pixel.
                    if u > v || (u == v && (dy < 0 || (dy == 0 && dx < 0))) {
                        is_max = false;
                        break 'n;
                    }
                }
            }
            if is_max {
                cands.push((v, x, y));
            }
        }
    }
    cands.sort_by(|a, b| {
        b.0.partial_cmp(&a.0)
            .unwrap_or(std::cmp::Ordering::Equal)
            .then(a.2.cmp(&b.2))
            .then(a.1.cmp(&b.1))
    });
    let cell = opts.cell_px.max(8);
    let (gw, gh) = (w.div_ceil(cell), h.div_ceil(cell));
    let cap = (2 * opts.max_features).div_ceil(gw * gh).max(1);
    let mut per_cell = vec![0usize; gw * gh];
    // Occupancy grid for the minimum distance: cells of size min_distance.
    let md = opts.min_distance_px.max(0.0);
    let occ_cell = md.max(1.0);
    let (ow, oh) = (
        (w as f64 / occ_cell).ceil() as usize + 1,
        (h as f64 / occ_cell).ceil() as usize + 1,
    );
    let mut occ: Vec<Vec<(f32, f32)>> = vec![Vec::new(); ow * oh];
    let mut out = Vec::with_capacity(opts.max_features);
    for (v, x, y) in cands {
        let c = (y / cell) * gw + x / cell;
        if per_cell[c] >= cap {
            continue;
        }
        let (px, py) = (x as f32 + 0.5, y as f32 + 0.5);
        let (ox, oy) = (
            (px as f64 / occ_cell) as isize,
            (py as f64 / occ_cell) as isize,
        );
        let mut free = true;
        if md > 0.0 {
            'o: for dy in -1..=1 {
                for dx in -1..=1 {
                    let (cx, cy) = (ox + dx, oy + dy);
                    if cx < 0 || cy < 0 || cx >= ow as isize || cy >= oh as isize {
                        continue;
                    }
                    for &(qx, qy) in &occ[cy as usize * ow + cx as usize] {
                        let d2 = ((qx - px) as f64).powi(2) + ((qy - py) as f64).powi(2);
                        if d2 < md * md {
                            free = false;
                            break 'o;
                        }
                    }
                }
            }
        }
        if !free {
            continue;
        }
        occ[oy as usize * ow + ox as usize].push((px, py));
        per_cell[c] += 1;
        out.push(Corner {
            x: px,
            y: py,
            response: v,
        });
        if out.len() >= opts.max_features {
            break;
        }
    }
    out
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
}
