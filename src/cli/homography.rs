//! `vtrn homography`: estimate and decompose homographies of point correspondences.
//!
//! JSON in, JSON out (the format is in [`LONG_HELP`]). The whole input is validated
//! before anything is computed, and the output is written atomically only when every
//! item succeeded: on any error nothing is written.

// `!(a > b)` is deliberate: it is also true when a value is NaN.
#![allow(clippy::neg_cmp_op_on_partial_ord)]

use crate::error::{Error, FormatKind, Location, Result};
use crate::vision::decompose::{decompose, select_solution};
use crate::vision::homography::{estimate, EstimateOptions, RansacOptions};
use crate::vision::Intrinsics;
use clap::Args;
use nalgebra::{Matrix3, Vector2, Vector3};
use serde::Serialize;
use serde_json::{Map, Value};
use std::path::{Path, PathBuf};

/// The long help of `vtrn homography` (the file formats).
pub const LONG_HELP: &str = "\
Estimate the homography of point correspondences between two frames, decompose it \
into its candidate motions {R, T/d, N}, select the physical one and scale T by d.

Input (--input): one JSON object, or an array of them:
  {
    \"K\": [[a, s, u0], [0, b, v0], [0, 0, 1]],   camera intrinsics (px)
    \"d\": 2000.0,                                 distance camera 1 -> ground plane (m, > 0)
    \"normal_hint\": [0, 0, 1],                    optional: ground normal in camera-1
                                                 coordinates, camera -> ground
                                                 (default: the optical axis)
    \"p0\": [[u, v], ...],                         pixels in frame 0 (at least 4)
    \"p1\": [[u, v], ...],                         the same points in frame 1
    \"ransac_threshold_px\": 2.0                   optional: robust (MSAC) estimation with
                                                 this Sampson-distance threshold (px)
  }

Output (--out): the same shape (object -> object, array -> array), each item:
  {
    \"H\": 3x3,                 calibrated homography x1 ~ H x0 (x = K^-1 p), scaled to
                              second singular value 1, signed for positive depth
    \"solutions\": [{\"R\": 3x3, \"t_over_d\": [3], \"n\": [3]}, ...],   up to 4 candidates
                              of H = R + (T/d) n^T, X2 = R X1 + T
    \"selected\": index,        the candidate with positive depth closest to normal_hint
    \"T\": [3],                 t_over_d of the selected candidate times d (m, camera-2 frame)
    \"inliers\": count          correspondences used
  }

Conventions: camera x right, y down (image rows), z along the optical axis. Matrices \
are arrays of rows. Bad input (a missing field, fewer than 4 points, p0/p1 of different \
lengths, a non-numeric or non-finite value, an unknown key, a pixel beyond ±1e6 or \
d beyond 1e5 m) or a degenerate configuration (collinear \
points, pure rotation) is an error naming the item and the field; then nothing is \
written.";

/// Arguments of `vtrn homography`.
#[derive(Debug, Args)]
pub struct HomographyArgs {
    /// Input JSON: one pair object or an array of them (see --help).
    #[arg(long, value_name = "PAIRS.json")]
    pub input: PathBuf,
    /// Output JSON, written atomically.
    #[arg(
        long,
        value_name = "RESULT.json",
        default_value = "out/homography/result.json"
    )]
    pub out: PathBuf,
    /// Seed of the RANSAC sampler (items with ransac_threshold_px).
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
}

/// The keys of an input item; any other is refused (as the TOML readers do).
const KNOWN_KEYS: [&str; 6] = ["K", "d", "normal_hint", "p0", "p1", "ransac_threshold_px"];
/// The largest pixel coordinate accepted (px): far beyond any sensor, small enough that
/// the normalised DLT stays well conditioned in f64.
pub const MAX_PIXEL: f64 = 1e6;
/// The largest camera-to-ground distance `d` accepted (m).
pub const MAX_DISTANCE_M: f64 = 1e5;

/// One validated input item.
#[derive(Debug, Clone)]
struct Item {
    k: Intrinsics,
    d: f64,
    normal_hint: Option<Vector3<f64>>,
    p0: Vec<Vector2<f64>>,
    p1: Vec<Vector2<f64>>,
    ransac_threshold_px: Option<f64>,
}

#[derive(Debug, Serialize)]
struct SolutionOut {
    #[serde(rename = "R")]
    r: [[f64; 3]; 3],
    t_over_d: [f64; 3],
    n: [f64; 3],
}

#[derive(Debug, Serialize)]
struct ItemOut {
    #[serde(rename = "H")]
    h: [[f64; 3]; 3],
    solutions: Vec<SolutionOut>,
    selected: usize,
    #[serde(rename = "T")]
    t: [f64; 3],
    inliers: usize,
}

fn rows(m: &Matrix3<f64>) -> [[f64; 3]; 3] {
    [
        [m[(0, 0)], m[(0, 1)], m[(0, 2)]],
        [m[(1, 0)], m[(1, 1)], m[(1, 2)]],
        [m[(2, 0)], m[(2, 1)], m[(2, 2)]],
    ]
}

fn arr(v: &Vector3<f64>) -> [f64; 3] {
    [v.x, v.y, v.z]
}

/// The reader of one item (a pair object) of the input JSON: its errors name the
/// file, the item's index and the field.
struct ItemParser<'a> {
    path: &'a Path,
    item: usize,
}

impl ItemParser<'_> {
    fn err(&self, field: &str, kind: FormatKind, detail: impl Into<String>) -> Error {
        Error::format(
            self.path,
            Location::Item(self.item, Some(field.into())),
            kind,
            detail,
        )
    }

    fn number(&self, field: &str, v: &Value) -> Result<f64> {
        let x = v.as_f64().ok_or_else(|| {
            self.err(
                field,
                FormatKind::NotNumeric,
                format!("expected a number, found {v}"),
            )
        })?;
        if !x.is_finite() {
            return Err(self.err(field, FormatKind::BadValue, format!("{x} is not finite")));
        }
        Ok(x)
    }

    fn vector<const N: usize>(&self, field: &str, v: &Value) -> Result<[f64; N]> {
        let a = v.as_array().ok_or_else(|| {
            self.err(
                field,
                FormatKind::BadValue,
                format!("expected an array of {N} numbers"),
            )
        })?;
        if a.len() != N {
            return Err(self.err(
                field,
                FormatKind::BadValue,
                format!("expected {N} numbers, found {}", a.len()),
            ));
        }
        let mut out = [0.0; N];
        for (o, x) in out.iter_mut().zip(a) {
            *o = self.number(field, x)?;
        }
        Ok(out)
    }

    fn matrix3(&self, field: &str, v: &Value) -> Result<Matrix3<f64>> {
        let a = v
            .as_array()
            .filter(|a| a.len() == 3)
            .ok_or_else(|| self.err(field, FormatKind::BadValue, "expected a 3×3 array of rows"))?;
        let mut m = Matrix3::zeros();
        for (r, row) in a.iter().enumerate() {
            let row = self.vector::<3>(field, row)?;
            for c in 0..3 {
                m[(r, c)] = row[c];
            }
        }
        Ok(m)
    }

    fn points(&self, field: &str, v: &Value) -> Result<Vec<Vector2<f64>>> {
        let a = v.as_array().ok_or_else(|| {
            self.err(
                field,
                FormatKind::BadValue,
                "expected an array of [u, v] pixels",
            )
        })?;
        let mut out = Vec::with_capacity(a.len().min(1 << 20));
        for (j, p) in a.iter().enumerate() {
            let q = self.vector::<2>(field, p).map_err(|e| match e {
                Error::Format {
                    path,
                    at,
                    kind,
                    detail,
                } => Error::Format {
                    path,
                    at,
                    kind,
                    detail: format!("point {j}: {detail}"),
                },
                other => other,
            })?;
            if !(q[0].abs() <= MAX_PIXEL && q[1].abs() <= MAX_PIXEL) {
                return Err(self.err(
                    field,
                    FormatKind::BadValue,
                    format!(
                        "point {j}: ({}, {}) px is outside [-{MAX_PIXEL}, {MAX_PIXEL}]",
                        q[0], q[1]
                    ),
                ));
            }
            out.push(Vector2::new(q[0], q[1]));
        }
        if out.len() < 4 {
            return Err(self.err(
                field,
                FormatKind::BadValue,
                format!("{} points, need at least 4", out.len()),
            ));
        }
        Ok(out)
    }

    fn item(&self, v: &Value) -> Result<Item> {
        let obj: &Map<String, Value> = v.as_object().ok_or_else(|| {
            Error::format(
                self.path,
                Location::Item(self.item, None),
                FormatKind::BadValue,
                "expected an object",
            )
        })?;
        if let Some(k) = obj.keys().find(|k| !KNOWN_KEYS.contains(&k.as_str())) {
            // Escaped: a JSON key may hold line breaks, and an error is one line.
            let k: String = k.chars().take(40).flat_map(char::escape_debug).collect();
            return Err(self.err(
                &k,
                FormatKind::BadValue,
                format!("unknown key; known keys: {}", KNOWN_KEYS.join(", ")),
            ));
        }
        let get = |f: &str| -> Result<&Value> {
            obj.get(f)
                .ok_or_else(|| self.err(f, FormatKind::Missing, "required field is missing"))
        };
        let kmat = self.matrix3("K", get("K")?)?;
        let k = Intrinsics::from_matrix(&kmat)
            .map_err(|e| self.err("K", FormatKind::BadValue, e.to_string()))?;
        let d = self.number("d", get("d")?)?;
        if !(d > 0.0 && d <= MAX_DISTANCE_M) {
            return Err(self.err(
                "d",
                FormatKind::BadValue,
                format!("{d} m: must be in (0, {MAX_DISTANCE_M}]"),
            ));
        }
        let normal_hint = match obj.get("normal_hint") {
            None | Some(Value::Null) => None,
            Some(v) => {
                let n = Vector3::from(self.vector::<3>("normal_hint", v)?);
                if !(n.norm() > 0.0) {
                    return Err(self.err("normal_hint", FormatKind::BadValue, "zero vector"));
                }
                Some(n)
            }
        };
        let p0 = self.points("p0", get("p0")?)?;
        let p1 = self.points("p1", get("p1")?)?;
        if p0.len() != p1.len() {
            return Err(self.err(
                "p1",
                FormatKind::BadValue,
                format!("{} points but p0 has {}", p1.len(), p0.len()),
            ));
        }
        let ransac_threshold_px = match obj.get("ransac_threshold_px") {
            None | Some(Value::Null) => None,
            Some(v) => {
                let t = self.number("ransac_threshold_px", v)?;
                if !(t > 0.0) {
                    return Err(self.err(
                        "ransac_threshold_px",
                        FormatKind::BadValue,
                        format!("{t}: must be > 0"),
                    ));
                }
                Some(t)
            }
        };
        Ok(Item {
            k,
            d,
            normal_hint,
            p0,
            p1,
            ransac_threshold_px,
        })
    }
}

fn solve(path: &Path, index: usize, it: &Item, seed: u64) -> Result<ItemOut> {
    let fail = |e: crate::vision::VisionError| {
        Error::format(
            path,
            Location::Item(index, None),
            FormatKind::BadValue,
            e.to_string(),
        )
    };
    let opts = EstimateOptions {
        ransac: it.ransac_threshold_px.map(|t| RansacOptions {
            threshold_px: t,
            seed,
            ..RansacOptions::default()
        }),
        min_inliers: 4,
        ..EstimateOptions::default()
    };
    let est = estimate(&it.p0, &it.p1, &it.k, &opts).map_err(fail)?;
    let sols = decompose(&est.h).map_err(fail)?;
    let inliers = |p: &[Vector2<f64>]| -> Vec<Vector2<f64>> {
        p.iter()
            .zip(&est.inliers)
            .filter(|(_, &ok)| ok)
            .map(|(p, _)| *p)
            .collect()
    };
    let x0 = it.k.calibrate_points(&inliers(&it.p0));
    let x1 = it.k.calibrate_points(&inliers(&it.p1));
    let selected = select_solution(&sols, &x0, &x1, it.normal_hint.as_ref()).map_err(fail)?;
    Ok(ItemOut {
        h: rows(&est.h),
        solutions: sols
            .iter()
            .map(|s| SolutionOut {
                r: rows(&s.r),
                t_over_d: arr(&s.t_over_d),
                n: arr(&s.n),
            })
            .collect(),
        selected,
        t: arr(&(sols[selected].t_over_d * it.d)),
        inliers: est.n_inliers,
    })
}

/// Runs `vtrn homography`.
pub fn execute(args: HomographyArgs) -> Result<()> {
    let path = args.input.as_path();
    crate::fsio::check_outputs(&[("--input", path)], &[("--out", &args.out)])?;
    let text = crate::fsio::read_text(path)?;
    let (json, n) = compute(path, &text, args.seed)?;
    crate::fsio::create_parent_dir(&args.out)?;
    crate::fsio::write_atomic(&args.out, json.as_bytes())?;
    super::say(
        crate::fsio::is_stdout(&args.out),
        format!(
            "vtrn homography: {n} item{} → {}",
            if n == 1 { "" } else { "s" },
            args.out.display()
        ),
    );
    Ok(())
}

/// The whole computation of `vtrn homography` on an input text (`path` only names it
/// in errors): the output JSON and the number of items. Every item is validated
/// before any is computed.
pub fn compute(path: &Path, text: &str, seed: u64) -> Result<(String, usize)> {
    let value: Value = serde_json::from_str::<NoDuplicateKeys>(text)
        .and_then(|_| serde_json::from_str(text))
        .map_err(|e| {
            Error::format(
                path,
                Location::Line(e.line()),
                FormatKind::BadValue,
                format!("not valid JSON: {e}"),
            )
        })?;
    let (values, is_array): (Vec<&Value>, bool) = match &value {
        Value::Array(a) => (a.iter().collect(), true),
        Value::Object(_) => (vec![&value], false),
        _ => {
            return Err(Error::format(
                path,
                Location::Whole,
                FormatKind::BadValue,
                "expected a pair object or an array of them",
            ))
        }
    };
    // Validate everything first, then compute; write only when all succeeded.
    let items = values
        .iter()
        .enumerate()
        .map(|(i, v)| ItemParser { path, item: i }.item(v))
        .collect::<Result<Vec<_>>>()?;
    let outs = items
        .iter()
        .enumerate()
        .map(|(i, it)| solve(path, i, it, seed))
        .collect::<Result<Vec<_>>>()?;
    let json = if is_array {
        serde_json::to_string_pretty(&outs)
    } else {
        serde_json::to_string_pretty(&outs[0])
    }
    .map_err(|e| Error::invalid("output", e.to_string()))?;
    Ok((json, outs.len()))
}

/// A JSON document walked only to refuse an object that names a key twice (serde_json
/// keeps the last value silently; which one was meant is unknowable).
struct NoDuplicateKeys;

impl<'de> serde::Deserialize<'de> for NoDuplicateKeys {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> std::result::Result<Self, D::Error> {
        d.deserialize_any(NoDuplicateKeys)
    }
}

impl<'de> serde::de::Visitor<'de> for NoDuplicateKeys {
    type Value = NoDuplicateKeys;

    fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
        f.write_str("a JSON value")
    }

    fn visit_bool<E>(self, _: bool) -> std::result::Result<Self, E> {
        Ok(NoDuplicateKeys)
    }
    fn visit_i64<E>(self, _: i64) -> std::result::Result<Self, E> {
        Ok(NoDuplicateKeys)
    }
    fn visit_u64<E>(self, _: u64) -> std::result::Result<Self, E> {
        Ok(NoDuplicateKeys)
    }
    fn visit_f64<E>(self, _: f64) -> std::result::Result<Self, E> {
        Ok(NoDuplicateKeys)
    }
    fn visit_str<E>(self, _: &str) -> std::result::Result<Self, E> {
        Ok(NoDuplicateKeys)
    }
    fn visit_unit<E>(self) -> std::result::Result<Self, E> {
        Ok(NoDuplicateKeys)
    }

    fn visit_seq<A: serde::de::SeqAccess<'de>>(
        self,
        mut seq: A,
    ) -> std::result::Result<Self, A::Error> {
        while seq.next_element::<NoDuplicateKeys>()?.is_some() {}
        Ok(NoDuplicateKeys)
    }

    fn visit_map<A: serde::de::MapAccess<'de>>(
        self,
        mut map: A,
    ) -> std::result::Result<Self, A::Error> {
        let mut seen = std::collections::HashSet::new();
        while let Some(k) = map.next_key::<String>()? {
            if !seen.insert(k.clone()) {
                return Err(serde::de::Error::custom(format!(
                    "the key {k:?} appears twice in one object"
                )));
            }
            map.next_value::<NoDuplicateKeys>()?;
        }
        Ok(NoDuplicateKeys)
    }
}
