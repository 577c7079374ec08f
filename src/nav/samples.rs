//! Time-ordered sensor samples of one kind ([`Series`]) and the look-ups the navigator
//! makes at a frame's time: the reading nearest in time within a window
//! ([`Series::nearest`]: altimeter, altitude) and the attitude interpolated between the
//! samples around it ([`attitude_at`]: spherical linear interpolation, slerp).
//!
//! # Time order
//!
//! Each series takes samples in strictly increasing time: a sample at an equal or
//! earlier time than the last one of its kind is refused with an error naming the kind
//! and both times (the kinds are independent: an altimeter reading may be older than
//! the last attitude).
//!
//! # Bounded memory
//!
//! [`Series::prune`] drops the samples older than a cutoff (the navigator's previous
//! frame minus its window), keeping the newest one before it when asked (the lower
//! bracket of an interpolation), so a series holds the samples of about one frame
//! interval.

use crate::error::{Error, Result};
use nalgebra::{Matrix3, Rotation3, UnitQuaternion};
use std::collections::VecDeque;

/// The samples around a time: the last at or before it, the first at or after it.
pub type Bracket<T> = (Option<(f64, T)>, Option<(f64, T)>);

/// Samples of one kind in strictly increasing time (see the module docs).
#[derive(Debug, Clone)]
pub struct Series<T> {
    /// The kind, named in errors (e.g. `attitude`).
    kind: &'static str,
    samples: VecDeque<(f64, T)>,
}

impl<T: Copy> Series<T> {
    /// An empty series of samples of `kind`.
    pub fn new(kind: &'static str) -> Series<T> {
        Series {
            kind,
            samples: VecDeque::new(),
        }
    }

    /// Appends the sample `v` at `t_s` (s): an error when `t_s` is not finite or not
    /// after the last sample of this series.
    pub fn push(&mut self, t_s: f64, v: T) -> Result<()> {
        check_time(self.kind, t_s, self.last_time())?;
        self.samples.push_back((t_s, v));
        Ok(())
    }

    /// The time of the last sample (s).
    pub fn last_time(&self) -> Option<f64> {
        self.samples.back().map(|s| s.0)
    }

    /// Samples held.
    pub fn len(&self) -> usize {
        self.samples.len()
    }

    /// Whether no sample is held.
    pub fn is_empty(&self) -> bool {
        self.samples.is_empty()
    }

    /// The sample nearest `t_s` when it lies within `window_s` of it (the earlier of
    /// two equally near).
    pub fn nearest(&self, t_s: f64, window_s: f64) -> Option<T> {
        let (before, after) = self.around(t_s);
        let best = match (before, after) {
            (Some(b), Some(a)) if a.0 - t_s < t_s - b.0 => a,
            (Some(b), _) => b,
            (None, Some(a)) => a,
            (None, None) => return None,
        };
        ((best.0 - t_s).abs() <= window_s).then_some(best.1)
    }

    /// The last sample at or before `t_s` and the first at or after it (the same
    /// sample twice when one lies at `t_s`).
    pub fn around(&self, t_s: f64) -> Bracket<T> {
        let i = self.samples.partition_point(|s| s.0 < t_s);
        let after = self.samples.get(i).copied();
        let before = match after {
            Some(a) if a.0 == t_s => Some(a),
            _ => i.checked_sub(1).and_then(|j| self.samples.get(j).copied()),
        };
        (before, after)
    }

    /// Drops the samples before `cutoff_s`, except the newest of them when
    /// `keep_one_before` (the lower bracket of an interpolation at the cutoff).
    pub fn prune(&mut self, cutoff_s: f64, keep_one_before: bool) {
        let older = self.samples.partition_point(|s| s.0 < cutoff_s);
        let drop = if keep_one_before {
            older.saturating_sub(1)
        } else {
            older
        };
        self.samples.drain(..drop);
    }
}

/// Checks that the sample time `t_s` of `kind` is finite and after `last` (the last
/// sample's time of that kind): the navigator's time-order rule, for every kind.
pub fn check_time(kind: &str, t_s: f64, last: Option<f64>) -> Result<()> {
    if !t_s.is_finite() {
        return Err(Error::invalid(
            format!("{kind} time"),
            format!("t = {t_s} s: must be finite"),
        ));
    }
    match last {
        // Both finite here, so `<=` is the negation of `>`.
        Some(l) if t_s <= l => Err(Error::invalid(
            format!("{kind} time"),
            format!(
                "t = {t_s} s is not after the previous {kind} at t = {l} s: each kind's samples must come in strictly increasing time"
            ),
        )),
        _ => Ok(()),
    }
}

/// Tolerance on `RᵀR − I` and `det R − 1` of an attitude sample.
pub const ROTATION_TOLERANCE: f64 = 1e-6;

/// The unit quaternion of the camera-to-map rotation `r`: an error naming `kind`
/// when `r` is not a finite rotation matrix (orthonormal, determinant 1, to
/// [`ROTATION_TOLERANCE`]).
pub fn rotation_quaternion(kind: &str, r: &Matrix3<f64>) -> Result<UnitQuaternion<f64>> {
    let finite = r.iter().all(|v| v.is_finite());
    let ortho =
        finite && (r.transpose() * r - Matrix3::identity()).abs().max() <= ROTATION_TOLERANCE;
    if !(ortho && (r.determinant() - 1.0).abs() <= ROTATION_TOLERANCE) {
        return Err(Error::invalid(
            kind,
            format!("{r:?} is not a rotation matrix (finite, orthonormal and of determinant 1 to {ROTATION_TOLERANCE:e})"),
        ));
    }
    Ok(UnitQuaternion::from_rotation_matrix(
        &Rotation3::from_matrix_unchecked(*r),
    ))
}

/// The attitude `R_map←cam` at `t_s` from the samples of `series`:
///
/// - between two samples `(t_a, q_a)`, `(t_b, q_b)` around `t_s`: the slerp
///   `q_a (q_a⁻¹ q_b)^f`, `f = (t_s − t_a)/(t_b − t_a)`, the rotation at constant
///   angular rate between them (the rate of the samples sets its accuracy; the
///   shorter of the two arcs is taken);
/// - at a sample's time: that sample;
/// - before the first or after the last sample: the nearest one when it lies within
///   `hold_s` of `t_s` (held), else `None`.
///
/// Two samples half a turn apart (no unique arc) give the nearer of them.
pub fn attitude_at(
    series: &Series<UnitQuaternion<f64>>,
    t_s: f64,
    hold_s: f64,
) -> Option<Matrix3<f64>> {
    let q = match series.around(t_s) {
        (Some(a), Some(b)) if b.0 > a.0 => {
            let f = (t_s - a.0) / (b.0 - a.0);
            a.1.try_slerp(&b.1, f, 1e-9)
                .unwrap_or(if f <= 0.5 { a.1 } else { b.1 })
        }
        (Some(a), Some(_)) => a.1,
        _ => series.nearest(t_s, hold_s)?,
    };
    Some(*q.to_rotation_matrix().matrix())
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector3;

    #[test]
    fn nearest_within_the_window_and_order() {
        let mut s = Series::new("altimeter");
        for (t, v) in [(0.0, 10.0), (1.0, 11.0), (2.0, 12.0)] {
            s.push(t, v).unwrap();
        }
        assert_eq!(s.nearest(1.4, 0.5), Some(11.0));
        assert_eq!(s.nearest(1.6, 0.5), Some(12.0));
        assert_eq!(s.nearest(1.5, 0.5), Some(11.0), "a tie takes the earlier");
        assert_eq!(s.nearest(2.6, 0.5), None);
        assert_eq!(s.nearest(-0.4, 0.5), Some(10.0));
        let e = s.push(2.0, 1.0).unwrap_err().to_string();
        assert!(
            e.contains("altimeter") && e.contains("t = 2 s") && e.contains("at t = 2 s"),
            "{e}"
        );
        assert!(s.push(f64::NAN, 1.0).is_err());
        s.prune(1.5, false);
        assert_eq!(s.len(), 1);
        let mut s2 = Series::new("attitude");
        for t in [0.0, 1.0, 2.0, 3.0] {
            s2.push(t, t).unwrap();
        }
        s2.prune(2.5, true);
        assert_eq!(s2.around(2.5), (Some((2.0, 2.0)), Some((3.0, 3.0))));
        assert_eq!(s2.len(), 2);
    }

    #[test]
    fn slerp_halfway_and_hold() {
        let mut s = Series::new("attitude");
        let r0 = Matrix3::new(1.0, 0.0, 0.0, 0.0, -1.0, 0.0, 0.0, 0.0, -1.0);
        let turn = |deg: f64| *Rotation3::new(Vector3::z() * deg.to_radians()).matrix() * r0;
        s.push(0.0, rotation_quaternion("attitude", &r0).unwrap())
            .unwrap();
        s.push(1.0, rotation_quaternion("attitude", &turn(10.0)).unwrap())
            .unwrap();
        let m = attitude_at(&s, 0.25, 0.5).unwrap();
        assert!((m - turn(2.5)).abs().max() < 1e-12, "{m}");
        assert!(
            (attitude_at(&s, 1.3, 0.5).unwrap() - turn(10.0))
                .abs()
                .max()
                < 1e-12
        );
        assert!(attitude_at(&s, 1.6, 0.5).is_none());
        assert!(rotation_quaternion("attitude", &(r0 * 1.01)).is_err());
    }
}
