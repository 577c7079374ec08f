//! One 640 × 480 frame through the navigator ([`vtrn::nav::navigator`]): the front
//! end (pyramid, corners, tracking against the previous frame), the VO with DEM depths
//! and its position term (five terrain solves), and the filter step on the scenario's
//! grid (paper-rough-render: 100 m prior σ, 5 m spacing, ±5σ: 201 × 201 cells).
//!
//! Frames 0 and 1 of run 0 of paper-rough-render are rendered once, outside the
//! timing. Each iteration's setup (untimed) builds a navigator with the prior 78 m
//! off the true start and gives it frame 0 with its samples; the timed part gives it
//! frame 1's attitude, altitude and altimeter reading and frame 1 (its copy made in
//! the setup).
//!
//! `RAYON_NUM_THREADS=1 cargo bench --bench navigator` for one core.

use criterion::{criterion_group, criterion_main, BatchSize, Criterion};
use std::hint::black_box;
use vtrn::nav::navigator::{NavOptions, Navigator, VoMethod};
use vtrn::pmf::backend::cpu::CpuBackend;
use vtrn::sim::flight::{frontend_options, run_seed};
use vtrn::sim::run_camera::RunCamera;
use vtrn::sim::scenario::Scenario;
use vtrn::vision::camera_file::CameraModel;

fn bench(c: &mut Criterion) {
    let path =
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("scenarios/paper-rough-render.toml");
    let mut scn = Scenario::load(&path).expect("the scenario loads");
    scn.trajectory.duration_s = 2.0;
    let terrain = scn.terrain().expect("the terrain builds");
    let cam = RunCamera::new(&scn, &terrain, run_seed(1, 0)).expect("the camera renders");
    let frames = [cam.frame(0), cam.frame(1)];
    let camera = CameraModel {
        pinhole: *cam.renderer.camera(),
        distortion: Default::default(),
        mount: Default::default(),
    };
    let opts = NavOptions {
        frontend: frontend_options(&scn),
        altimeter_sigma_m: scn.altimeter.sigma_m,
        ..NavOptions::default()
    };
    let p0 = cam.poses[0].position;
    let prior = scn.filter.prior.at([p0.x + 60.0, p0.y - 50.0]);
    let agl = |k: usize| {
        let p = cam.poses[k].position;
        p.z - terrain.dem.height_at(p.x, p.y) + scn.altimeter.bias_m
    };
    let samples = |nav: &mut Navigator<CpuBackend>, k: usize| {
        let t = k as f64;
        nav.push_attitude(t, cam.poses[k].r_map_from_cam)
            .expect("in order");
        nav.push_altitude(t, p0.z).expect("in order");
        nav.push_altimeter(t, agl(k)).expect("in order");
    };
    let setup = || {
        let cfg = scn.filter.tuning();
        let mut nav = Navigator::new(
            CpuBackend::new(),
            terrain.dem.clone(),
            cfg,
            prior,
            camera,
            opts,
        )
        .expect("the navigator starts");
        samples(&mut nav, 0);
        nav.push_frame(0.0, frames[0].clone()).expect("frame 0");
        (nav, frames[1].clone())
    };
    let (mut nav, f1) = setup();
    samples(&mut nav, 1);
    let step = nav.push_frame(1.0, f1).expect("frame 1");
    assert_eq!(
        step.vo.map(|v| v.method),
        Some(VoMethod::Terrain),
        "{step:?}"
    );
    let mut g = c.benchmark_group("navigator");
    g.sample_size(20);
    g.bench_function("frame/640x480/terrain", |b| {
        b.iter_batched(
            setup,
            |(mut nav, f1)| {
                samples(&mut nav, 1);
                black_box(nav.push_frame(1.0, f1).expect("frame 1"))
            },
            BatchSize::PerIteration,
        )
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
