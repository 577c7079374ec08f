//! The image front end: from two frames to pixel correspondences, the association
//! method chosen per pair and reported.
//!
//! # Pipeline of one frame ([`Frame::new`])
//!
//! 1. A Gaussian pyramid of the luminance ([`super::image`]). The **working level**
//!    `w` is the first level whose longer side is at most
//!    [`FrontendOptions::working_px`] (default 1024 px: a 4000 × 2250 frame is worked
//!    on at 1000 × 562, level 2; a 640 × 480 frame at full resolution).
//! 2. Shi–Tomasi corners on the working level, bucketed on a grid with a minimum
//!    distance ([`super::detect`]; default at most 3000 corners, 6 px apart, 24 px cells).
//! 3. BRIEF descriptors of the corners ([`super::describe`]; unsteered by default).
//!
//! # Association of a pair ([`associate`])
//!
//! - **Tracking** (`lk`): pyramidal Lucas–Kanade from the working level (21 × 21, 3
//!   levels, forward–backward ≤ 0.5 px; [`super::track`]), seeded with the predicted
//!   motion when one is given (the previous pair's homography), else with zero motion.
//!   It is tried when at least [`FrontendOptions::lk_min_fraction`] of a probe of 300
//!   evenly spaced corners survive the forward–backward check; then the rest of at
//!   most [`FrontendOptions::lk_max_points`] evenly spaced corners (default 300: the
//!   probe is all) are tracked, and `lk` is taken when as large a fraction of them
//!   survive and a homography (MSAC, 3 working px) explains at least half of them.
//! - **Descriptors** (`descriptor`), otherwise: nearest neighbours in Hamming distance
//!   with the ratio test (0.8) and cross-check, then the same homography check. This is
//!   the wide-baseline case (survey frames seconds apart), where tracking from a zero
//!   guess fails. The search is gated: every corner votes for the displacements to its
//!   3 nearest descriptors (16 px bins), and candidates must lie within 96 working px
//!   of the winning translation. The check's homography then seeds Lucas–Kanade from
//!   every corner (at most 10 iterations per level), which is kept when it gives more
//!   inliers than the matches: denser correspondences where the plane holds.
//!
//! Either way the surviving correspondences are then **refined at full resolution**:
//! Lucas–Kanade from the working level down to level 0, seeded with the working-level
//! match, forward–backward ≤ 1 px; a point that moves more than 1.5 working pixels
//! in the refinement is dropped. Correspondences are returned in full-resolution
//! pixels of the observed (distorted) images.
//!
//! # Failures
//!
//! A pair fails with a [`PairStatus`], never a panic: too few corners in a frame
//! (`featureless`: black, saturated or textureless), too few associations
//! (`too_few_matches`), too few of them consistent with one homography
//! (`too_few_inliers`).
//!
//! # Measured
//!
//! On the Brighton survey (4000 × 2250, 7 s apart) every pair goes to `descriptor`;
//! 200–230 gated matches, 24–65 final inliers (on the road and lawn: the tree canopy
//! is not one plane). On a 640 × 480 pair moved by a few pixels, `lk`.

use super::camera::Intrinsics;
use super::describe::{
    describe_all, match_descriptors, smooth_for_descriptors, vote_translation, Descriptor,
    MatchOptions, SearchPrior,
};
use super::detect::{detect, Corner, DetectOptions};
use super::error::VisionError;
use super::homography::{estimate, EstimateOptions, RansacOptions};
use super::image::{working_level, Gray, Pyramid};
use super::track::{track_fb, LkOptions};
use nalgebra::{Matrix3, Vector2, Vector3};

/// Options of the front end (defaults in the module docs).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FrontendOptions {
    /// Longest side (px) of the working level, ≥ 64. Default 1024.
    pub working_px: usize,
    /// Corner detection on the working level.
    pub detect: DetectOptions,
    /// Tracking (on the working level and below).
    pub lk: LkOptions,
    /// Descriptor matching.
    pub matching: MatchOptions,
    /// Steer the descriptors by the corner orientation. Default false: consecutive
    /// frames differ by a few degrees of rotation at most, and the unsteered pattern
    /// is more distinctive (on the Brighton frames it gives more inliers).
    pub steer: bool,
    /// Refine the correspondences at full resolution. Default true.
    pub refine_full_res: bool,
    /// Fewest associations (and homography-check inliers) for a pair, ≥ 8. Default 12.
    pub min_matches: usize,
    /// Fraction of corners that must survive tracking for `lk` to be used, in (0, 1].
    /// Default 0.5.
    pub lk_min_fraction: f64,
    /// Corners tracked first as a probe, ≥ 1; the rest only when at least
    /// `lk_min_fraction` of the probe tracks. Default 300.
    pub lk_probe: usize,
    /// Most corners tracked when `lk` is tried, ≥ 1 (evenly spaced in the detector's
    /// order, which spreads them over the image; at least the probe). Default 300, the
    /// probe itself: a homography needs a dozen, and on the rendered 640 × 480 flight
    /// 300 spread tracks give the same error of T as 1000 (0.71 / 1.10 m median / 95 %
    /// against 0.70 / 1.10 m; the AHRS, not the pixels, limits it), while every track
    /// costs the same (VINS-Mono's tracker keeps 150). Descriptor matching and the
    /// tracking it seeds use all the corners: wide baselines over sparse texture need
    /// them (the Brighton pairs lose inliers below 3000).
    pub lk_max_points: usize,
    /// Threshold (working-level px) of the homography check of the associations, > 0.
    /// Default 3.
    pub check_px: f64,
    /// Bin size (working px) of the translation vote of descriptor matching, > 0.
    /// Default 16.
    pub vote_bin_px: f64,
    /// Radius (working px) of the search gate around the voted translation, > 0.
    /// Default 96 (room for rotation, scale change and parallax).
    pub gate_px: f64,
    /// Seed of the check's sampler. Default 0.
    pub seed: u64,
}

impl Default for FrontendOptions {
    fn default() -> Self {
        FrontendOptions {
            working_px: 1024,
            detect: DetectOptions::default(),
            lk: LkOptions::default(),
            matching: MatchOptions::default(),
            steer: false,
            refine_full_res: true,
            min_matches: 12,
            lk_min_fraction: 0.5,
            lk_probe: 300,
            lk_max_points: 300,
            check_px: 3.0,
            vote_bin_px: 16.0,
            gate_px: 96.0,
            seed: 0,
        }
    }
}

impl FrontendOptions {
    /// Checks the ranges documented on the fields of this struct (the detector's,
    /// tracker's and matcher's own options are clamped where they are used).
    pub fn validate(&self) -> Result<(), VisionError> {
        let counts = [
            ("front-end working size", self.working_px, 64),
            ("front-end minimum matches", self.min_matches, 8),
            ("front-end tracking probe", self.lk_probe, 1),
            ("front-end most tracked corners", self.lk_max_points, 1),
        ];
        for (what, v, min) in counts {
            if v < min {
                return Err(VisionError::param(what, format!("{v}: must be ≥ {min}")));
            }
        }
        if !(self.lk_min_fraction > 0.0 && self.lk_min_fraction <= 1.0) {
            return Err(VisionError::param(
                "front-end tracking fraction",
                format!("{}: must lie in (0, 1]", self.lk_min_fraction),
            ));
        }
        let px = [
            ("front-end check threshold", self.check_px),
            ("front-end vote bin", self.vote_bin_px),
            ("front-end search gate", self.gate_px),
        ];
        for (what, v) in px {
            if !(v.is_finite() && v > 0.0) {
                return Err(VisionError::param(
                    what,
                    format!("{v} px: must be finite and > 0"),
                ));
            }
        }
        Ok(())
    }
}

/// One frame ready for association.
#[derive(Debug, Clone)]
pub struct Frame {
    /// Pyramid, level 0 = full resolution, down to the working level + the tracker's
    /// levels.
    pub pyramid: Pyramid,
    /// The working level.
    pub level: usize,
    /// Corners (working-level pixels).
    pub corners: Vec<Corner>,
    /// Whether descriptors are steered.
    steer: bool,
    /// The corners' descriptors, computed on first use (a tracked pair needs none).
    descriptors: std::sync::OnceLock<Vec<Descriptor>>,
}

impl Frame {
    /// Builds the pyramid and detects (see the module docs); the descriptors are
    /// computed when [`Frame::descriptors`] is first called.
    pub fn new(img: Gray, opts: &FrontendOptions) -> Frame {
        let level = working_level(img.width, img.height, opts.working_px.max(64));
        let pyramid = Pyramid::new(img, level + opts.lk.levels.max(1));
        let level = level.min(pyramid.levels.len() - 1);
        let work = &pyramid.levels[level];
        let corners = detect(work, &opts.detect);
        Frame {
            pyramid,
            level,
            corners,
            steer: opts.steer,
            descriptors: std::sync::OnceLock::new(),
        }
    }

    /// The corners' descriptors (computed once).
    pub fn descriptors(&self) -> &[Descriptor] {
        self.descriptors.get_or_init(|| {
            let smoothed = smooth_for_descriptors(self.working());
            describe_all(&smoothed, &self.corners, self.steer)
        })
    }

    /// Scale of the working level (full-resolution px per working px).
    pub fn scale(&self) -> f64 {
        Pyramid::scale(self.level)
    }

    /// The working-level image.
    pub fn working(&self) -> &Gray {
        &self.pyramid.levels[self.level]
    }

    /// Whether the frame has too few corners to associate with any other
    /// (fewer than `min_matches`, at least 8): [`associate`] fails it as
    /// [`PairStatus::Featureless`].
    pub fn is_featureless(&self, opts: &FrontendOptions) -> bool {
        self.corners.len() < opts.min_matches.max(8)
    }
}

/// How a pair's correspondences were found.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Method {
    /// Pyramidal Lucas–Kanade tracking.
    Lk,
    /// Descriptor matching.
    Descriptor,
}

impl Method {
    /// The name written in outputs: `lk` or `descriptor`.
    pub fn name(&self) -> &'static str {
        match self {
            Method::Lk => "lk",
            Method::Descriptor => "descriptor",
        }
    }
}

/// Why a pair gave no displacement (the `status` column of `vtrn vo`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PairStatus {
    /// Too few corners in one frame (black, saturated or textureless).
    Featureless,
    /// Too few associations.
    TooFewMatches,
    /// Too few homography inliers.
    TooFewInliers,
    /// Degenerate geometry (collinear or repeated points, rank-deficient system).
    Degenerate,
    /// The baseline is too short for the height.
    NearPureRotation,
    /// No decomposition with positive depth.
    NoValidSolution,
    /// The frames contradict the known attitudes ([`super::attitude_check`]).
    AttitudeContradicted,
}

impl PairStatus {
    /// The name written in outputs.
    pub fn name(&self) -> &'static str {
        match self {
            PairStatus::Featureless => "featureless",
            PairStatus::TooFewMatches => "too_few_matches",
            PairStatus::TooFewInliers => "too_few_inliers",
            PairStatus::Degenerate => "degenerate",
            PairStatus::NearPureRotation => "near_pure_rotation",
            PairStatus::NoValidSolution => "no_valid_solution",
            PairStatus::AttitudeContradicted => "attitude_contradicted",
        }
    }

    /// The status of a degenerate-pair [`VisionError`]
    /// ([`VisionError::is_degenerate_pair`]); `None` for other errors.
    pub fn of_error(e: &VisionError) -> Option<PairStatus> {
        use VisionError as V;
        Some(match e {
            V::TooFewPoints { .. } => PairStatus::TooFewMatches,
            V::TooFewInliers { .. } => PairStatus::TooFewInliers,
            V::Collinear { .. } | V::Degenerate { .. } | V::Singular { .. } => {
                PairStatus::Degenerate
            }
            V::NearPureRotation { .. } => PairStatus::NearPureRotation,
            V::NoValidSolution { .. } => PairStatus::NoValidSolution,
            V::AttitudeContradicted { .. } => PairStatus::AttitudeContradicted,
            _ => return None,
        })
    }
}

/// The correspondences of a pair.
#[derive(Debug, Clone, PartialEq)]
pub struct Correspondences {
    /// Frame-0 positions (full-resolution px, observed image).
    pub p0: Vec<Vector2<f64>>,
    /// Frame-1 positions.
    pub p1: Vec<Vector2<f64>>,
    /// How they were found.
    pub method: Method,
    /// Corners in frame 0.
    pub features: usize,
    /// Associations before the homography check.
    pub matches: usize,
    /// The pixel homography of the check, full-resolution px (`p1 ∼ G p0`).
    pub g: Matrix3<f64>,
}

/// A failed association: the status and what was counted up to the failure.
#[derive(Debug, Clone, PartialEq)]
pub struct AssociationFailure {
    pub status: PairStatus,
    pub method: Option<Method>,
    pub features: usize,
    pub matches: usize,
}

/// Homography check of working-level associations: the pixel homography (working px)
/// and the inlier mask, or `None` with too few inliers or a degenerate set.
fn check(
    a: &[Vector2<f64>],
    b: &[Vector2<f64>],
    opts: &FrontendOptions,
) -> Option<(Matrix3<f64>, Vec<bool>)> {
    let k = Intrinsics::new(1.0, 1.0, 0.0, 0.0, std::f64::consts::FRAC_PI_2).ok()?;
    let eo = EstimateOptions {
        refine: false,
        ransac: Some(RansacOptions {
            threshold_px: opts.check_px,
            confidence: 0.999,
            max_iterations: 1000,
            seed: opts.seed,
        }),
        min_inliers: opts.min_matches.max(8),
        ..Default::default()
    };
    let e = estimate(a, b, &k, &eo).ok()?;
    let g = e.pixel_homography(&k);
    Some((g, e.inliers))
}

fn apply(g: &Matrix3<f64>, p: (f32, f32)) -> (f32, f32) {
    let q = g * Vector3::new(p.0 as f64, p.1 as f64, 1.0);
    ((q.x / q.z) as f32, (q.y / q.z) as f32)
}

/// `S = diag(s, s, 1)` and `S⁻¹`: full-resolution px from working px and back.
fn scaling(s: f64) -> (Matrix3<f64>, Matrix3<f64>) {
    let sm = Matrix3::new(s, 0.0, 0.0, 0.0, s, 0.0, 0.0, 0.0, 1.0);
    let si = Matrix3::new(1.0 / s, 0.0, 0.0, 0.0, 1.0 / s, 0.0, 0.0, 0.0, 1.0);
    (sm, si)
}

/// The working-level homography of a full-resolution one (`S⁻¹ G S`, `S = diag(s, s, 1)`).
fn to_working(g: &Matrix3<f64>, s: f64) -> Matrix3<f64> {
    let (sm, si) = scaling(s);
    si * g * sm
}

/// The full-resolution homography of a working-level one (`S G S⁻¹`).
fn to_full_res(g: &Matrix3<f64>, s: f64) -> Matrix3<f64> {
    let (sm, si) = scaling(s);
    sm * g * si
}

/// Corresponding points of frames 0 and 1, index by index.
type PointPairs = (Vec<Vector2<f64>>, Vec<Vector2<f64>>);

/// A frame pair's associations on the working level, as the method that found them
/// left them.
struct Association {
    method: Method,
    /// Associations before the homography check.
    matches: usize,
    /// The check's pixel homography (working px).
    g: Matrix3<f64>,
    /// The check's inliers among `a ↔ b`.
    mask: Vec<bool>,
    a: Vec<Vector2<f64>>,
    b: Vec<Vector2<f64>>,
}

/// Tracking between the working levels of a pair from frame 0's corners.
struct Tracker<'a> {
    f0: &'a Frame,
    f1: &'a Frame,
    /// Frame 0's corners (working px).
    pts: Vec<(f32, f32)>,
}

impl Tracker<'_> {
    /// [`track_fb`] of `src` from `guess` between the working levels.
    fn track(
        &self,
        src: &[(f32, f32)],
        guess: &[(f32, f32)],
        lk: &LkOptions,
    ) -> Vec<Option<(f32, f32)>> {
        track_fb(
            &self.f0.pyramid.levels,
            &self.f1.pyramid.levels,
            self.f0.level,
            src,
            guess,
            lk,
        )
    }

    /// The corners `wanted` (ascending indices) tracked from their guesses, except
    /// those already tracked (`known`: index → result, kept): the surviving pairs
    /// (working px).
    fn track_all(
        &self,
        guesses: &[(f32, f32)],
        lk: &LkOptions,
        known: &[(usize, Option<(f32, f32)>)],
        wanted: &[usize],
    ) -> PointPairs {
        let pts = &self.pts;
        let mut done = vec![None; pts.len()];
        let mut have = vec![false; pts.len()];
        for &(i, q) in known {
            done[i] = q;
            have[i] = true;
        }
        let rest: Vec<usize> = wanted.iter().copied().filter(|&i| !have[i]).collect();
        let rp: Vec<(f32, f32)> = rest.iter().map(|&i| pts[i]).collect();
        let rg: Vec<(f32, f32)> = rest.iter().map(|&i| guesses[i]).collect();
        let tracked = self.track(&rp, &rg, lk);
        for (k, &i) in rest.iter().enumerate() {
            done[i] = tracked[k];
        }
        let (mut a, mut b) = (Vec::new(), Vec::new());
        for (p, q) in pts.iter().zip(&done) {
            if let Some(q) = q {
                a.push(Vector2::new(p.0 as f64, p.1 as f64));
                b.push(Vector2::new(q.0 as f64, q.1 as f64));
            }
        }
        (a, b)
    }
}

/// Step 1 of [`associate`], tracking from `guesses` (the prediction, or zero motion):
/// the associations, or `None` when too few corners track or too few of the tracks
/// pass the check.
///
/// At most `lk_max_points` evenly spaced corners are tracked, and a probe of them,
/// evenly spaced again, first: when too few of the probe track, the rest is not tried
/// (wide baselines, where tracking fails, cost no tracking time); when enough do, the
/// probe's tracks are kept and the others added.
fn associate_by_tracking(
    tr: &Tracker<'_>,
    guesses: &[(f32, f32)],
    opts: &FrontendOptions,
    need: usize,
) -> Option<Association> {
    let pts = &tr.pts;
    let budget = opts.lk_max_points.max(opts.lk_probe).clamp(1, pts.len());
    let subset: Vec<usize> = (0..budget).map(|k| k * pts.len() / budget).collect();
    let step = (budget / opts.lk_probe.max(1)).max(1);
    let probe: Vec<usize> = subset.iter().step_by(step).copied().collect();
    let pp: Vec<(f32, f32)> = probe.iter().map(|&i| pts[i]).collect();
    let pg: Vec<(f32, f32)> = probe.iter().map(|&i| guesses[i]).collect();
    let probed = tr.track(&pp, &pg, &opts.lk);
    let known: Vec<(usize, Option<(f32, f32)>)> =
        probe.iter().copied().zip(probed.iter().copied()).collect();
    let probe_ok = probed.iter().filter(|q| q.is_some()).count();
    if !(probe_ok as f64 >= opts.lk_min_fraction * probe.len() as f64) {
        return None;
    }
    let (a, b) = tr.track_all(guesses, &opts.lk, &known, &subset);
    if !(a.len() >= need && a.len() as f64 >= opts.lk_min_fraction * budget as f64) {
        return None;
    }
    let (g, mask) = check(&a, &b, opts)?;
    let n_in = mask.iter().filter(|&&m| m).count();
    if 2 * n_in < a.len() {
        return None;
    }
    Some(Association {
        method: Method::Lk,
        matches: a.len(),
        g,
        mask,
        a,
        b,
    })
}

/// Step 2 of [`associate`], descriptors: the dominant translation by voting, matching
/// within a gate around it, the homography check, then tracking seeded by that
/// homography from every corner (denser than the matches alone), kept when it has more
/// inliers. Fails with the status and the number of matches.
fn associate_by_descriptors(
    tr: &Tracker<'_>,
    opts: &FrontendOptions,
    need: usize,
) -> Result<Association, (PairStatus, usize)> {
    let (f0, f1) = (tr.f0, tr.f1);
    let prior = vote_translation(
        &f0.corners,
        f0.descriptors(),
        &f1.corners,
        f1.descriptors(),
        3,
        opts.vote_bin_px,
        opts.matching.max_distance,
    )
    .map(|((tx, ty), _)| SearchPrior {
        g: Matrix3::new(1.0, 0.0, tx, 0.0, 1.0, ty, 0.0, 0.0, 1.0),
        radius_px: opts.gate_px,
    });
    let m = match_descriptors(
        &f0.corners,
        f0.descriptors(),
        &f1.corners,
        f1.descriptors(),
        prior.as_ref(),
        &opts.matching,
    );
    if m.len() < need {
        return Err((PairStatus::TooFewMatches, m.len()));
    }
    let a: Vec<_> = m
        .iter()
        .map(|&(i, _)| Vector2::new(f0.corners[i].x as f64, f0.corners[i].y as f64))
        .collect();
    let b: Vec<_> = m
        .iter()
        .map(|&(_, j)| Vector2::new(f1.corners[j].x as f64, f1.corners[j].y as f64))
        .collect();
    let Some((g, mask)) = check(&a, &b, opts) else {
        return Err((PairStatus::TooFewInliers, m.len()));
    };
    let n_desc = mask.iter().filter(|&&x| x).count();
    let guesses: Vec<(f32, f32)> = tr.pts.iter().map(|&p| apply(&g, p)).collect();
    // Seeded by the check's homography: 10 iterations per level are plenty where
    // the plane holds, and cut the time spent on points off it.
    let guided = LkOptions {
        max_iterations: opts.lk.max_iterations.min(10),
        ..opts.lk
    };
    let all: Vec<usize> = (0..tr.pts.len()).collect();
    let (a2, b2) = tr.track_all(&guesses, &guided, &[], &all);
    if a2.len() >= need {
        if let Some((g2, mask2)) = check(&a2, &b2, opts) {
            if mask2.iter().filter(|&&x| x).count() > n_desc {
                return Ok(Association {
                    method: Method::Descriptor,
                    matches: m.len(),
                    g: g2,
                    mask: mask2,
                    a: a2,
                    b: b2,
                });
            }
        }
    }
    Ok(Association {
        method: Method::Descriptor,
        matches: m.len(),
        g,
        mask,
        a,
        b,
    })
}

/// Step 3 of [`associate`], full-resolution refinement of the inliers `p0 ↔ p1` (full-resolution px):
/// tracked at level 0 from the working-level positions, a track kept when it moves at
/// most 1.5 working px; `None` when fewer than `need` survive.
fn refine_at_full_res(
    f0: &Frame,
    f1: &Frame,
    p0: &[Vector2<f64>],
    p1: &[Vector2<f64>],
    opts: &FrontendOptions,
    need: usize,
) -> Option<PointPairs> {
    let (s, lvl) = (f0.scale(), f0.level);
    let src: Vec<(f32, f32)> = p0.iter().map(|p| (p.x as f32, p.y as f32)).collect();
    let guess: Vec<(f32, f32)> = p1.iter().map(|p| (p.x as f32, p.y as f32)).collect();
    let lk = LkOptions {
        levels: lvl + 1,
        fb_max_px: 1.0,
        ..opts.lk
    };
    let refined = track_fb(&f0.pyramid.levels, &f1.pyramid.levels, 0, &src, &guess, &lk);
    let max_move = 1.5 * s as f32;
    let (mut r0, mut r1) = (Vec::new(), Vec::new());
    for i in 0..src.len() {
        if let Some(q) = refined[i] {
            let (dx, dy) = (q.0 - guess[i].0, q.1 - guess[i].1);
            if dx * dx + dy * dy <= max_move * max_move {
                r0.push(p0[i]);
                r1.push(Vector2::new(q.0 as f64, q.1 as f64));
            }
        }
    }
    (r0.len() >= need).then_some((r0, r1))
}

/// Associates two frames (see the module docs). `prediction`: a predicted pixel
/// homography frame 0 → frame 1 (full-resolution px), e.g. the previous pair's.
pub fn associate(
    f0: &Frame,
    f1: &Frame,
    prediction: Option<&Matrix3<f64>>,
    opts: &FrontendOptions,
) -> Result<Correspondences, AssociationFailure> {
    let features = f0.corners.len();
    let need = opts.min_matches.max(8);
    let fail = |status, method, matches| AssociationFailure {
        status,
        method,
        features,
        matches,
    };
    if f0.is_featureless(opts) || f1.is_featureless(opts) {
        return Err(fail(PairStatus::Featureless, None, 0));
    }
    if f0.level != f1.level {
        return Err(fail(PairStatus::Degenerate, None, 0));
    }
    let s = f0.scale();
    let lvl = f0.level;
    let tr = Tracker {
        f0,
        f1,
        pts: f0.corners.iter().map(|c| (c.x, c.y)).collect(),
    };
    let gw = prediction.map(|g| to_working(g, s));
    let guesses: Vec<(f32, f32)> = match &gw {
        Some(g) => tr.pts.iter().map(|&p| apply(g, p)).collect(),
        None => tr.pts.clone(),
    };
    let chosen = match associate_by_tracking(&tr, &guesses, opts, need) {
        Some(c) => c,
        None => associate_by_descriptors(&tr, opts, need)
            .map_err(|(status, m)| fail(status, Some(Method::Descriptor), m))?,
    };
    let Association {
        method,
        matches,
        g: g_work,
        mask,
        a,
        b,
    } = chosen;
    let g_full = to_full_res(&g_work, s);
    let (mut p0, mut p1) = (Vec::new(), Vec::new());
    for i in 0..a.len() {
        if mask[i] {
            p0.push(a[i] * s);
            p1.push(b[i] * s);
        }
    }
    if opts.refine_full_res && lvl > 0 {
        if let Some((r0, r1)) = refine_at_full_res(f0, f1, &p0, &p1, opts, need) {
            p0 = r0;
            p1 = r1;
        }
    }
    if p0.len() < need {
        return Err(fail(PairStatus::TooFewInliers, Some(method), matches));
    }
    Ok(Correspondences {
        p0,
        p1,
        method,
        features,
        matches,
        g: g_full,
    })
}
