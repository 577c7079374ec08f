//! One frame pair of homography VO: DLT (+ Sampson refinement) + decomposition +
//! selection, with 100 and 1000 correspondences (2 km, 45° FOV, 640 × 480, 0.5 px noise).
//!
//! `cargo bench --bench homography`

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion};
use nalgebra::{Vector2, Vector3};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use std::hint::black_box;
use vtrn::terrain::{Crs, Dem};
use vtrn::vision::camera::{Attitude, CameraPose, PinholeCamera};
use vtrn::vision::decompose::{decompose, select_solution};
use vtrn::vision::features::{FeatureField, ObservedPair, World};
use vtrn::vision::homography::{estimate, EstimateOptions};

fn level_dem() -> Dem {
    let n = 81;
    Dem::new(
        n,
        n,
        vec![300.0; n * n],
        Crs::Projected {
            epsg: None,
            description: "bench plane".into(),
        },
        -4000.0,
        4000.0,
        100.0,
        100.0,
    )
    .unwrap()
}

/// A frame pair with about `n` correspondences.
fn pair(dem: &Dem, cam: &PinholeCamera, n: usize) -> (ObservedPair, Vector3<f64>) {
    let world = World::new(dem, FeatureField::new(7, n as f64 / 2.0e6, 200.0).unwrap()).unwrap();
    let a = CameraPose::nadir(
        Vector3::new(0.0, 0.0, 2300.0),
        &Attitude::from_degrees(1.0, -2.0, 30.0),
    );
    let b = CameraPose::nadir(
        Vector3::new(15.0, 26.0, 2300.5),
        &Attitude::from_degrees(1.3, -2.2, 30.2),
    );
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    (
        world.observe_pair(cam, &a, &b, 0.5, &mut rng).unwrap(),
        a.down_in_camera(),
    )
}

/// Estimate, decompose, select: what one VO step costs.
fn one_pair(
    obs: &ObservedPair,
    cam: &PinholeCamera,
    hint: &Vector3<f64>,
    opts: &EstimateOptions,
) -> usize {
    let est = estimate(&obs.p0, &obs.p1, &cam.intrinsics, opts).unwrap();
    let sols = decompose(&est.h).unwrap();
    let kinv = cam.intrinsics.inverse();
    let cal = |p: &Vector2<f64>| {
        let x = kinv * Vector3::new(p.x, p.y, 1.0);
        Vector2::new(x.x, x.y)
    };
    let x0: Vec<_> = obs.p0.iter().map(cal).collect();
    let x1: Vec<_> = obs.p1.iter().map(cal).collect();
    select_solution(&sols, &x0, &x1, Some(hint)).unwrap()
}

fn bench(c: &mut Criterion) {
    let dem = level_dem();
    let cam = PinholeCamera::paper();
    let mut g = c.benchmark_group("homography_pair");
    for n in [100usize, 1000] {
        let (obs, hint) = pair(&dem, &cam, n);
        let refined = EstimateOptions::default();
        let dlt_only = EstimateOptions {
            refine: false,
            ..EstimateOptions::default()
        };
        g.bench_with_input(
            BenchmarkId::new("dlt+refine+decompose+select", n),
            &obs,
            |b, obs| b.iter(|| black_box(one_pair(black_box(obs), &cam, &hint, &refined))),
        );
        g.bench_with_input(
            BenchmarkId::new("dlt+decompose+select", n),
            &obs,
            |b, obs| b.iter(|| black_box(one_pair(black_box(obs), &cam, &hint, &dlt_only))),
        );
    }
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
