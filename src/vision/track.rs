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
//! A track fails (`None`) when the displacement on a level moves further than the
//! window's diagonal from where that level started (divergence), when `λ_min(G) / (2r+1)²` is below `min_eigen` on any level
//! (a window without texture in two directions: values in `[0, 1]` per px², so
//! 1e-6 means a gradient of about 0.25 grey levels of 255 per pixel), when a position
//! leaves the image, or when the result is not finite.
//!
//! [`track_fb`] tracks forward, then back from the result with the original point as
//! the guess, and keeps a track only when it comes back within `fb_max_px` (pixels of
//! the base level) of where it started.

use super::image::Gray;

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

/// Tracks one point on one level: returns the refined displacement `g + ν`.
/// (`patch`, `grads`, `win`: scratch buffers reused across points.)
#[allow(clippy::too_many_arguments)]
fn track_level(
    i0: &Gray,
    i1: &Gray,
    p: (f32, f32),
    g: (f32, f32),
    opts: &LkOptions,
    patch: &mut Vec<f32>,
    grads: &mut Vec<(f32, f32)>,
    win: &mut Vec<f32>,
) -> Option<(f32, f32)> {
    let r = opts.window_radius as isize;
    let n = (2 * r + 1) as usize;
    // Template values and gradients at p + x, x on the integer window.
    let m = n + 2;
    i0.sample_window(p.0, p.1, r as usize + 1, patch);
    grads.clear();
    let (mut a, mut b, mut c) = (0f32, 0f32, 0f32);
    for y in 1..=n {
        for x in 1..=n {
            let gx = 0.5 * (patch[y * m + x + 1] - patch[y * m + x - 1]);
            let gy = 0.5 * (patch[(y + 1) * m + x] - patch[(y - 1) * m + x]);
            a += gx * gx;
            b += gx * gy;
            c += gy * gy;
            grads.push((gx, gy));
        }
    }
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
    let mut d = g;
    for _ in 0..opts.max_iterations {
        let (qx, qy) = (p.0 + d.0, p.1 + d.1);
        if !(qx >= 0.0 && qy >= 0.0 && qx <= w1 && qy <= h1) {
            return None;
        }
        let (mut bx, mut by) = (0f32, 0f32);
        i1.sample_window(qx, qy, r as usize, win);
        let mut k = 0;
        for y in 0..n {
            for x in 0..n {
                let e = patch[(y + 1) * m + x + 1] - win[k];
                bx += e * grads[k].0;
                by += e * grads[k].1;
                k += 1;
            }
        }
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
        .map_init(
            || (Vec::new(), Vec::new(), Vec::new()),
            |(patch, grads, win), (&p, &q)| {
                if base >= pyr0.len() || base >= pyr1.len() {
                    return None;
                }
                let nl = top - base;
                let s_top = (1u32 << (nl - 1)) as f32;
                let mut g = ((q.0 - p.0) / s_top, (q.1 - p.1) / s_top);
                for l in (base..top).rev() {
                    let s = (1u32 << (l - base)) as f32;
                    let pl = (p.0 / s, p.1 / s);
                    let d = track_level(&pyr0[l], &pyr1[l], pl, g, opts, patch, grads, win)?;
                    g = if l > base { (2.0 * d.0, 2.0 * d.1) } else { d };
                }
                Some((p.0 + g.0, p.1 + g.1))
            },
        )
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
}
