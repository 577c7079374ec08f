//! Batched GPU filters: several independent filters in one `GpuBatch`, each driven by
//! its own thread, equal the same filters alone bit for bit; filters at the same stage
//! share every dispatch; a Monte Carlo on the batch equals the per-run GPU backends'
//! and the CPU's within the parity tolerances.

use crate::common::{self, analytic_dem, rough};
use std::sync::Arc;
use vtrn::pmf::backend::gpu::{self, GpuBatch, WgpuEngine};
use vtrn::pmf::backend::{BackendKind, Measurement, Moments, Prediction, UpdateOutcome};
use vtrn::pmf::{filter, Backend, DiffusionMethod, Grid};
use vtrn::terrain::Dem;

/// What one step of a scripted filter returned.
#[derive(Debug, Clone, PartialEq)]
enum Seen {
    Step(Option<f64>, Option<UpdateOutcome>, Moments),
    MassOutside(f64),
    Regrid(Moments),
}

/// The life of filter `k`: its own grid (size, centre, rotation), density, odometry,
/// noise and readings; filter 1 re-grids at step 2, filter 3 checks the mass outside a
/// smaller grid at step 1, filter 2's noise is correlated (the 2-D kernel), filter 4
/// skips the reading at step 1 and stops after 3 steps. Returns what each call gave
/// and the final density.
fn script(be: &mut impl Backend, k: usize, dem: &Arc<Dem>) -> (Vec<Seen>, Vec<f64>) {
    let sizes = [(41, 41), (65, 33), (51, 51), (101, 81), (17, 29)];
    let (nx, ny) = sizes[k];
    let c = [2500.0 + 300.0 * k as f64, 2200.0 + 150.0 * k as f64];
    let g = Grid::new(nx, ny, 6.0, 5.0, c, 0.1 * k as f64).unwrap();
    let d: Vec<f64> = (0..g.len())
        .map(|i| {
            let p = g.cell_to_map(i % nx, i / nx);
            let r2 = ((p[0] - c[0]) / 60.0).powi(2) + ((p[1] - c[1]) / 45.0).powi(2);
            (-0.5 * r2).exp() + 1e-4 * ((i * 7919 + k) % 13) as f64
        })
        .collect();
    be.set_terrain(dem.clone()).unwrap();
    be.set_density(g, &d).unwrap();
    let steps = if k == 4 { 3 } else { 5 };
    let mut seen = Vec::new();
    for t in 0..steps {
        let shift = [8.0 + k as f64, -3.0 + 0.5 * t as f64];
        let q = if k == 2 {
            [[30.0, 12.0], [12.0, 20.0]]
        } else {
            [[9.0 + k as f64, 0.0], [0.0, 6.0]]
        };
        let pred = Prediction {
            shift,
            q,
            method: DiffusionMethod::Auto,
        };
        let at = [c[0] + 9.0 * t as f64, c[1] - 2.0 * t as f64];
        let meas = Measurement {
            terrain_height_m: dem.height_at(at[0], at[1]) + 1.5,
            sigma_m: 4.0 + k as f64,
        };
        let m = (!(k == 4 && t == 1)).then_some(meas);
        let o = be.run_step((t > 0).then_some(&pred), m.as_ref()).unwrap();
        seen.push(Seen::Step(o.lost, o.update, o.moments));
        if k == 3 && t == 1 {
            let keep = Grid::new(9, 9, 6.0, 5.0, o.moments.mean, 0.0).unwrap();
            seen.push(Seen::MassOutside(
                be.mass_outside(&keep, 40.0, 30.0).unwrap(),
            ));
        }
        if k == 1 && t == 2 {
            let ng = Grid::new(71, 61, 4.0, 4.0, o.moments.mean, 0.4).unwrap();
            be.regrid(ng).unwrap();
            seen.push(Seen::Regrid(be.estimate().unwrap()));
        }
    }
    (seen, be.read_density().unwrap())
}

fn dem() -> Arc<Dem> {
    Arc::new(analytic_dem(rough, 0.0, 0.0, 6000.0, 5000.0, 30.0))
}

#[test]
fn batched_filters_equal_the_same_filters_alone_bit_for_bit() {
    let Some(g) = common::gpu() else { return };
    let dem = dem();
    let n = 5;
    let groups = GpuBatch::groups_per_filter(&g.0);
    // Alone: each filter on its own engine with the batch's per-filter target.
    let alone: Vec<_> = (0..n)
        .map(|k| {
            let e = WgpuEngine::with_target_groups(g.0.clone(), groups).unwrap();
            let mut b = gpu::ShaderBackend::with_engine(e).unwrap();
            script(&mut b, k, &dem)
        })
        .collect();
    // Together: one thread per filter on one batch; filter 0 joins only after two
    // rounds have run without it, filter 4 leaves early.
    let batch = GpuBatch::new(g.0.clone(), n, groups).unwrap();
    let together: Vec<_> = std::thread::scope(|s| {
        let hs: Vec<_> = (0..n)
            .map(|k| {
                let (batch, dem) = (batch.clone(), dem.clone());
                s.spawn(move || {
                    if k == 0 {
                        while batch.rounds().unwrap() < 2 {
                            std::thread::sleep(std::time::Duration::from_millis(1));
                        }
                    }
                    let mut b = batch.backend().unwrap();
                    script(&mut b, k, &dem)
                })
            })
            .collect();
        hs.into_iter().map(|h| h.join().unwrap()).collect()
    });
    for k in 0..n {
        assert_eq!(alone[k].0, together[k].0, "filter {k}: results differ");
        assert_eq!(alone[k].1, together[k].1, "filter {k}: densities differ");
    }
    // The batch ran fewer submissions than the filters alone (they shared rounds).
    let t = batch.transfers().unwrap();
    let rounds = batch.rounds().unwrap();
    println!("batch of {n}: {rounds} rounds, {t:?}");
    let calls: usize = alone.iter().map(|a| a.0.len()).sum();
    assert!(rounds < calls as u64, "{rounds} rounds for {calls} calls");
    assert!(rounds >= 5, "{rounds} rounds");
}

#[test]
fn filters_at_the_same_stage_share_every_dispatch() {
    // Eight filters of different sizes, centres and noise, all estimating and then
    // stepping (predict with diagonal noise, update, moments): one submission, one
    // wait and the dispatches of one filter per round, whatever the number of filters;
    // 68 bytes read back per filter.
    let Some(g) = common::gpu() else { return };
    let dem = dem();
    let n = 8;
    let steps = 3;
    let groups = GpuBatch::groups_per_filter(&g.0);
    let single = {
        let e = WgpuEngine::with_target_groups(g.0.clone(), groups).unwrap();
        let mut b = gpu::ShaderBackend::with_engine(e).unwrap();
        setup(&mut b, 0, &dem);
        let t0 = b.engine_mut().transfers();
        b.estimate().unwrap();
        let t1 = b.engine_mut().transfers();
        run_steps(&mut b, 0, &dem, 1);
        let t2 = b.engine_mut().transfers();
        (t1.dispatches - t0.dispatches, t2.dispatches - t1.dispatches)
    };
    let batch = GpuBatch::new(g.0.clone(), n, groups).unwrap();
    // No partial rounds, however slowly a loaded machine schedules the threads.
    batch
        .set_round_wait(std::time::Duration::from_secs(600))
        .unwrap();
    // Every filter joins and sets its density (no round) before any asks for one.
    let joined = std::sync::Barrier::new(n);
    std::thread::scope(|s| {
        for k in 0..n {
            let (batch, dem, joined) = (batch.clone(), dem.clone(), &joined);
            s.spawn(move || {
                let mut b = batch.backend().unwrap();
                setup(&mut b, k, &dem);
                joined.wait();
                b.estimate().unwrap();
                run_steps(&mut b, k, &dem, steps);
            });
        }
    });
    let t = batch.transfers().unwrap();
    let rounds = 1 + steps as u64;
    println!(
        "one filter: estimate {} and step {} dispatches; {n} filters: {t:?}",
        single.0, single.1
    );
    assert_eq!(batch.rounds().unwrap(), rounds);
    assert_eq!(batch.partial_rounds().unwrap(), 0);
    assert_eq!((t.submissions, t.waits), (rounds, rounds));
    assert_eq!(t.dispatches, single.0 + steps as u64 * single.1);
    assert_eq!(
        t.bytes_read,
        rounds * n as u64 * gpu::arena::READBACK_BYTES_PER_FILTER
    );
}

/// Filter `k`'s terrain and Gaussian density on its own grid (no round trip).
fn setup(be: &mut impl Backend, k: usize, dem: &Arc<Dem>) {
    let c = [2000.0 + 250.0 * k as f64, 2600.0 - 100.0 * k as f64];
    let g = Grid::new(31 + 10 * k, 41 + 4 * k, 5.0, 5.0, c, 0.0).unwrap();
    let d = filter::gaussian_density(&g, c, 40.0, 30.0);
    be.set_terrain(dem.clone()).unwrap();
    be.set_density(g, &d).unwrap();
}

/// `steps` steady steps (predict with diagonal noise, update) of filter `k`.
fn run_steps(be: &mut impl Backend, k: usize, dem: &Arc<Dem>, steps: usize) {
    for _ in 0..steps {
        let c = be.grid().center;
        let pred = Prediction {
            shift: [5.0, 2.0],
            q: [[4.0 + k as f64, 0.0], [0.0, 3.0]],
            method: DiffusionMethod::Auto,
        };
        let meas = Measurement {
            terrain_height_m: dem.height_at(c[0] + 10.0, c[1]),
            sigma_m: 5.0,
        };
        let o = be.run_step(Some(&pred), Some(&meas)).unwrap();
        assert!(o.update.unwrap().applied);
    }
}

#[test]
fn a_filter_blocked_elsewhere_does_not_stall_the_batch() {
    // Filter 0 holds its backend but waits on a channel that filter 1 signals only
    // after its 4 steps: the batch runs filter 1's rounds without it (after the round
    // wait), and filter 0 then steps too. Both give what they give alone.
    let Some(g) = common::gpu() else { return };
    let dem = dem();
    let groups = GpuBatch::groups_per_filter(&g.0);
    let batch = GpuBatch::new(g.0.clone(), 2, groups).unwrap();
    batch
        .set_round_wait(std::time::Duration::from_millis(5))
        .unwrap();
    let alone: Vec<_> = (0..2)
        .map(|k| {
            let e = WgpuEngine::with_target_groups(g.0.clone(), groups).unwrap();
            let mut b = gpu::ShaderBackend::with_engine(e).unwrap();
            setup(&mut b, k, &dem);
            run_steps(&mut b, k, &dem, 4);
            b.read_density().unwrap()
        })
        .collect();
    let (tx, rx) = std::sync::mpsc::channel::<()>();
    let together: Vec<Vec<f64>> = std::thread::scope(|s| {
        let (b0, b1) = (batch.clone(), batch.clone());
        let (d0, d1) = (dem.clone(), dem.clone());
        let mut f0 = b0.backend().unwrap();
        let mut f1 = b1.backend().unwrap();
        let h0 = s.spawn(move || {
            setup(&mut f0, 0, &d0);
            rx.recv().unwrap();
            run_steps(&mut f0, 0, &d0, 4);
            f0.read_density().unwrap()
        });
        let h1 = s.spawn(move || {
            setup(&mut f1, 1, &d1);
            run_steps(&mut f1, 1, &d1, 4);
            tx.send(()).unwrap();
            f1.read_density().unwrap()
        });
        vec![h0.join().unwrap(), h1.join().unwrap()]
    });
    assert_eq!(alone, together);
    assert!(batch.partial_rounds().unwrap() >= 4);
}

#[test]
fn a_filter_on_another_dem_is_refused_by_a_batch() {
    let Some(g) = common::gpu() else { return };
    let batch = GpuBatch::new(g.0.clone(), 2, 4).unwrap();
    let mut a = batch.backend().unwrap();
    let mut b = batch.backend().unwrap();
    a.set_terrain(dem()).unwrap();
    let e = b.set_terrain(dem()).unwrap_err();
    assert!(e.to_string().contains("one DEM"), "{e}");
    // A third filter does not fit a batch of two; one that leaves frees its place.
    assert!(batch.backend().is_err());
    drop(b);
    assert!(batch.backend().is_ok());
    // Batches of no filter, or of more than the per-filter buffers (or the dispatch's
    // y count) allow, are refused with typed errors naming the limit.
    let e = GpuBatch::new(g.0.clone(), 0, 4)
        .err()
        .expect("an empty batch is refused");
    assert!(e.to_string().contains("filters in one batch"), "{e}");
    let lim = g.0.engine_limits();
    let too_many = (lim.max_storage_binding_bytes / (gpu::arena::TAPS_PER_FILTER as u64 * 4) + 1)
        .min(u32::MAX as u64) as usize;
    let e = GpuBatch::new(g.0.clone(), too_many, 4)
        .err()
        .expect("refused");
    assert!(
        matches!(&e, vtrn::Error::Gpu(gpu::GpuError::LimitExceeded { .. })),
        "{e}"
    );
    println!("a batch of {too_many}: {e}");
}

#[test]
fn batched_monte_carlo_equals_per_run_gpu_and_cpu() {
    // 8 paper-rough runs: the batched GPU (one GpuBatch for all runs), one GPU
    // backend per run, and the f64 CPU. The two GPU paths differ only in workgroup
    // counts (f32 summation order), so they agree to the flight parity tolerance
    // (0.1 m per estimate, `gpu_flights_match_cpu_on_planar_and_rough_terrain`); the
    // summaries to 0.05 m.
    use vtrn::sim::montecarlo::{run_many, Plan};
    let Some(_) = common::gpu() else { return };
    let s = vtrn::sim::scenario::Scenario::load(std::path::Path::new("scenarios/paper-rough.toml"))
        .unwrap();
    let runs = 8;
    let plan = |batch| Plan {
        jobs: 2,
        kind: BackendKind::Gpu,
        adapter: None,
        batch,
    };
    let (bs, _, br) = run_many(&s, runs, 1, &plan(6), &|_| {}).unwrap();
    let (ps, _, pr) = run_many(&s, runs, 1, &plan(1), &|_| {}).unwrap();
    let (cs, _, cr) = run_many(&s, runs, 1, &Plan::cpu(2), &|_| {}).unwrap();
    let mut worst = (0.0f64, 0.0f64);
    for i in 0..runs {
        for ((b, p), c) in br[i].trn.iter().zip(&pr[i].trn).zip(&cr[i].trn) {
            let d = |a: &[f64; 2], b: &[f64; 2]| (a[0] - b[0]).hypot(a[1] - b[1]);
            worst.0 = worst.0.max(d(b, p));
            worst.1 = worst.1.max(d(b, c));
        }
    }
    println!(
        "largest estimate difference: batched vs per-run GPU {:.4} m, vs CPU {:.4} m",
        worst.0, worst.1
    );
    assert!(worst.0 < 0.1 && worst.1 < 0.1, "{worst:?}");
    let trn = |s: &vtrn::report::montecarlo::Summary| s.methods["trn"].clone();
    let (b, p, c) = (trn(&bs), trn(&ps), trn(&cs));
    for (x, y) in [(&b, &p), (&b, &c)] {
        assert!((x.rms_m - y.rms_m).abs() < 0.05, "{x:?} {y:?}");
        assert!((x.cep_m - y.cep_m).abs() < 0.05, "{x:?} {y:?}");
        assert_eq!(x.divergence_rate, y.divergence_rate);
    }
    // Every run's estimates are the same whatever the batch size (each filter's
    // arithmetic is its own, and the per-filter workgroup target is fixed).
    let (_, _, br3) = run_many(&s, runs, 1, &plan(5), &|_| {}).unwrap();
    for i in 0..runs {
        assert_eq!(br[i].trn, br3[i].trn, "run {i}: batch of 6 vs batch of 5");
        assert_eq!(br[i].final_nees, br3[i].final_nees);
    }
}

#[test]
fn the_cli_batches_the_gpu_and_says_so() {
    // `vtrn montecarlo --backend gpu --batch 3` reports the batch and writes the study;
    // on the CPU backend --batch is warned about, not silently ignored; `vtrn bench
    // --batch` refuses the CPU and reports a batch on the GPU; out-of-range values are
    // usage errors.
    let Some(_) = common::gpu() else { return };
    let dir = common::scratch("cli_batch");
    let out = dir.join("mc");
    let o = common::vtrn(&[
        "montecarlo",
        "paper-rough",
        "--runs",
        "3",
        "--backend",
        "gpu",
        "--batch",
        "3",
        "--out",
        out.to_str().unwrap(),
    ]);
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(stdout.contains("GPU batch of 3"), "{stdout}");
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    assert_eq!(summary["runs"], 3);
    let o = common::vtrn(&[
        "montecarlo",
        "paper-rough",
        "--runs",
        "2",
        "--backend",
        "cpu",
        "--batch",
        "8",
        "--out",
        dir.join("cpu").to_str().unwrap(),
    ]);
    assert!(o.status.success());
    assert!(
        String::from_utf8_lossy(&o.stderr).contains("--batch 8 applies to the GPU backend only")
    );
    let o = common::vtrn(&["bench", "--grid", "33", "--steps", "1", "--batch", "2"]);
    assert_eq!(o.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&o.stderr).contains("add --backend gpu"));
    let o = common::vtrn(&[
        "bench",
        "--grid",
        "33",
        "--steps",
        "2",
        "--batch",
        "2",
        "--backend",
        "gpu",
        "--json",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let j: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(j["batch"], 2);
    assert!(j["ms_per_filter_step"].as_f64().unwrap() > 0.0);
    assert_eq!(j["partial_rounds"], 0);
    for bad in [
        &[
            "montecarlo",
            "paper-rough",
            "--batch",
            "70000",
            "--out",
            "x",
        ][..],
        &["bench", "--batch", "0"][..],
    ] {
        assert_eq!(common::vtrn(bad).status.code(), Some(2), "{bad:?}");
    }
}
