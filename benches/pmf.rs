//! Grid-size scaling of the point-mass filter, per backend and per stage.
//!
//! `cargo bench --bench pmf` (add `-- step` etc. to filter). Groups:
//! - `step/<backend>`: one full filter step as its three stage calls (update +
//!   normalise, predict, estimate: `vtrn::bench::stages`) for N = 64 … 4096 (CPU) and,
//!   when a GPU adapter exists, on the GPU (up to 1024 on a software adapter, which is
//!   slower than the CPU and meant for correctness); the grid has
//!   `vtrn::bench::cells_per_side(N)` = N + 1 points per side, the filter's grids being
//!   odd, and the throughput counts those cells;
//! - `update/…`, `predict/…`, `estimate/…`: each stage alone;
//! - `direct_predict/cpu`: the literal O(N²) double sum of eq. 11 on small grids, next
//!   to the separable prediction of the same grid, to show why it is only an oracle.
//!
//! Inputs are seeded (synthetic rough terrain, a broad Gaussian prior); terrain, prior
//! and backend setup are outside the timed region; GPU timings include submission and
//! the read-back of the stage's scalars.

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion, Throughput};
use std::time::Duration;
use vtrn::bench::{cells_per_side, prediction, prepare, terrain};
use vtrn::pmf::backend::cpu::CpuBackend;
use vtrn::pmf::backend::gpu::{self, GpuBackend};
use vtrn::pmf::backend::DeviceClass;
use vtrn::pmf::{Backend, DiffusionMethod};

const SIZES: [usize; 7] = [64, 128, 256, 512, 1024, 2048, 4096];

fn backends(n: usize) -> Vec<(String, Box<dyn Backend>)> {
    let mut v: Vec<(String, Box<dyn Backend>)> = vec![("cpu".into(), Box::new(CpuBackend::new()))];
    if let Ok(ctx) = gpu::GpuContext::shared(None) {
        let software = ctx.device_class() == DeviceClass::SoftwareGpu;
        if !(software && n > 1024) {
            if let Ok(b) = GpuBackend::new(ctx) {
                v.push(("gpu".into(), Box::new(b)));
            }
        }
    }
    v
}

fn scaling(c: &mut Criterion) {
    let p = prediction();
    for &n in &SIZES {
        let dem = terrain(n).expect("terrain");
        for (name, mut be) in backends(n) {
            let m = prepare(&mut be, &dem, n).expect("prepare");
            let side = cells_per_side(n);
            let cells = (side * side) as u64;
            let slow = n >= 2048 || name == "gpu";
            for stage in ["step", "update", "predict", "estimate"] {
                let mut g = c.benchmark_group(format!("{stage}/{name}"));
                g.throughput(Throughput::Elements(cells));
                if slow {
                    g.sample_size(10).measurement_time(Duration::from_secs(4));
                }
                g.bench_function(BenchmarkId::from_parameter(n), |b| {
                    b.iter(|| match stage {
                        "step" => {
                            vtrn::bench::stages(&mut be, &m).expect("step");
                        }
                        "update" => {
                            be.update(&m).expect("update");
                        }
                        "predict" => {
                            be.predict(p.shift, p.q, p.method).expect("predict");
                        }
                        _ => {
                            be.estimate().expect("estimate");
                        }
                    })
                });
                g.finish();
            }
        }
    }
}

fn direct(c: &mut Criterion) {
    let q = prediction().q;
    let mut g = c.benchmark_group("direct_predict/cpu");
    g.sample_size(10);
    for n in [17usize, 33, 65, 129] {
        let dem = terrain(n).expect("terrain");
        for method in [DiffusionMethod::Direct, DiffusionMethod::Separable] {
            let mut be = CpuBackend::new();
            prepare(&mut be, &dem, n).expect("prepare");
            let id = BenchmarkId::new(format!("{method:?}").to_lowercase(), n);
            g.bench_function(id, |b| {
                b.iter(|| be.predict([0.0, 0.0], q, method).expect("predict"))
            });
        }
    }
    g.finish();
}

criterion_group!(benches, scaling, direct);
criterion_main!(benches);
