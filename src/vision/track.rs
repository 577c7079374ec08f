//! Pyramidal Lucas–Kanade tracking with a forward–backward check.
//!
//! # What is computed
//!
//! For a point `p` of frame 0 and a guess `q` of its position in frame 1 (both in
//! pixels of the pyramid's base level `b`), the iterative Lucas–Kanade scheme of
//! Bouguet (*Pyramidal implementation of the Lucas–Kanade feature tracker*, 2000)
//! minimises `Σ_w (I(p + x) − J(p + g + ν + x))²` over a `(2r+1)²` window, from the
//! coarsest level `b + L − 1` down to `b`: on each level the displacement `ν` is
//! updated by `ν ← ν + G⁻¹ Σ_w (I − J) ∇I`, with `G = Σ_w ∇I ∇Iᵀ` (gradients by central
//! differences of the frame-0 window, per pixel), until the update is shorter than
//! `epsilon_px` or after `max_iterations`; the next finer level starts from `2 (g + ν)`.
//! Images are sampled bilinearly (continuous coordinates, pixel centres at `i + ½`).
//!
//! A track fails (`None`) when the point lies outside the level's image, when the
//! displacement on a level moves further than the window's diagonal from where that
//! level started (divergence), when `λ_min(G) / (2r+1)²` is below `min_eigen` on any
//! level (a window without texture in two directions: values in `[0, 1]` per px², so
//! 1e-6 means a gradient of about 0.25 grey levels of 255 per pixel), when a position
//! leaves the image, or when the result is not finite.
//!
//! # How it is computed
//!
//! Per point and level, once: the **template** — the bilinear `(2r+3)²` frame-0 patch
//! around `p` (one set of weights, the fractional part being the same for the whole
//! patch), its inner `(2r+1)²` values `I`, their central differences
//! `∇I = ((I(x+1) − I(x−1))/2, (I(y+1) − I(y−1))/2)` (intensity per px) and
//! `G = [Σ Iₓ², Σ IₓI_y; Σ IₓI_y, Σ I_y²]`. Per iteration only the frame-1 window `J`
//! is sampled (again one set of bilinear weights) and `b = Σ (I − J) ∇I` formed; the
//! template's gradient and `G⁻¹` stay fixed for the level (Bouguet's scheme: the
//! gradient is the template's, not the moving window's). Rows are padded with zeros
//! to whole 8-float vectors and every sum is kept per column (elementwise along a
//! row, summed down the rows) and the columns then added in order, so the loops
//! vectorise; the kernels run compiled for AVX2 where the CPU has it
//! ([`crate::simd`]) with the same arithmetic, and both builds give the same bits. A
//! window that reaches past the border reads a border-replicated copy of its pixels
//! ([`Gray::block`]). Nothing is allocated per point once a thread's scratch buffers
//! have grown. On the 640 × 480 benchmark pair a level converges in 2.4 iterations on
//! average (18 000 level tracks for 3000 corners, forward and back).
//!
//! [`track_fb`] tracks forward, then back from the result with the original point as
//! the guess, and keeps a track only when it comes back within `fb_max_px` (pixels of
//! the base level) of where it started.

use super::image::{bilinear_at, Gray};

/// Options of the tracker.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LkOptions {
    /// Half-size of the window (px), ≥ 1. Default 10 (21 × 21, OpenCV's default).
    pub window_radius: usize,
    /// Pyramid levels used, ≥ 1. Default 3.
    pub levels: usize,
    /// Most iterations per level, ≥ 1. Default 30.
    pub max_iterations: usize,
    /// Stop when the update is shorter than this (px), > 0. Default 0.01.
    pub epsilon_px: f32,
    /// Smallest `λ_min(G)` per window pixel accepted (intensity² / px², intensities in
    /// `[0, 1]`), ≥ 0. Default 1e-6.
    pub min_eigen: f32,
    /// Forward–backward tolerance (px of the base level), > 0. Default 0.5
    /// (VINS-Fusion).
    pub fb_max_px: f32,
}

impl Default for LkOptions {
    fn default() -> Self {
        LkOptions {
            window_radius: 10,
            levels: 3,
            max_iterations: 30,
            epsilon_px: 0.01,
            min_eigen: 1e-6,
            fb_max_px: 0.5,
        }
    }
}

/// Template rows are padded with zeros to a multiple of this many pixels (whole
/// 8-wide vectors). The window sums are kept per column (`Σ` over the rows,
/// elementwise along a row, which the compiler vectorises 4 or 8 `f32` wide with the
/// same arithmetic, bit for bit) and the columns then added in order.
const LANES: usize = 8;

/// Scratch buffers of one tracking thread, reused across points and levels.
#[derive(Debug, Default)]
struct Scratch {
    /// The bilinear frame-0 patch around the point: `n + 2` rows of `stride + 2`.
    patch: Vec<f32>,
    /// The template: values and x, y gradients, `n` rows of `stride` (pad lanes zero).
    t: Vec<f32>,
    gx: Vec<f32>,
    gy: Vec<f32>,
    /// Per-column accumulators (`stride` each).
    col: [Vec<f32>; 3],
    /// Border-replicated pixels when a window overlaps the image border.
    raw: Vec<f32>,
}

/// The template of `p` on `i0` into `s` (see [`template_rows`]), and the structure
/// tensor `G = [a b; b c]` summed over the window.
fn template(i0: &Gray, p: (f32, f32), r: usize, stride: usize, s: &mut Scratch) -> [f32; 3] {
    let n = 2 * r + 1;
    // The patch: n + 2 rows of stride + 2 samples from p − (r + 1, r + 1) (whole
    // vectors per row; the template columns past n are cleared).
    let off = (r + 1) as f32;
    i0.sample_block(
        p.0 - off,
        p.1 - off,
        stride + 2,
        n + 2,
        &mut s.patch,
        &mut s.raw,
    );
    // (Every value is written below: no clearing.)
    for v in [&mut s.t, &mut s.gx, &mut s.gy] {
        v.resize(n * stride, 0.0);
    }
    for v in s.col.iter_mut() {
        v.resize(stride, 0.0);
    }
    let [ca, cb, cc] = &mut s.col;
    template_rows(
        &s.patch, n, stride, &mut s.t, &mut s.gx, &mut s.gy, ca, cb, cc,
    )
}

crate::simd::avx2_dispatch! {
    /// The template from the patch (`n + 2` rows of `stride + 2`): `t` its inner `n × n`
    /// values, `gx`, `gy` their central differences `(P(x+1) − P(x−1))/2` (rows of
    /// `stride`, pad lanes zero), and `G = Σ [gx², gx gy, gy²]` (`ca`, `cb`, `cc`:
    /// column accumulators of `stride`).
    fn template_rows(
        patch: &[f32],
        n: usize,
        stride: usize,
        t: &mut [f32],
        gx: &mut [f32],
        gy: &mut [f32],
        ca: &mut [f32],
        cb: &mut [f32],
        cc: &mut [f32],
    ) -> [f32; 3] {
        let m = stride + 2;
        let (ca, cb, cc) = (&mut ca[..stride], &mut cb[..stride], &mut cc[..stride]);
        for c in [&mut *ca, &mut *cb, &mut *cc] {
            c.fill(0.0);
        }
        for j in 0..n {
            let up = &patch[j * m..(j + 1) * m];
            let mid = &patch[(j + 1) * m..(j + 2) * m];
            let down = &patch[(j + 2) * m..(j + 3) * m];
            let o = j * stride;
            let (t, gx, gy) = (
                &mut t[o..o + stride],
                &mut gx[o..o + stride],
                &mut gy[o..o + stride],
            );
            for i in 0..stride {
                t[i] = mid[i + 1];
                let x = 0.5 * (mid[i + 2] - mid[i]);
                let y = 0.5 * (down[i + 1] - up[i + 1]);
                gx[i] = x;
                gy[i] = y;
                ca[i] += x * x;
                cb[i] += x * y;
                cc[i] += y * y;
            }
            for v in [t, gx, gy] {
                v[n..].fill(0.0);
            }
        }
        let sum = |v: &[f32]| v[..n].iter().sum::<f32>();
        [sum(ca), sum(cb), sum(cc)]
    }
}

crate::simd::avx2_dispatch! {
    /// `Σ_w (T − J) ∇T` of one iteration: `J` the bilinear window whose top-left pixel
    /// is `src[0]` (rows `row` apart; `n + 1` rows of `stride + 1` pixels are read),
    /// with weights `w = [w00, w10, w01, w11]`; `t`, `gx`, `gy`: the template. Pad lanes
    /// have zero gradients and add nothing (the pixels are finite). `cx`, `cy`: column
    /// accumulators of `stride`.
    fn mismatch(
        src: &[f32],
        row: usize,
        w: [f32; 4],
        n: usize,
        stride: usize,
        t: &[f32],
        gx: &[f32],
        gy: &[f32],
        cx: &mut [f32],
        cy: &mut [f32],
    ) -> (f32, f32) {
        let (cx, cy) = (&mut cx[..stride], &mut cy[..stride]);
        cx.fill(0.0);
        cy.fill(0.0);
        for j in 0..n {
            let r0 = &src[j * row..j * row + stride + 1];
            let r1 = &src[(j + 1) * row..(j + 1) * row + stride + 1];
            let o = j * stride;
            let (t, gx, gy) = (&t[o..o + stride], &gx[o..o + stride], &gy[o..o + stride]);
            for i in 0..stride {
                let v = w[0] * r0[i] + w[1] * r0[i + 1] + w[2] * r1[i] + w[3] * r1[i + 1];
                let e = t[i] - v;
                cx[i] += e * gx[i];
                cy[i] += e * gy[i];
            }
        }
        (cx.iter().sum(), cy.iter().sum())
    }
}

/// Tracks one point on one level: returns the refined displacement `g + ν`, `None`
/// when the track fails (see the module docs).
fn track_level(
    i0: &Gray,
    i1: &Gray,
    p: (f32, f32),
    g: (f32, f32),
    opts: &LkOptions,
    s: &mut Scratch,
) -> Option<(f32, f32)> {
    let (w0, h0) = (i0.width as f32, i0.height as f32);
    if !(p.0 >= 0.0 && p.1 >= 0.0 && p.0 <= w0 && p.1 <= h0) {
        return None;
    }
    let r = opts.window_radius;
    let n = 2 * r + 1;
    let stride = n.div_ceil(LANES) * LANES;
    let [a, b, c] = template(i0, p, r, stride, s);
    let npx = (n * n) as f32;
    let lmin = 0.5 * (a + c) - (0.25 * (a - c) * (a - c) + b * b).sqrt();
    if !(lmin / npx >= opts.min_eigen) || !(lmin > 0.0) {
        return None;
    }
    let det = a * c - b * b;
    if !(det > 0.0) {
        return None;
    }
    let (w1, h1) = (i1.width as f32, i1.height as f32);
    let ri = r as isize;
    let mut d = g;
    for _ in 0..opts.max_iterations {
        let (qx, qy) = (p.0 + d.0, p.1 + d.1);
        if !(qx >= 0.0 && qy >= 0.0 && qx <= w1 && qy <= h1) {
            return None;
        }
        // Window pixel (i, j) is at q + (i − r, j − r); its bilinear neighbours start
        // at pixel (x0 + i − r, y0 + j − r).
        let (x0, y0, wts) = bilinear_at(qx, qy);
        let (src, row) = i1.block(x0 - ri, y0 - ri, stride + 1, n + 1, &mut s.raw);
        let [cx, cy, _] = &mut s.col;
        let (bx, by) = mismatch(src, row, wts, n, stride, &s.t, &s.gx, &s.gy, cx, cy);
        let ux = (c * bx - b * by) / det;
        let uy = (a * by - b * bx) / det;
        d = (d.0 + ux, d.1 + uy);
        if !(d.0.is_finite() && d.1.is_finite()) {
            return None;
        }
        // Moved further than the window from the level's start: diverged.
        let (ex, ey) = (d.0 - g.0, d.1 - g.1);
        if ex * ex + ey * ey > (2 * n * n) as f32 {
            return None;
        }
        if ux * ux + uy * uy < opts.epsilon_px * opts.epsilon_px {
            break;
        }
    }
    let (qx, qy) = (p.0 + d.0, p.1 + d.1);
    (qx >= 0.0 && qy >= 0.0 && qx <= w1 && qy <= h1).then_some(d)
}

/// One point through the levels `base .. top` (coarsest first): its position in frame
/// 1 (base-level px).
#[allow(clippy::too_many_arguments)]
fn track_point(
    pyr0: &[Gray],
    pyr1: &[Gray],
    base: usize,
    top: usize,
    p: (f32, f32),
    q: (f32, f32),
    opts: &LkOptions,
    s: &mut Scratch,
) -> Option<(f32, f32)> {
    if base >= top || top > pyr0.len() || top > pyr1.len() {
        return None;
    }
    let nl = top - base;
    let s_top = (1u32 << (nl - 1)) as f32;
    let mut g = ((q.0 - p.0) / s_top, (q.1 - p.1) / s_top);
    for l in (base..top).rev() {
        let sc = (1u32 << (l - base)) as f32;
        let pl = (p.0 / sc, p.1 / sc);
        let d = track_level(&pyr0[l], &pyr1[l], pl, g, opts, s)?;
        g = if l > base { (2.0 * d.0, 2.0 * d.1) } else { d };
    }
    Some((p.0 + g.0, p.1 + g.1))
}

/// Tracks points from frame 0 to frame 1 (see the module docs). `pyr0`, `pyr1`: the
/// two pyramids (level 0 = full resolution); `base`: the level the coordinates of
/// `points` and `guesses` are in; levels `base .. base + opts.levels` are used (fewer
/// when the pyramids are shorter). Returns each point's position in frame 1 (base
/// level), `None` where the track failed.
pub fn track(
    pyr0: &[Gray],
    pyr1: &[Gray],
    base: usize,
    points: &[(f32, f32)],
    guesses: &[(f32, f32)],
    opts: &LkOptions,
) -> Vec<Option<(f32, f32)>> {
    let top = (base + opts.levels.max(1))
        .min(pyr0.len())
        .min(pyr1.len())
        .max(base + 1);
    use rayon::prelude::*;
    points
        .par_iter()
        .zip(guesses.par_iter())
        .map_init(Scratch::default, |s, (&p, &q)| {
            track_point(pyr0, pyr1, base, top, p, q, opts, s)
        })
        .collect()
}

/// [`track`] forward, then backward, keeping tracks that return within
/// `opts.fb_max_px` of their start.
pub fn track_fb(
    pyr0: &[Gray],
    pyr1: &[Gray],
    base: usize,
    points: &[(f32, f32)],
    guesses: &[(f32, f32)],
    opts: &LkOptions,
) -> Vec<Option<(f32, f32)>> {
    let fwd = track(pyr0, pyr1, base, points, guesses, opts);
    let ok: Vec<usize> = (0..points.len()).filter(|&i| fwd[i].is_some()).collect();
    let q: Vec<(f32, f32)> = ok.iter().map(|&i| fwd[i].expect("filtered")).collect();
    let p: Vec<(f32, f32)> = ok.iter().map(|&i| points[i]).collect();
    let back = track(pyr1, pyr0, base, &q, &p, opts);
    let mut out = vec![None; points.len()];
    let t2 = opts.fb_max_px * opts.fb_max_px;
    for (k, &i) in ok.iter().enumerate() {
        if let Some(b) = back[k] {
            let (dx, dy) = (b.0 - points[i].0, b.1 - points[i].1);
            if dx * dx + dy * dy <= t2 {
                out[i] = fwd[i];
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::vision::image::Pyramid;

    /// A smooth random texture: sum of a few sinusoids.
    fn texture(w: usize, h: usize, sx: f32, sy: f32) -> Gray {
        let mut g = Gray::filled(w, h, 0.0);
        for y in 0..h {
            for x in 0..w {
                let (u, v) = (x as f32 + 0.5 - sx, y as f32 + 0.5 - sy);
                g.data[y * w + x] = 0.5
                    + 0.15 * (0.11 * u + 0.05 * v).sin()
                    + 0.1 * (0.07 * u - 0.13 * v).cos()
                    + 0.1 * (0.031 * u * 1.3 + 0.17 * v).sin();
            }
        }
        g
    }

    #[test]
    fn recovers_a_shift_with_a_zero_guess() {
        let (sx, sy) = (7.3, -4.6);
        let p0 = Pyramid::new(texture(200, 160, 0.0, 0.0), 3);
        let p1 = Pyramid::new(texture(200, 160, sx, sy), 3);
        let pts = vec![(60.0, 60.0), (100.0, 80.0), (140.0, 100.0)];
        let out = track_fb(&p0.levels, &p1.levels, 0, &pts, &pts, &LkOptions::default());
        for (p, q) in pts.iter().zip(&out) {
            let q = q.expect("tracked");
            assert!(
                (q.0 - p.0 - sx).abs() < 0.05 && (q.1 - p.1 - sy).abs() < 0.05,
                "{q:?}"
            );
        }
        // A flat frame: no texture, no track.
        let flat = Pyramid::new(Gray::filled(200, 160, 0.5), 3);
        let out = track(
            &flat.levels,
            &p1.levels,
            0,
            &pts,
            &pts,
            &LkOptions::default(),
        );
        assert!(out.iter().all(|o| o.is_none()));
    }

    #[test]
    fn lane_builds_and_border_path_agree() {
        let p0 = Pyramid::new(texture(200, 160, 0.0, 0.0), 3);
        let p1 = Pyramid::new(texture(200, 160, 1.7, -2.2), 3);
        let opts = LkOptions::default();
        // The AVX2 build (where the CPU has it) gives the plain build's bits, windows
        // over the border included.
        let pts: Vec<(f32, f32)> = (0..60)
            .map(|k| (1.0 + 3.3 * k as f32, 0.5 + 2.6 * k as f32))
            .collect();
        // (One thread: `simd::plain` holds for the calling thread only.)
        let run = || -> Vec<Option<(u32, u32)>> {
            let mut s = Scratch::default();
            pts.iter()
                .map(|&p| {
                    track_point(&p0.levels, &p1.levels, 0, 3, p, p, &opts, &mut s)
                        .map(|q| (q.0.to_bits(), q.1.to_bits()))
                })
                .collect()
        };
        let fast = run();
        assert_eq!(fast, crate::simd::plain(run));
        assert!(fast.iter().filter(|q| q.is_some()).count() >= 30);
        // An interior window read in place and through the border-replicated copy.
        let mut s = Scratch::default();
        let (n, stride) = (21, 24);
        template(&p0.levels[0], (80.3, 70.6), 10, stride, &mut s);
        let img = &p1.levels[0];
        let w = [0.2, 0.3, 0.1, 0.4];
        let (mut cx, mut cy) = (vec![0.0; stride], vec![0.0; stride]);
        let mut run = |src: &[f32], row| {
            mismatch(src, row, w, n, stride, &s.t, &s.gx, &s.gy, &mut cx, &mut cy)
        };
        let direct = run(&img.data[50 * 200 + 60..], 200);
        let mut raw = Vec::new();
        img.copy_clamped(60, 50, stride + 1, n + 1, &mut raw);
        assert_eq!(direct, run(&raw, stride + 1));
        // Points off the image, or not numbers, fail without panicking.
        for p in [(-3.0, 5.0), (f32::NAN, 2.0), (1e30, 1e30), (500.0, 20.0)] {
            assert!(track_point(&p0.levels, &p1.levels, 0, 3, p, p, &opts, &mut s).is_none());
        }
    }
}
