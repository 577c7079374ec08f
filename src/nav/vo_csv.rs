//! VO.csv, one row per successive frame pair of `vtrn vo`: its row ([`VoRow`]), its
//! writer ([`vo_csv`]) and its reader ([`read`]), together so that they cannot drift
//! apart.
//!
//! Columns (`u` = `m` with POSES' heights, else `h`, units of the height):
//! `frame0,frame1,t0_s,t1_s,features,matches,inliers,method,tx_u,ty_u,tz_u,var_tx_u2,
//! cov_txy_u2,cov_txz_u2,var_ty_u2,cov_tyz_u2,var_tz_u2,rot_x_deg,rot_y_deg,rot_z_deg,
//! rms_px`, then with attitudes `east_m,north_m,up_m,var_e_m2,cov_en_m2,var_n_m2`, then
//! `status`. Times are written in Rust's shortest round-trip form, the pair's numbers
//! with 6 decimals; a failed pair leaves them empty. Written through the `csv` crate:
//! a frame name holding a comma, a quote or a line break is quoted (RFC 4180), so the
//! file reads back with the same names.

use crate::error::{Error, FormatKind, Location, Result};
use crate::vision::pair::{rotation_vector_deg, PairMotion};
use std::path::Path;

/// One VO.csv row: a pair of frames and what the VO made of it.
#[derive(Debug, Clone)]
pub struct VoRow {
    pub frame0: String,
    pub frame1: String,
    /// The frames' times (s), with POSES.
    pub t: Option<(f64, f64)>,
    /// Corners in frame 0, and associations.
    pub features: usize,
    pub matches: usize,
    /// The front end's method (`lk`, `descriptor`), empty when none was chosen.
    pub method: &'static str,
    /// The pair's motion, when it gave one.
    pub motion: Option<PairMotion>,
    /// `ok`, or why the pair failed.
    pub status: &'static str,
}

/// The pair's 13 numbers (translation, its 6 covariance entries, rotation vector, RMS)
/// and, with attitudes, the 6 map numbers.
fn numbers(m: &PairMotion, attitude: bool) -> Vec<f64> {
    let (c, v, rv) = (&m.c_cam0, &m.cov_cam0, rotation_vector_deg(&m.r));
    let mut f = vec![
        c.x,
        c.y,
        c.z,
        v[(0, 0)],
        v[(0, 1)],
        v[(0, 2)],
        v[(1, 1)],
        v[(1, 2)],
        v[(2, 2)],
        rv.x,
        rv.y,
        rv.z,
        m.rms_px,
    ];
    if attitude {
        let d = m.delta_map.unwrap_or_default();
        let q = m.cov_map.unwrap_or_default();
        f.extend([d.x, d.y, d.z, q[(0, 0)], q[(0, 1)], q[(1, 1)]]);
    }
    f
}

/// The header's fields (module docs).
pub fn header(metric: bool, attitude: bool) -> Vec<String> {
    let u = if metric { "m" } else { "h" };
    let mut h: Vec<String> = ["frame0", "frame1", "t0_s", "t1_s", "features", "matches"]
        .iter()
        .map(|s| s.to_string())
        .collect();
    h.extend(["inliers".into(), "method".into()]);
    for name in ["tx", "ty", "tz"] {
        h.push(format!("{name}_{u}"));
    }
    for name in [
        "var_tx", "cov_txy", "cov_txz", "var_ty", "cov_tyz", "var_tz",
    ] {
        h.push(format!("{name}_{u}2"));
    }
    for name in ["rot_x_deg", "rot_y_deg", "rot_z_deg", "rms_px"] {
        h.push(name.into());
    }
    if attitude {
        for name in [
            "east_m",
            "north_m",
            "up_m",
            "var_e_m2",
            "cov_en_m2",
            "var_n_m2",
        ] {
            h.push(name.into());
        }
    }
    h.push("status".into());
    h
}

/// The fields of one row (module docs).
fn fields(r: &VoRow, attitude: bool) -> Vec<String> {
    let (t0, t1) = r.t.map_or((String::new(), String::new()), |(a, b)| {
        (a.to_string(), b.to_string())
    });
    let inliers = r.motion.as_ref().map(|m| m.n_inliers.to_string());
    let mut f = vec![
        r.frame0.clone(),
        r.frame1.clone(),
        t0,
        t1,
        r.features.to_string(),
        r.matches.to_string(),
        inliers.unwrap_or_default(),
        r.method.to_string(),
    ];
    match &r.motion {
        Some(m) => f.extend(numbers(m, attitude).iter().map(|x| format!("{x:.6}"))),
        None => f.extend(std::iter::repeat_n(
            String::new(),
            13 + 6 * attitude as usize,
        )),
    }
    f.push(r.status.to_string());
    f
}

/// VO.csv's text for `rows` (module docs): `metric` with POSES' heights, `attitude`
/// with the map columns.
pub fn vo_csv(rows: &[VoRow], metric: bool, attitude: bool) -> Result<Vec<u8>> {
    let bad = |e: csv::Error| Error::invalid("VO.csv", e.to_string());
    let mut w = csv::WriterBuilder::new().from_writer(Vec::new());
    w.write_record(header(metric, attitude)).map_err(bad)?;
    for r in rows {
        w.write_record(fields(r, attitude)).map_err(bad)?;
    }
    w.into_inner()
        .map_err(|e| Error::invalid("VO.csv", e.error().to_string()))
}

/// One row read back from VO.csv: the names, the status and every field by column
/// name (empty fields are absent).
#[derive(Debug, Clone, PartialEq)]
pub struct VoRecord {
    pub frame0: String,
    pub frame1: String,
    pub status: String,
    /// The numeric fields present in the row, by column name.
    pub values: Vec<(String, f64)>,
}

impl VoRecord {
    /// The value of column `name`, if the row has one.
    pub fn get(&self, name: &str) -> Option<f64> {
        self.values.iter().find(|(n, _)| n == name).map(|(_, v)| *v)
    }
}

/// Reads VO.csv: the rows in order. An error names the file and the line (and column)
/// for a missing `frame0`, `frame1` or `status` column, a row of another length, or a
/// numeric field that is not a number.
pub fn read(path: &Path) -> Result<Vec<VoRecord>> {
    let bytes = crate::fsio::read_bytes(path)?;
    let mut rdr = csv::ReaderBuilder::new().from_reader(bytes.as_slice());
    let at = |e: &csv::Error| {
        e.position()
            .map_or(Location::Whole, |p| Location::Line(p.line() as usize))
    };
    let bad = |e: csv::Error| Error::format(path, at(&e), FormatKind::BadValue, e.to_string());
    let headers = rdr.headers().map_err(bad)?.clone();
    let col = |name: &str| {
        headers.iter().position(|h| h == name).ok_or_else(|| {
            Error::format(
                path,
                Location::Line(1),
                FormatKind::Missing,
                format!("no `{name}` column"),
            )
        })
    };
    let (f0, f1, st) = (col("frame0")?, col("frame1")?, col("status")?);
    let text = |h: &str| matches!(h, "frame0" | "frame1" | "method" | "status");
    let mut out = Vec::new();
    for rec in rdr.records() {
        let rec = rec.map_err(bad)?;
        let line = rec.position().map_or(0, |p| p.line() as usize);
        let mut values = Vec::new();
        for (h, v) in headers.iter().zip(rec.iter()) {
            if text(h) || v.is_empty() {
                continue;
            }
            let x: f64 = v.parse().map_err(|_| {
                Error::format(
                    path,
                    Location::LineColumn(line, h.to_string()),
                    FormatKind::NotNumeric,
                    format!("expected a number, found `{v}`"),
                )
            })?;
            values.push((h.to_string(), x));
        }
        out.push(VoRecord {
            frame0: rec[f0].to_string(),
            frame1: rec[f1].to_string(),
            status: rec[st].to_string(),
            values,
        });
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Matrix3, Vector3};

    /// Frame names with a comma, a quote and a line break are quoted and read back
    /// whole; the numbers and the status survive; a name without them is written bare.
    #[test]
    fn names_with_separators_round_trip() {
        let motion = PairMotion {
            c_cam0: Vector3::new(1.5, -2.0, 0.25),
            cov_cam0: Matrix3::identity() * 0.01,
            delta_map: Some(Vector3::new(30.0, 1.0, 0.0)),
            cov_map: Some(Matrix3::identity() * 0.04),
            r: Matrix3::identity(),
            n_inliers: 42,
            rms_px: 0.3,
            inliers: Vec::new(),
        };
        let names = [
            "a,b.png",
            "say \"cheese\".png",
            "two\nlines.png",
            "plain.png",
        ];
        let rows: Vec<VoRow> = names
            .windows(2)
            .map(|w| VoRow {
                frame0: w[0].into(),
                frame1: w[1].into(),
                t: Some((0.0, 1.0)),
                features: 100,
                matches: 50,
                method: "lk",
                motion: Some(motion.clone()),
                status: "ok",
            })
            .collect();
        let bytes = vo_csv(&rows, true, true).unwrap();
        let text = String::from_utf8(bytes.clone()).unwrap();
        assert!(text.contains("\"a,b.png\""), "{text}");
        assert!(text.contains("\"say \"\"cheese\"\".png\""), "{text}");
        assert!(text.contains(",plain.png,"), "{text}");
        let dir = std::env::temp_dir().join(format!("vtrn-vo-csv-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("vo.csv");
        std::fs::write(&path, &bytes).unwrap();
        let back = read(&path).unwrap();
        assert_eq!(back.len(), 3);
        for (r, w) in back.iter().zip(names.windows(2)) {
            assert_eq!((r.frame0.as_str(), r.frame1.as_str()), (w[0], w[1]));
            assert_eq!(r.status, "ok");
            assert_eq!(r.get("inliers"), Some(42.0));
            assert_eq!(r.get("east_m"), Some(30.0));
            assert_eq!(r.get("tx_m"), Some(1.5));
        }
        std::fs::remove_dir_all(&dir).ok();
    }
}
