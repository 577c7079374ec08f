//! The image front end of `vtrn vo`: one frame pair from luminance to correspondences
//! (pyramid, Shi–Tomasi, BRIEF, association, full-resolution refinement).
//!
//! - `640x480/lk`: a 640 × 480 pair of the seeded test texture moved by (3, −2) px,
//!   worked on at full resolution, tracked (`lk`) from a zero guess: the defaults
//!   (3000 corners detected, 300 of them tracked), all 3000 tracked (the default
//!   before 2026-12-17), and 500 corners detected and tracked. The frames are cloned
//!   outside the timing (the front end takes them by value).
//! - `brighton/4000x2250`: DJI_0020 → DJI_0021 of the Brighton survey (worked on at
//!   1000 × 562, descriptor matching), when `VTRN_DATA_DIR` (default `../shared/data`)
//!   holds it; JPEG decoding is outside the timing.
//!
//! `RAYON_NUM_THREADS=1 cargo bench --bench frontend` for one core (tracking is
//! parallel over the corners).

use criterion::{criterion_group, criterion_main, BatchSize, Bencher, Criterion};
use std::hint::black_box;
use vtrn::vision::frontend::{associate, Frame, FrontendOptions, Method};
use vtrn::vision::image::{load_luminance, test_frame, Gray};

/// One iteration: both frames (pyramid, corners) and their association; the copies of
/// the luminance images, which the front end takes by value, outside the timing.
fn pair(b: &mut Bencher, g0: &Gray, g1: &Gray, opts: &FrontendOptions) {
    b.iter_batched(
        || (g0.clone(), g1.clone()),
        |(a, c)| {
            let f0 = Frame::new(black_box(a), opts);
            let f1 = Frame::new(black_box(c), opts);
            black_box(associate(&f0, &f1, None, opts).map(|c| c.p0.len()).ok())
        },
        BatchSize::LargeInput,
    )
}

fn bench(c: &mut Criterion) {
    let g0 = test_frame(640, 480, 0.0, 0.0);
    let g1 = test_frame(640, 480, 3.0, -2.0);
    // (name, corners detected, most corners tracked)
    for (name, n, tracks) in [
        ("640x480/lk/default", 3000, 300),
        ("640x480/lk/3000_corners_all_tracked", 3000, 3000),
        ("640x480/lk/500_corners", 500, 500),
    ] {
        let mut opts = FrontendOptions::default();
        opts.detect.max_features = n;
        opts.lk_max_points = tracks;
        let f0 = Frame::new(g0.clone(), &opts);
        let f1 = Frame::new(g1.clone(), &opts);
        let corr = associate(&f0, &f1, None, &opts).expect("the synthetic pair associates");
        assert_eq!(corr.method, Method::Lk);
        c.bench_function(name, |b| pair(b, &g0, &g1, &opts));
    }
    let dir = std::env::var_os("VTRN_DATA_DIR")
        .map(std::path::PathBuf::from)
        .unwrap_or_else(|| {
            std::path::PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../shared/data")
        });
    let (a, b) = (
        dir.join("brighton/DJI_0020.JPG"),
        dir.join("brighton/DJI_0021.JPG"),
    );
    if let (Ok(i0), Ok(i1)) = (load_luminance(&a), load_luminance(&b)) {
        let opts = FrontendOptions::default();
        let mut group = c.benchmark_group("brighton");
        group.sample_size(10);
        group.bench_function("4000x2250", |b| pair(b, &i0, &i1, &opts));
        group.finish();
    } else {
        eprintln!("SKIP brighton/4000x2250: {} not found", a.display());
    }
}

criterion_group!(benches, bench);
criterion_main!(benches);
