//! Binary patch descriptors (steered BRIEF, ORB-like) and their matching with a ratio
//! test and a cross-check.
//!
//! # Descriptor
//!
//! On the image smoothed by a Gaussian of σ = 2 px ([`smooth_for_descriptors`]), a
//! corner at `c` gets an orientation `θ = atan2(m₀₁, m₁₀)` from the intensity centroid
//! of the disc of radius 15 px around it (`m_pq = Σ xᵖ yᵠ I(c + (x, y))`; Rosin 1999,
//! as in ORB). Its descriptor is 256 bits: bit `k` is `I(c + R(θ) a_k) < I(c + R(θ)
//! b_k)` for a fixed pattern of point pairs `(a_k, b_k)` drawn once from an isotropic
//! Gaussian of σ = 6 px clipped to a disc of radius 13 px (a seeded ChaCha8 generator,
//! so the pattern is the same on every machine), sampled bilinearly. With `steer =
//! false` the pattern is not rotated (θ = 0): more distinctive when the two frames
//! differ by little rotation, as consecutive nadir survey frames do.
//! The descriptor is invariant to in-plane rotation (when steered) and to affine
//! changes of brightness; it is not scale invariant (consecutive frames at the same
//! height have the same scale).
//!
//! # Matching
//!
//! [`match_descriptors`] compares every descriptor of frame 0 with every one of frame
//! 1 (Hamming distance), optionally only those within a radius of a predicted position.
//! A pair `(i, j)` is kept when `j` is `i`'s nearest neighbour and `i` is `j`'s
//! (cross-check), the distance is at most `max_distance`, and it is below `ratio`
//! times the distance to `i`'s second-nearest neighbour (Lowe's ratio test).

use super::detect::Corner;
use super::image::Gray;
use nalgebra::{Matrix3, Vector3};
use rand::SeedableRng;
use std::sync::OnceLock;

/// A 256-bit binary descriptor.
pub type Descriptor = [u64; 4];

/// Radius (px) of the orientation disc.
const ORIENT_RADIUS: i32 = 15;

fn pattern() -> &'static [([f32; 2], [f32; 2]); 256] {
    static P: OnceLock<[([f32; 2], [f32; 2]); 256]> = OnceLock::new();
    P.get_or_init(|| {
        use rand_distr::{Distribution, Normal};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0x0b71_ef5e_ed00_0256);
        let n = Normal::new(0.0f32, 6.0).expect("valid");
        let mut draw = || loop {
            let p = [n.sample(&mut rng), n.sample(&mut rng)];
            if p[0] * p[0] + p[1] * p[1] <= 13.0 * 13.0 {
                return p;
            }
        };
        let mut out = [([0f32; 2], [0f32; 2]); 256];
        for o in out.iter_mut() {
            *o = (draw(), draw());
        }
        out
    })
}

/// The image smoothed for descriptors: a 9-tap Gaussian of σ = 2 px, separable.
pub fn smooth_for_descriptors(img: &Gray) -> Gray {
    let s = 2.0f32;
    let k: Vec<f32> = (-4..=4)
        .map(|i| (-(i * i) as f32 / (2.0 * s * s)).exp())
        .collect();
    let sum: f32 = k.iter().sum();
    let k: Vec<f32> = k.iter().map(|v| v / sum).collect();
    img.convolve_separable(&k)
}

/// Intensity-centroid orientation (radians) of a corner on the smoothed image.
pub fn orientation(img: &Gray, c: &Corner) -> f32 {
    let (cx, cy) = ((c.x - 0.5).round() as isize, (c.y - 0.5).round() as isize);
    let (mut m10, mut m01) = (0f32, 0f32);
    let r = ORIENT_RADIUS;
    for dy in -r..=r {
        let half = ((r * r - dy * dy) as f32).sqrt() as i32;
        for dx in -half..=half {
            let v = img.at(cx + dx as isize, cy + dy as isize);
            m10 += dx as f32 * v;
            m01 += dy as f32 * v;
        }
    }
    m01.atan2(m10)
}

/// The descriptor of a corner on the smoothed image (see the module docs).
pub fn describe(img: &Gray, c: &Corner, steer: bool) -> Descriptor {
    let (s, co) = if steer {
        orientation(img, c).sin_cos()
    } else {
        (0.0, 1.0)
    };
    let rot = |p: &[f32; 2]| (co * p[0] - s * p[1] + c.x, s * p[0] + co * p[1] + c.y);
    let mut d = [0u64; 4];
    for (k, (a, b)) in pattern().iter().enumerate() {
        let (ax, ay) = rot(a);
        let (bx, by) = rot(b);
        if img.sample(ax, ay) < img.sample(bx, by) {
            d[k / 64] |= 1 << (k % 64);
        }
    }
    d
}

/// Descriptors of all corners (see [`describe`]).
pub fn describe_all(smoothed: &Gray, corners: &[Corner], steer: bool) -> Vec<Descriptor> {
    corners
        .iter()
        .map(|c| describe(smoothed, c, steer))
        .collect()
}

/// Hamming distance of two descriptors.
#[inline]
pub fn hamming(a: &Descriptor, b: &Descriptor) -> u32 {
    (a[0] ^ b[0]).count_ones()
        + (a[1] ^ b[1]).count_ones()
        + (a[2] ^ b[2]).count_ones()
        + (a[3] ^ b[3]).count_ones()
}

/// Options of [`match_descriptors`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MatchOptions {
    /// Lowe's ratio, in (0, 1]. Default 0.8.
    pub ratio: f64,
    /// Largest Hamming distance accepted, in [0, 256]. Default 80.
    pub max_distance: u32,
    /// Keep only mutual nearest neighbours. Default true.
    pub cross_check: bool,
}

impl Default for MatchOptions {
    fn default() -> Self {
        MatchOptions {
            ratio: 0.8,
            max_distance: 80,
            cross_check: true,
        }
    }
}

/// A search region: frame-1 candidates of corner `i` must lie within `radius_px` of
/// `g · (x_i, y_i, 1)` (a pixel homography of the corners' level).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SearchPrior {
    pub g: Matrix3<f64>,
    pub radius_px: f64,
}

/// Matches descriptors of two frames (see the module docs); returns index pairs
/// `(i in frame 0, j in frame 1)` in increasing `i`.
pub fn match_descriptors(
    c0: &[Corner],
    d0: &[Descriptor],
    c1: &[Corner],
    d1: &[Descriptor],
    prior: Option<&SearchPrior>,
    opts: &MatchOptions,
) -> Vec<(usize, usize)> {
    let n1 = d1.len();
    let predicted: Vec<Option<(f64, f64)>> = c0
        .iter()
        .map(|c| {
            prior.and_then(|p| {
                let q = p.g * Vector3::new(c.x as f64, c.y as f64, 1.0);
                (q.z.abs() > 1e-12).then(|| (q.x / q.z, q.y / q.z))
            })
        })
        .collect();
    let allowed = |i: usize, j: usize| -> bool {
        match (prior, predicted[i]) {
            (Some(p), Some((x, y))) => {
                let dx = c1[j].x as f64 - x;
                let dy = c1[j].y as f64 - y;
                dx * dx + dy * dy <= p.radius_px * p.radius_px
            }
            (Some(_), None) => false,
            _ => true,
        }
    };
    // Forward: best and second best of each i; backward: best i of each j.
    let mut best1: Vec<(u32, usize)> = vec![(u32::MAX, usize::MAX); n1];
    let mut fwd: Vec<(u32, u32, usize)> = Vec::with_capacity(d0.len());
    for (i, a) in d0.iter().enumerate() {
        let (mut b1, mut b2, mut bj) = (u32::MAX, u32::MAX, usize::MAX);
        for (j, b) in d1.iter().enumerate() {
            if !allowed(i, j) {
                continue;
            }
            let d = hamming(a, b);
            if d < b1 {
                b2 = b1;
                b1 = d;
                bj = j;
            } else if d < b2 {
                b2 = d;
            }
            if d < best1[j].0 {
                best1[j] = (d, i);
            }
        }
        fwd.push((b1, b2, bj));
    }
    let mut out = Vec::new();
    for (i, &(b1, b2, j)) in fwd.iter().enumerate() {
        if j == usize::MAX || b1 > opts.max_distance {
            continue;
        }
        if b2 != u32::MAX && (b1 as f64) >= opts.ratio * b2 as f64 {
            continue;
        }
        if opts.cross_check && best1[j].1 != i {
            continue;
        }
        out.push((i, j));
    }
    out
}

/// The dominant image translation between two frames, by voting: each corner of
/// frame 0 votes for the displacements `c1[j] − c0[i]` to its `k` nearest descriptors
/// (Hamming distance ≤ `max_distance`) in bins of `bin_px`; the centre of mass of the
/// votes in the 3 × 3 bins around the fullest bin is returned, with the number of
/// votes there. Correct matches agree on the displacement when the motion between the
/// frames is mostly a translation (consecutive nadir survey frames); wrong ones spread
/// over the whole image. `None` when there are no votes.
pub fn vote_translation(
    c0: &[Corner],
    d0: &[Descriptor],
    c1: &[Corner],
    d1: &[Descriptor],
    k: usize,
    bin_px: f64,
    max_distance: u32,
) -> Option<((f64, f64), usize)> {
    use std::collections::HashMap;
    let mut votes: HashMap<(i64, i64), (usize, f64, f64)> = HashMap::new();
    let mut near: Vec<(u32, usize)> = Vec::with_capacity(k + 1);
    for (i, a) in d0.iter().enumerate() {
        near.clear();
        for (j, b) in d1.iter().enumerate() {
            let d = hamming(a, b);
            if d > max_distance {
                continue;
            }
            if near.len() < k || d < near[near.len() - 1].0 {
                let pos = near.partition_point(|x| x.0 <= d);
                near.insert(pos, (d, j));
                near.truncate(k);
            }
        }
        for &(_, j) in &near {
            let dx = (c1[j].x - c0[i].x) as f64;
            let dy = (c1[j].y - c0[i].y) as f64;
            let key = ((dx / bin_px).floor() as i64, (dy / bin_px).floor() as i64);
            let e = votes.entry(key).or_insert((0, 0.0, 0.0));
            e.0 += 1;
            e.1 += dx;
            e.2 += dy;
        }
    }
    let mut best: Option<((i64, i64), usize)> = None;
    for &key in votes.keys() {
        let mut n = 0;
        for dy in -1..=1 {
            for dx in -1..=1 {
                n += votes.get(&(key.0 + dx, key.1 + dy)).map_or(0, |v| v.0);
            }
        }
        if best.is_none_or(|b| n > b.1 || (n == b.1 && key < b.0)) {
            best = Some((key, n));
        }
    }
    let (key, n) = best?;
    let (mut sx, mut sy) = (0.0, 0.0);
    for dy in -1..=1 {
        for dx in -1..=1 {
            if let Some(v) = votes.get(&(key.0 + dx, key.1 + dy)) {
                sx += v.1;
                sy += v.2;
            }
        }
    }
    Some(((sx / n as f64, sy / n as f64), n))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pattern_is_fixed_and_inside_the_disc() {
        let p = pattern();
        for (a, b) in p.iter() {
            assert!(a[0].hypot(a[1]) <= 13.0 && b[0].hypot(b[1]) <= 13.0);
        }
        // Same pattern every call (seeded).
        assert_eq!(p[0], pattern()[0]);
        assert_eq!(hamming(&[0, 0, 0, 0], &[u64::MAX, 1, 0, 0]), 65);
    }
}
