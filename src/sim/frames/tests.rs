//! Tests of the frame renderer: the cached texture, the ray caster over planes, the true
//! flow, and reproducible textured frames.

use super::*;
use crate::terrain::Crs;
use crate::terrain::Dem;
use crate::vision::camera::Attitude;
use crate::vision::camera::{CameraPose, PinholeCamera};
use nalgebra::{Vector2, Vector3};
use std::sync::Arc;

fn planar_dem(slope_x: f64) -> Dem {
    let (rows, cols) = (41, 41);
    let mut h = Vec::with_capacity(rows * cols);
    for _ in 0..rows {
        for c in 0..cols {
            h.push((100.0 + slope_x * 50.0 * c as f64) as f32);
        }
    }
    Dem::new(
        rows,
        cols,
        h,
        Crs::Projected {
            epsg: None,
            description: "test".into(),
        },
        0.0,
        2000.0,
        50.0,
        50.0,
    )
    .unwrap()
}

#[test]
fn cache_equals_procedural() {
    let a = Albedo::new(7);
    let c = AlbedoCache::new(a, 10.0, 60.0, -20.0, 30.0);
    for k in 0..200 {
        let x = -5.0 + 0.37 * k as f64;
        let y = -25.0 + 0.29 * k as f64;
        assert_eq!(c.at(x, y), a.at(x, y), "at ({x}, {y})");
    }
}

#[test]
fn cast_hits_planes_exactly() {
    for slope in [0.0, 0.3] {
        let dem = planar_dem(slope);
        let tex = AlbedoCache::new(Albedo::new(1), 0.0, 1.0, 0.0, 1.0);
        let cam = PinholeCamera::from_fov(64.0, 48.0, 45f64.to_radians()).unwrap();
        let r = Renderer::new(&dem, Arc::new(tex), cam, RenderOptions::default()).unwrap();
        let o = Vector3::new(1000.0, 1000.0, 2500.0);
        for d in [
            Vector3::new(0.0, 0.0, -1.0),
            Vector3::new(0.3, -0.2, -1.0),
            Vector3::new(-0.41, 0.05, -1.0),
        ] {
            let hit = r.cast(&o, &d).unwrap();
            let want = 100.0 + slope * hit.point.x;
            assert!((hit.point.z - want).abs() < 1e-6, "{slope} {d:?}: {hit:?}");
            // On the ray.
            let t = (o.z - hit.point.z) / -d.z;
            assert!((o + d * t - hit.point).norm() < 1e-6);
            let n_want = Vector3::new(-slope, 0.0, 1.0).normalize();
            assert!((hit.normal - n_want).norm() < 1e-9);
        }
    }
}

#[test]
fn true_flow_over_a_plane_is_the_analytic_shift() {
    // Flat ground at 100 m, cameras 2000 m above it, 30 m apart east: a nadir
    // camera heading north has image x east, so the ground moves by −f·30/2000 px.
    let dem = planar_dem(0.0);
    let tex = AlbedoCache::new(Albedo::new(1), 0.0, 1.0, 0.0, 1.0);
    let cam = PinholeCamera::from_fov(640.0, 480.0, 45f64.to_radians()).unwrap();
    let r = Renderer::new(&dem, Arc::new(tex), cam, RenderOptions::default()).unwrap();
    let p0 = CameraPose::nadir(Vector3::new(1000.0, 1000.0, 2100.0), &Attitude::default());
    let p1 = CameraPose::nadir(Vector3::new(1030.0, 1000.0, 2100.0), &Attitude::default());
    // A level camera over flat ground: every depth is the height above it.
    assert!((r.image_plane_distance(&p0) - 2000.0).abs() < 1e-6);
    let g = r.image_ground_plane(&p0).unwrap();
    assert!((g.distance_m - 2000.0).abs() < 1e-6 && (g.normal_map.z + 1.0).abs() < 1e-12);
    let f = cam.intrinsics.a;
    for p in [
        Vector2::new(320.0, 240.0),
        Vector2::new(13.3, 470.1),
        Vector2::new(600.0, 5.0),
    ] {
        let q = r.true_flow(&p0, &p1, &p, 1e-6).unwrap();
        assert!(
            (q - p - Vector2::new(-f * 30.0 / 2000.0, 0.0)).norm() < 1e-9,
            "{p} → {q}"
        );
    }
}

#[test]
fn render_is_deterministic_and_textured() {
    let dem = planar_dem(0.1);
    let tex = AlbedoCache::new(Albedo::new(3), 0.0, 2000.0, 0.0, 2000.0);
    let cam = PinholeCamera::from_fov(80.0, 60.0, 45f64.to_radians()).unwrap();
    let r = Renderer::new(&dem, Arc::new(tex), cam, RenderOptions::default()).unwrap();
    let pose = CameraPose::nadir(Vector3::new(1000.0, 1000.0, 400.0), &Attitude::default());
    let a = r.render(&pose, 5, 0);
    let b = r.render(&pose, 5, 0);
    assert_eq!(a, b);
    let c = r.render(&pose, 5, 1);
    assert_ne!(a, c, "another frame draws other noise");
    let (_, sd) = a.mean_std();
    assert!(sd > 0.03, "texture contrast {sd}");
    assert!(a
        .data
        .iter()
        .all(|v| (v * 255.0 - (v * 255.0).round()).abs() < 1e-4));
}
