//! Rendering a simulated camera frame (`vtrn::sim::frames`): one 640 × 480 frame of
//! the paper-rough flight (2 km above the synthetic rough map, 45° field of view),
//! ray-cast against the bilinear DEM surface, shaded and textured, with the default
//! 2 × 2 supersampling (1.2 M rays), sensor noise and 8-bit quantisation; and with 1 × 1
//! and 4 × 4. The albedo texels of the corridor are computed before the timing (once
//! per Monte Carlo, shared by all runs); `texture/corridor` times that.
//!
//! `RAYON_NUM_THREADS=1 cargo bench --bench render` for one core (rows render in
//! parallel).

use criterion::{criterion_group, criterion_main, Criterion};
use std::hint::black_box;
use std::path::Path;
use vtrn::sim::flight;
use vtrn::sim::scenario::Scenario;

fn bench(c: &mut Criterion) {
    let mut scn = Scenario::load(Path::new("paper-rough")).expect("built-in scenario");
    let terrain = scn.terrain().expect("synthetic terrain");
    let tex = flight::texture(&scn, &terrain).expect("texture");
    let poses = flight::camera_poses(&scn, &terrain).expect("poses");
    let mut g = c.benchmark_group("render");
    g.sample_size(10);
    for s in [2u32, 1, 4] {
        scn.camera.supersample = s;
        let r = flight::renderer(&scn, &terrain, &tex).expect("renderer");
        g.bench_function(format!("640x480/supersample_{s}"), |b| {
            b.iter(|| black_box(r.render(black_box(&poses[60]), 1, 60).data[0]))
        });
    }
    g.bench_function("texture/corridor", |b| {
        b.iter(|| {
            let t = scn.terrain().expect("terrain");
            black_box(flight::texture(&scn, &t).map(|_| ()).ok())
        })
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
