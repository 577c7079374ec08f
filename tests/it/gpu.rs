//! GPU backend tests: naga validation of every shader (CPU only), the port
//! backend (the shaders' f32 CPU ports) against the f64 CPU backend (CPU only), and,
//! when an adapter exists (see `common::gpu`), the parity suite: per op against the
//! f32 ports, per stage against the f64 CPU backend fed the same f32-rounded inputs,
//! and whole flights.
//!
//! Tolerances (each stated where it is used, with its justification) are measured
//! maxima on lavapipe with a margin of roughly 3-10×.

use crate::common::{self, analytic_dem, config, fly, rough};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::sync::Arc;
use std::time::Instant;
use vtrn::pmf::backend::cpu::CpuBackend;
use vtrn::pmf::backend::gpu::engine::{check_in_range, Capacities, Engine, Op, Resource};
use vtrn::pmf::backend::gpu::params::*;
use vtrn::pmf::backend::gpu::shaders::Shader;
use vtrn::pmf::backend::gpu::{self, PortBackend, PortEngine, ShaderBackend};
use vtrn::pmf::backend::{select, BackendKind, DeviceClass, Measurement, Prediction};
use vtrn::pmf::{filter, Backend, DiffusionMethod, Grid};
use vtrn::terrain::Dem;

// ---------------------------------------------------------------------------------
// Helpers

/// Largest element-wise |a − b|, and the largest |a − b| / max(|b|, floor).
fn errs(a: &[f64], b: &[f64], floor: f64) -> (f64, f64) {
    assert_eq!(a.len(), b.len());
    let mut abs = 0.0f64;
    let mut rel = 0.0f64;
    for (x, y) in a.iter().zip(b) {
        let d = (x - y).abs();
        abs = abs.max(d);
        rel = rel.max(d / y.abs().max(floor));
    }
    (abs, rel)
}

fn max_abs(v: &[f64]) -> f64 {
    v.iter().fold(0.0, |m, x| m.max(x.abs()))
}

/// Total-variation distance ½ Σ |p − q| of two densities (each normalised first).
fn tv(p: &[f64], q: &[f64]) -> f64 {
    let sp: f64 = p.iter().sum();
    let sq: f64 = q.iter().sum();
    0.5 * p
        .iter()
        .zip(q)
        .map(|(a, b)| (a / sp - b / sq).abs())
        .sum::<f64>()
}

/// Writes both densities (one value per line) under the target's temp dir and
/// returns the folder, for failure messages.
fn dump(name: &str, g: &Grid, a: &[f64], b: &[f64]) -> String {
    let dir = common::scratch(&format!("gpu_{name}"));
    let w = |file: &str, v: &[f64]| {
        let mut s = format!("# {}x{} row-major (k = j*nx + i)\n", g.nx, g.ny);
        for x in v {
            s.push_str(&format!("{x:e}\n"));
        }
        std::fs::write(dir.join(file), s).unwrap();
    };
    w("gpu.txt", a);
    w("cpu.txt", b);
    dir.display().to_string()
}

/// Asserts element-wise closeness `|a − b| ≤ rel·|b| + abs·max|b|`; on failure dumps
/// both densities and reports the worst cell.
fn assert_close(name: &str, g: &Grid, a: &[f64], b: &[f64], rel: f64, abs: f64) -> (f64, f64) {
    let m = max_abs(b);
    let mut worst = (0usize, 0.0f64);
    for (k, (x, y)) in a.iter().zip(b).enumerate() {
        let excess = (x - y).abs() - (rel * y.abs() + abs * m);
        if excess > worst.1 {
            worst = (k, excess);
        }
    }
    if worst.1 > 0.0 {
        let k = worst.0;
        let dir = dump(name, g, a, b);
        panic!(
            "{name}: cell {k} ({}, {}): {} vs {} (rel tol {rel:e}, abs tol {abs:e} × max {m:e}); densities in {dir}",
            k % g.nx,
            k / g.nx,
            a[k],
            b[k]
        );
    }
    errs(a, b, 1e-3 * m)
}

/// Like [`assert_close`] for interpolated values, whose error is a position error times
/// the local variation: `|a − b| ≤ rel·max₃ₓ₃|b| + abs·max|b|` with max₃ₓ₃ over the
/// cell's 3×3 neighbourhood. Returns (max abs error, max error / max₃ₓ₃).
fn assert_close_local(
    name: &str,
    g: &Grid,
    a: &[f64],
    b: &[f64],
    rel: f64,
    abs: f64,
) -> (f64, f64) {
    let m = max_abs(b);
    let (nx, ny) = (g.nx as i64, g.ny as i64);
    let (mut ea, mut er) = (0.0f64, 0.0f64);
    for (k, (x, y)) in a.iter().zip(b).enumerate() {
        let (i, j) = ((k % g.nx) as i64, (k / g.nx) as i64);
        let mut local = 0.0f64;
        for dj in -1..=1 {
            for di in -1..=1 {
                let (u, v) = (i + di, j + dj);
                if u >= 0 && v >= 0 && u < nx && v < ny {
                    local = local.max(b[(v * nx + u) as usize].abs());
                }
            }
        }
        let d = (x - y).abs();
        if d > rel * local + abs * m {
            let dir = dump(name, g, a, b);
            panic!(
                "{name}: cell {k} ({i}, {j}): {x} vs {y} (rel tol {rel:e} × local max {local:e}, abs tol {abs:e} × max {m:e}); densities in {dir}"
            );
        }
        ea = ea.max(d);
        if local > 1e-3 * m {
            er = er.max(d / local);
        }
    }
    (ea, er)
}

/// A positive random density with a Gaussian bump and some exact zeros, rounded to
/// f32 (so that the f64 CPU and the f32 GPU start from identical values).
fn random_density(g: &Grid, seed: u64) -> Vec<f64> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let bump = filter::gaussian_density(
        g,
        g.offset_to_map(0.1 * g.nx as f64 * g.dx, -0.05 * g.ny as f64 * g.dy),
        0.2 * g.nx as f64 * g.dx,
        0.25 * g.ny as f64 * g.dy,
    );
    let mut d: Vec<f64> = bump
        .iter()
        .map(|b| {
            let r: f64 = rng.random();
            if r < 0.02 {
                0.0
            } else {
                b * (0.5 + r)
            }
        })
        .collect();
    let s: f64 = d.iter().sum();
    d.iter_mut().for_each(|v| *v = ((*v / s) as f32) as f64);
    d
}

/// Terrain-like DEM: the rough analytic relief plus f32 random texture, a few voids.
fn terrain(seed: u64, voids: bool) -> Arc<Dem> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let base = analytic_dem(rough, 0.0, 0.0, 12_000.0, 9_000.0, 30.0);
    let (rows, cols) = (base.rows(), base.cols());
    let mut h: Vec<f32> = base
        .heights()
        .iter()
        .map(|&v| v + rng.random_range(-3.0f32..3.0))
        .collect();
    if voids {
        for _ in 0..40 {
            let k = rng.random_range(0..h.len());
            h[k] = f32::NAN;
        }
    }
    let (x0, y0, dx, dy) = base.native_geometry();
    Arc::new(Dem::new(rows, cols, h, base.crs().clone(), x0, y0, dx, dy).unwrap())
}

/// A measurement whose height minus the backend's reference height is exact in f32.
fn measurement(href: f64, y: f64, sigma: f64) -> Measurement {
    Measurement {
        terrain_height_m: href + ((y - href) as f32) as f64,
        sigma_m: sigma,
    }
}

fn read_f32(e: &mut impl Engine, r: Resource, n: usize) -> Vec<f64> {
    e.read_words(r, n)
        .unwrap()
        .into_iter()
        .map(|w| f32::from_bits(w) as f64)
        .collect()
}

// ---------------------------------------------------------------------------------
// CPU-only: shader validation

#[test]
fn every_shader_validates_with_naga() {
    use naga::valid::{Capabilities, ValidationFlags, Validator};
    // Every file in shaders/ is either common.wgsl or one Shader.
    let dir = common::root().join("shaders");
    let mut files: Vec<String> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|f| f.ends_with(".wgsl") && f != "common.wgsl")
        .collect();
    files.sort();
    let mut names: Vec<String> = Shader::ALL
        .iter()
        .map(|s| format!("{}.wgsl", s.name()))
        .collect();
    names.sort();
    assert_eq!(files, names, "shaders/ and Shader::ALL disagree");
    // common.wgsl alone must parse too (it is prepended to every shader).
    naga::front::wgsl::parse_str(gpu::shaders::COMMON).expect("common.wgsl parses");
    for sh in Shader::ALL {
        let module = naga::front::wgsl::parse_str(sh.source())
            .unwrap_or_else(|e| panic!("{}: {}", sh.name(), e.emit_to_string(sh.source())));
        // Default capabilities: no f64, no subgroups.
        let info = Validator::new(ValidationFlags::all(), Capabilities::default())
            .validate(&module)
            .unwrap_or_else(|e| panic!("{}: {}", sh.name(), e.emit_to_string(sh.source())));
        // Workgroup memory the entry point uses (common.wgsl declares the reduction
        // trees' arrays for every shader; only those an entry point uses count) fits
        // the 16 KiB vtrn requires of an adapter.
        let used: u32 = module
            .global_variables
            .iter()
            .filter(|(h, v)| {
                v.space == naga::AddressSpace::WorkGroup && !info.get_entry_point(0)[*h].is_empty()
            })
            .map(|(_, v)| module.types[v.ty].inner.size(module.to_ctx()))
            .sum();
        assert!(
            used <= 16 * 1024,
            "{}: {used} bytes of workgroup memory",
            sh.name()
        );
        // The shader's row of the table: entry point, workgroup size, bindings, uniform.
        let spec = sh.spec();
        assert_eq!(module.entry_points.len(), 1, "{}", sh.name());
        let ep = &module.entry_points[0];
        assert_eq!(ep.name, spec.entry_point);
        assert_eq!(ep.stage, naga::ShaderStage::Compute);
        assert_eq!(
            ep.workgroup_size,
            [spec.workgroup_size, 1, 1],
            "{}",
            sh.name()
        );
        assert_eq!(spec.workgroup_size, WG, "{}", sh.name());
        // Bindings: exactly those the host declares; binding 0 is the item table, a
        // uniform array of MAX_ITEMS `Item { p, b }` whose params have the size of
        // their Rust copy ("keep in sync") and whose bases are `Bases`.
        let mut bindings: Vec<(u32, &naga::GlobalVariable)> = module
            .global_variables
            .iter()
            .filter_map(|(_, v)| v.binding.as_ref().map(|b| (b.binding, v)))
            .collect();
        bindings.sort_by_key(|b| b.0);
        assert_eq!(bindings.len(), sh.bindings().len(), "{}", sh.name());
        assert_eq!(sh.bindings()[0].0, gpu::shaders::Buffer::Items);
        let items = bindings[0].1;
        assert_eq!(items.space, naga::AddressSpace::Uniform, "{}", sh.name());
        let naga::TypeInner::Array { base, size, .. } = module.types[items.ty].inner else {
            panic!("{}: binding 0 is not an array", sh.name());
        };
        let len = match size {
            naga::ArraySize::Constant(n) => n.get() as usize,
            other => panic!("{}: item table of size {other:?}", sh.name()),
        };
        assert_eq!(len, gpu::params::MAX_ITEMS, "{}: MAX_ITEMS", sh.name());
        let naga::TypeInner::Struct { members, span } = &module.types[base].inner else {
            panic!("{}: the item is not a struct", sh.name());
        };
        assert_eq!(members.len(), 2, "{}: Item {{ p, b }}", sh.name());
        let psize = module.types[members[0].ty].inner.size(module.to_ctx()) as usize;
        let bsize = module.types[members[1].ty].inner.size(module.to_ctx()) as usize;
        assert_eq!(psize, spec.params_bytes, "{}: params size", sh.name());
        assert_eq!(bsize, gpu::params::BASES_BYTES, "{}: bases size", sh.name());
        assert_eq!(module.types[members[1].ty].name.as_deref(), Some("Bases"));
        assert_eq!(*span as usize, psize + bsize, "{}: item size", sh.name());
        for (k, (b, v)) in bindings.iter().enumerate() {
            assert_eq!(*b as usize, k);
            let want = match sh.bindings()[k].1 {
                gpu::shaders::BindingKind::Uniform => naga::AddressSpace::Uniform,
                gpu::shaders::BindingKind::Read => naga::AddressSpace::Storage {
                    access: naga::StorageAccess::LOAD,
                },
                gpu::shaders::BindingKind::ReadWrite => naga::AddressSpace::Storage {
                    access: naga::StorageAccess::LOAD | naga::StorageAccess::STORE,
                },
            };
            assert_eq!(v.space, want, "{} binding {k}", sh.name());
        }
        // The moment struct matches its Rust copy.
        let mp = module
            .types
            .iter()
            .find(|(_, t)| t.name.as_deref() == Some("MomentPartial"))
            .map(|(_, t)| t.inner.size(module.to_ctx()) as usize);
        assert_eq!(mp, Some(std::mem::size_of::<MomentPartial>()));
    }
}

// ---------------------------------------------------------------------------------
// Stage parity (shared by the port backend and the GPU backend)

/// Shapes of the stage tests: odd, square and not, up to 2049² (4.2 M cells).
const SHAPES: [(usize, usize); 5] = [(17, 17), (33, 65), (257, 129), (1025, 513), (2049, 2049)];

/// Largest errors seen by one stage test, printed for the report.
#[derive(Debug, Default)]
struct Seen {
    update: (f64, f64),
    evidence: f64,
    predict_sep: (f64, f64),
    predict_2d: (f64, f64),
    lost: f64,
    mean_cells: f64,
    cov_rel: f64,
    border: f64,
    regrid: (f64, f64),
}

fn upd(a: &mut (f64, f64), e: (f64, f64)) {
    a.0 = a.0.max(e.0);
    a.1 = a.1.max(e.1);
}

/// Runs every stage on `b` and on the f64 CPU backend from identical f32-rounded
/// inputs and checks the element-wise and moment tolerances. Each stage starts from the
/// same density (set on both), so errors do not compound across stages.
fn stage_parity(b: &mut dyn Backend, nx: usize, ny: usize, seed: u64, seen: &mut Seen) {
    let name = format!("{}x{}", nx, ny);
    let dem = terrain(seed, true);
    let g = Grid::new(nx, ny, 5.0, 4.0, [6000.3, 4500.7], 0.0).unwrap();
    let d0 = random_density(&g, seed);
    let mut c = CpuBackend::new();
    c.set_terrain(dem.clone()).unwrap();
    b.set_terrain(dem.clone()).unwrap();

    // --- update: a measurement matching the terrain near the bump, σ = 5.1 m.
    // The f32 bilinear height and the f32 cell→DEM coordinates carry ~1e-4 m of error
    // (a few ulp of heights within ±500 m of the reference, slopes up to ~2); through
    // ∂ℓ/∂h = r/σ² that is ≤ 4e-5 in ℓ at r = 2σ, so the weights of cells that carry
    // mass would differ by ~1e-4 relative if the coordinates were plain f32 (measured
    // 3.6e-4 at 2049²); with the exact head/tail split of `cell_coord` what remains is
    // the bilinear height's few ulps (~3e-5 m): element-wise 5e-5 relative plus 1e-7 ×
    // max (the per-stage absolute tolerance; measured 1.0e-5 on cells above 1e-3 of the
    // max).
    let href = dem.stats().mean_m.round();
    let y = dem.height_at(g.center[0] + 40.0, g.center[1] - 30.0);
    let m = measurement(href, y, 5.1);
    for be in [&mut c as &mut dyn Backend, b] {
        be.set_density(g, &d0).unwrap();
    }
    let oc = c.update(&m).unwrap();
    let ob = b.update(&m).unwrap();
    assert!(oc.applied && ob.applied);
    let (dc, db) = (c.read_density().unwrap(), b.read_density().unwrap());
    upd(
        &mut seen.update,
        assert_close(&format!("update_{name}"), &g, &db, &dc, 5e-5, 1e-7),
    );
    // Evidence: ln S of an f32 tree sum, whose relative error grows like log₂N ulps,
    // plus the f32 max shift (~1e-6): `red_tol(N)` absolute (measured ≤ 4e-7).
    let de = (ob.log_evidence - oc.log_evidence).abs();
    seen.evidence = seen.evidence.max(de);
    assert!(
        de < red_tol(g.len()),
        "{name}: log evidence {} vs {}",
        ob.log_evidence,
        oc.log_evidence
    );
    assert!((ob.max_log_likelihood - oc.max_log_likelihood).abs() < 1e-5);

    // --- predict, separable: σ = (7, 5) m on a 5 × 4 m grid (radius 9 × 8 taps).
    // f32 taps (rel. 6e-8) and 2·(2R+1) multiply-adds per cell, then one f32 sum
    // (rel. error ~log₂N ulps) and a scale: 5e-6 relative plus 1e-7 × max (tighter
    // than the per-stage relative tolerance of 1e-5; measured ≤ 4.2e-7 relative).
    let q = [[49.0, 0.0], [0.0, 25.0]];
    for be in [&mut c as &mut dyn Backend, b] {
        be.set_density(g, &d0).unwrap();
    }
    let lc = c.predict([3.0, -2.0], q, DiffusionMethod::Auto).unwrap();
    let lb = b.predict([3.0, -2.0], q, DiffusionMethod::Auto).unwrap();
    assert_eq!(b.grid(), c.grid());
    let (dc, db) = (c.read_density().unwrap(), b.read_density().unwrap());
    upd(
        &mut seen.predict_sep,
        assert_close(&format!("predict_sep_{name}"), &g, &db, &dc, 5e-6, 1e-7),
    );
    // Lost mass: a difference of two f32 tree sums near 1: `red_tol(N)` (measured
    // ≤ 6e-8).
    seen.lost = seen.lost.max((lb - lc).abs());
    assert!(
        (lb - lc).abs() < red_tol(g.len()),
        "{name}: lost {lb} vs {lc}"
    );

    // --- predict, correlated (CPU: FFT; GPU: the direct 2-D kernel). The kernel sums
    // (2rx+1)(2ry+1) = 187 products per cell: 5e-6 relative + 1e-7 × max (measured
    // ≤ 1e-6).
    let qc = [[30.0, 12.0], [12.0, 16.0]];
    for be in [&mut c as &mut dyn Backend, b] {
        be.set_density(g, &d0).unwrap();
    }
    c.predict([0.0, 0.0], qc, DiffusionMethod::Auto).unwrap();
    b.predict([0.0, 0.0], qc, DiffusionMethod::Auto).unwrap();
    let (dc, db) = (c.read_density().unwrap(), b.read_density().unwrap());
    upd(
        &mut seen.predict_2d,
        assert_close(&format!("predict_2d_{name}"), &g, &db, &dc, 5e-6, 1e-7),
    );

    // --- estimate on a rotated grid. Sums in cell units (tree sums, errors ~log₂N
    // ulps): mean within 2e-5 cell (a whole flight, `flight_parity`, allows 0.01 cell;
    // measured 2.7e-6), covariance within 1e-6 of its largest entry (a whole flight:
    // 1e-3 relative; measured 6.4e-8), border mass within 1e-7 (measured 1.5e-9), the
    // GPU's own mass 1 within `red_tol(N)`.
    let gr = Grid {
        rotation_rad: 0.4,
        ..g
    };
    for be in [&mut c as &mut dyn Backend, b] {
        be.set_density(gr, &d0).unwrap();
    }
    let (mc, mb) = (c.estimate().unwrap(), b.estimate().unwrap());
    let dmean =
        ((mb.mean[0] - mc.mean[0]).abs() / g.dx).max((mb.mean[1] - mc.mean[1]).abs() / g.dy);
    let scale = mc.cov[0][0].abs().max(mc.cov[1][1].abs());
    let dcov = (0..4)
        .map(|k| (mb.cov[k / 2][k % 2] - mc.cov[k / 2][k % 2]).abs() / scale)
        .fold(0.0, f64::max);
    seen.mean_cells = seen.mean_cells.max(dmean);
    seen.cov_rel = seen.cov_rel.max(dcov);
    seen.border = seen.border.max((mb.border_mass - mc.border_mass).abs());
    assert!(dmean < 2e-5, "{name}: mean {:?} vs {:?}", mb.mean, mc.mean);
    assert!(dcov < 1e-6, "{name}: cov {:?} vs {:?}", mb.cov, mc.cov);
    assert!((mb.border_mass - mc.border_mass).abs() < 1e-7);
    assert!(
        (mb.mass - 1.0).abs() < red_tol(g.len()),
        "{name}: GPU mass {}",
        mb.mass
    );
    // The MAP cell: the same cell, or one whose CPU mass ties the CPU's MAP to f32
    // precision.
    if mb.mode != mc.mode {
        let (fi, fj) = gr.map_to_cell(mb.mode[0], mb.mode[1]);
        let k = fj.round() as usize * nx + fi.round() as usize;
        let best = dc_max(&c.read_density().unwrap());
        assert!(
            c.read_density().unwrap()[k] >= best * (1.0 - 1e-6),
            "{name}: MAP {:?} vs {:?}",
            mb.mode,
            mc.mode
        );
    }

    // --- regrid onto a rotated, shifted, finer grid. Interpolation error is position
    // error × local variation: relative to the 3×3 neighbourhood maximum, 2e-6 + 1e-7 ×
    // max (measured 3.2e-7; plain f32 coordinates gave 1.2e-3 on 1025×513, hence the
    // head/tail split of `cell_coord`).
    let gn = Grid::new(
        (nx * 3 / 4) | 1,
        (ny * 5 / 4) | 1,
        4.0,
        3.5,
        [g.center[0] + 11.0, g.center[1] - 7.0],
        0.3,
    )
    .unwrap();
    for be in [&mut c as &mut dyn Backend, b] {
        be.set_density(g, &d0).unwrap();
        be.regrid(gn).unwrap();
    }
    let (dc, db) = (c.read_density().unwrap(), b.read_density().unwrap());
    upd(
        &mut seen.regrid,
        assert_close_local(&format!("regrid_{name}"), &gn, &db, &dc, 2e-6, 1e-7),
    );
    assert!(db.iter().all(|v| v.is_finite() && *v >= 0.0));
}

/// Tolerance of a quantity formed from f32 tree sums over `n` values: the rounding of a
/// sum grows like log₂N ulps (2·log₂N·ε_f32: 2e-6 at 17², 5.3e-6 at 2049²).
fn red_tol(n: usize) -> f64 {
    2.0 * (n as f64).log2() * f32::EPSILON as f64
}

fn dc_max(v: &[f64]) -> f64 {
    v.iter().copied().fold(0.0, f64::max)
}

#[test]
fn port_backend_matches_cpu_f64() {
    // CPU only: the host logic and the shaders' f32 ports against the f64 CPU backend,
    // on the small shapes (the ports are single-threaded).
    let mut seen = Seen::default();
    for (k, &(nx, ny)) in SHAPES[..3].iter().enumerate() {
        let mut b = PortBackend::new();
        stage_parity(&mut b, nx, ny, 10 + k as u64, &mut seen);
    }
    eprintln!("PARITY ports vs cpu f64: {seen:?}");
}

#[test]
fn gpu_stages_match_cpu_f64_from_17_to_2049() {
    let Some(gpu) = common::gpu() else { return };
    let mut seen = Seen::default();
    for (k, &(nx, ny)) in SHAPES.iter().enumerate() {
        let t = Instant::now();
        let mut b = gpu.backend();
        stage_parity(&mut b, nx, ny, 20 + k as u64, &mut seen);
        eprintln!(
            "{nx}x{ny}: all stages on GPU and CPU in {:.2} s",
            t.elapsed().as_secs_f64()
        );
    }
    eprintln!("PARITY gpu vs cpu f64: {seen:?}");
}

// ---------------------------------------------------------------------------------
// Per op: the GPU against the line-by-line f32 ports (same f32 inputs)

/// Sets up a GPU and a port backend holding the same terrain and density.
fn twin(gpu: &common::Gpu, g: Grid, seed: u64) -> (gpu::GpuBackend, PortBackend, Arc<Dem>) {
    let dem = terrain(seed, true);
    let d0 = random_density(&g, seed);
    let mut a = gpu.backend();
    let mut b = PortBackend::new();
    for be in [&mut a as &mut dyn Backend, &mut b] {
        be.set_terrain(dem.clone()).unwrap();
        be.set_density(g, &d0).unwrap();
    }
    (a, b, dem)
}

/// Runs `ops` on both engines and returns (GPU, port) contents of `res`.
fn both<E1: Engine, E2: Engine>(
    a: &mut ShaderBackend<E1>,
    b: &mut ShaderBackend<E2>,
    ops: &[Op],
    res: Resource,
    n: usize,
) -> (Vec<f64>, Vec<f64>) {
    a.engine_mut().run(ops).unwrap();
    b.engine_mut().run(ops).unwrap();
    (
        read_f32(a.engine_mut(), res, n),
        read_f32(b.engine_mut(), res, n),
    )
}

fn reduce(n_partials: u32, out_index: u32) -> ReduceParams {
    ReduceParams {
        n_partials,
        out_index,
        _pad0: 0,
        _pad1: 0,
    }
}

fn weight_params(n: usize) -> WeightParams {
    WeightParams {
        n: n as u32,
        shift_index: slot::MAX_LL,
        _pad0: 0,
        _pad1: 0,
    }
}

fn posterior_params(n: usize) -> PosteriorParams {
    PosteriorParams {
        n: n as u32,
        shift_index: slot::MAX_LL,
        sum_index: slot::UPDATE_SUM,
        _pad0: 0,
    }
}

fn sum_params(n: usize) -> SumParams {
    SumParams {
        n: n as u32,
        _pad0: 0,
        _pad1: 0,
        _pad2: 0,
    }
}

/// The moments of grid `g` with a 2-cell border.
fn moment_params(g: &Grid) -> MomentParams {
    let (hx, hy) = g.half();
    MomentParams {
        nx: g.nx as u32,
        ny: g.ny as u32,
        hx: hx as u32,
        hy: hy as u32,
        border: 2,
        _pad0: 0,
        _pad1: 0,
        _pad2: 0,
    }
}

fn conv(g: &Grid, rx: usize, ry: usize) -> ConvParams {
    ConvParams {
        nx: g.nx as u32,
        ny: g.ny as u32,
        rx: rx as u32,
        ry: ry as u32,
        tap_offset: 0,
        _pad0: 0,
        _pad1: 0,
        _pad2: 0,
    }
}

/// Max |a − b| / (|b| + floor·max|b|) over cells: the element-wise error measure of the
/// per-op test (floor 1e-2: relative on everything above 1 % of the maximum).
fn op_err(a: &[f64], b: &[f64]) -> f64 {
    let m = max_abs(b).max(f64::MIN_POSITIVE);
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs() / (y.abs() + 1e-2 * m))
        .fold(0.0, f64::max)
}

#[test]
fn gpu_ops_match_their_f32_ports() {
    // Every shader on the GPU against its CPU port from identical f32 inputs. The only
    // differences are the last bits of exp/log and contractions into FMAs the GPU
    // compiler may form, so the bound is a few f32 ulps, relative to max(|x|, 1 % of
    // max). Per-op tolerances are the measured maxima on lavapipe with a margin of 3-5×
    // (printed at the end); ops that are bit-identical on lavapipe get 1e-6.
    let Some(gpu) = common::gpu() else { return };
    let mut worst: Vec<(&str, f64)> = Vec::new();
    let mut note = |name: &'static str, e: f64, tol: f64, shape: &str| {
        assert!(e <= tol, "{name} on {shape}: error {e:e} > {tol:e}");
        match worst.iter_mut().find(|w| w.0 == name) {
            Some(w) => w.1 = w.1.max(e),
            None => worst.push((name, e)),
        }
    };
    for (k, &(nx, ny)) in SHAPES[..4].iter().enumerate() {
        let shape = format!("{nx}x{ny}");
        let g = Grid::new(nx, ny, 5.0, 4.0, [6000.3, 4500.7], 0.2).unwrap();
        let n = g.len();
        let (mut a, mut b, dem) = twin(&gpu, g, 40 + k as u64);
        let cur = a.density_slot();
        assert_eq!(cur, b.density_slot());
        let oth = cur.other();
        let groups = (n as u32).div_ceil(WG).min(256);
        let m = measurement(a.dem_reference_m(), dem.height_at(6040.0, 4470.0), 5.1);
        let lp = a.loglik_params(&dem, &m);
        assert_eq!(lp, b.loglik_params(&dem, &m));

        // loglik + reduce_max: ℓ element-wise and the two maxima.
        let ops = [
            Op::loglik(lp, cur, oth, groups),
            Op::reduce_max(reduce(groups, slot::MAX_LL)),
        ];
        let (x, y) = both(&mut a, &mut b, &ops, Resource::Slot(oth), n);
        assert_eq!(
            x.iter().filter(|v| **v <= NO_LL as f64).count(),
            y.iter().filter(|v| **v <= NO_LL as f64).count(),
            "the same cells are off the map or next to voids"
        );
        note("loglik", op_err(&x, &y), 5e-6, &shape); // measured 1.6e-6
        let (x, y) = both(&mut a, &mut b, &[], Resource::Scalars, 2);
        note("reduce_max", op_err(&x, &y), 1e-6, &shape); // measured 7.5e-8

        // weight (both sums) + reduce_sum2, then the posterior; normalize.
        let wp = weight_params(n);
        let pp = posterior_params(n);
        let ops = [
            Op::loglik(lp, cur, oth, groups),
            Op::reduce_max(reduce(groups, slot::MAX_LL)),
            Op::weight(wp, cur, oth, groups),
            Op::reduce_sum2(reduce(groups, slot::UPDATE_SUM)),
        ];
        let (x, y) = both(&mut a, &mut b, &ops, Resource::Scalars, 4);
        // Σ exp(ℓ): |ℓ| ≲ 10 times loglik's error; measured 8.1e-6 per cell before
        // the sums, far less summed.
        note("weight", op_err(&x[2..], &y[2..]), 3e-5, &shape);
        let (x, y) = both(
            &mut a,
            &mut b,
            &[Op::posterior(pp, cur, oth, groups)],
            Resource::Slot(oth),
            n,
        );
        note("posterior", op_err(&x, &y), 3e-5, &shape); // exp(ℓ) as weight's
        let s: f64 = x.iter().sum();
        assert!((s - 1.0).abs() < 1e-5, "posterior sum {s}");
        // Mode 1 (the ln p shift) is exercised end to end against the f64 CPU by
        // `gpu_underflow_fallback_and_collapse`.
        let (x, y) = both(&mut a, &mut b, &[], Resource::Scalars, N_SCALARS);
        note("reduce_sum2", op_err(&x[2..4], &y[2..4]), 2e-6, &shape); // measured 4.4e-7
        let np = NormParams {
            n: n as u32,
            sum_index: slot::UPDATE_SUM_LN_P,
            guard_index: NONE,
            min_sum: 0.0,
        };
        let (x, y) = both(
            &mut a,
            &mut b,
            &[Op::normalize(np, oth, groups)],
            Resource::Slot(oth),
            n,
        );
        note("normalize", op_err(&x, &y), 3e-5, &shape); // inherits the posterior's error

        // mass_outside + reduce_sum2 against the f64 default on the same f32 density.
        let keep = Grid::new(9, 9, 5.0, 5.0, [g.center[0] + 7.0, g.center[1] - 3.0], 0.5).unwrap();
        let (hx_m, hy_m) = (0.3 * nx as f64 * 5.0, 0.25 * ny as f64 * 4.0);
        let mo = a.mass_outside_params(&keep, hx_m, hy_m);
        assert_eq!(mo, b.mass_outside_params(&keep, hx_m, hy_m));
        let ops = [
            Op::mass_outside(mo, cur, groups),
            Op::reduce_sum2(reduce(groups, slot::MASS_TOTAL)),
        ];
        let (x, y) = both(&mut a, &mut b, &ops, Resource::Scalars, N_SCALARS);
        note("mass_outside", op_err(&x[6..8], &y[6..8]), 1e-6, &shape);
        let dens = read_f32(a.engine_mut(), Resource::Slot(cur), n);
        let want = vtrn::pmf::backend::mass_outside_of(&g, &dens, &keep, hx_m, hy_m);
        let got = x[7] / x[6];
        assert!(want > 0.05 && want < 0.95, "a real cut: {want}");
        assert!(
            (got - want).abs() < 1e-5,
            "mass outside {got} vs f64 {want}"
        );

        // sum of the density.
        let sp = sum_params(n);
        let ops = [
            Op::sum(sp, cur, groups),
            Op::reduce_sum(reduce(groups, slot::SUM_BEFORE)),
        ];
        let (x, y) = both(&mut a, &mut b, &ops, Resource::Scalars, N_SCALARS);
        let k = slot::SUM_BEFORE as usize;
        note("sum", op_err(&x[k..k + 1], &y[k..k + 1]), 1e-6, &shape); // bit-identical on lavapipe

        // moments + reduce_moments (sums in cell units; exact argmax).
        let mp = moment_params(&g);
        let ops = [
            Op::moments(mp, cur, groups),
            Op::reduce_moments(reduce(groups, 0)),
        ];
        let ra = a.engine_mut().run(&ops).unwrap().moments;
        let rb = b.engine_mut().run(&ops).unwrap().moments;
        assert_eq!(ra.imax, rb.imax, "argmax");
        assert_eq!(ra.pmax, rb.pmax, "max");
        let fa = [ra.s0, ra.su, ra.sv, ra.suu, ra.suv, ra.svv, ra.border].map(|v| v as f64);
        let fb = [rb.s0, rb.su, rb.sv, rb.suu, rb.suv, rb.svv, rb.border].map(|v| v as f64);
        // First moments may be near 0 (cancellation): relative to the second moments' scale.
        let scale = fb[3].abs().max(fb[5].abs()).sqrt() * fb[0];
        let e = (0..7)
            .map(|q| {
                (fa[q] - fb[q]).abs()
                    / fb[q]
                        .abs()
                        .max(if q == 1 || q == 2 || q == 4 {
                            scale
                        } else {
                            0.0
                        })
                        .max(1e-30)
            })
            .fold(0.0, f64::max);
        note("moments", e, 1e-6, &shape); // bit-identical on lavapipe

        // Convolutions: separable taps (σ = 1.7 and 2.6 cells) and a correlated kernel.
        let kx: Vec<f32> = vtrn::pmf::kernel::gaussian_1d(1.7)
            .iter()
            .map(|v| *v as f32)
            .collect();
        let k2 = vtrn::pmf::kernel::gaussian_2d([[2.0, 1.1], [1.1, 1.5]]);
        let k2f: Vec<f32> = k2.taps.iter().map(|v| *v as f32).collect();
        let rx = kx.len() / 2;
        let tiles = |c: u32, r: u32| ((nx as u32).div_ceil(c) * (ny as u32).div_ceil(r)).min(256);
        for (name, op, taps) in [
            (
                "conv_x",
                Op::conv_x(conv(&g, rx, 0), cur, oth, tiles(WG, 1)),
                &kx,
            ),
            (
                "conv_y",
                Op::conv_y(conv(&g, rx, 0), cur, oth, tiles(CONV_Y_COLS, CONV_Y_ROWS)),
                &kx,
            ),
            (
                "conv2d",
                Op::conv2d(
                    conv(&g, k2.rx, k2.ry),
                    cur,
                    oth,
                    tiles(CONV2D_TILE, CONV2D_TILE),
                ),
                &k2f,
            ),
        ] {
            a.engine_mut().write_taps(taps).unwrap();
            b.engine_mut().write_taps(taps).unwrap();
            let (x, y) = both(&mut a, &mut b, &[op], Resource::Slot(oth), n);
            note(name, op_err(&x, &y), 1e-6, &shape);
        }

        // regrid onto a rotated, shifted grid (the largest target that fits the slot).
        let gn = Grid::new(
            nx,
            ny,
            4.0,
            3.5,
            [g.center[0] + 9.0, g.center[1] - 13.0],
            -0.3,
        )
        .unwrap();
        let rp = a.regrid_params(&gn);
        let (x, y) = both(
            &mut a,
            &mut b,
            &[Op::regrid(rp, cur, oth, groups)],
            Resource::Slot(oth),
            n,
        );
        // Interpolation: a last-bit difference in a cell coordinate moves the value by
        // that much times the local variation, so the error is relative to the 3×3
        // neighbourhood's maximum (see `assert_close_local`).
        let (_, e) = assert_close_local(&format!("op_regrid_{shape}"), &gn, &x, &y, 2e-6, 1e-7);
        note("regrid", e, 2e-6, &shape); // measured 4.1e-7
    }
    eprintln!("PARITY gpu ops vs f32 ports (max error per op): {worst:?}");
}

#[test]
fn quad_passes_leave_the_padding_of_the_last_quad_alone() {
    // The element-wise passes read and write `cells` a vec4 quad at a time; a region of
    // n cells ends inside its last quad when n is not a multiple of 4, and the cells
    // after n belong to the region (regions are 64-cell aligned) but not to the grid.
    // Fill them with values a pass would use if it did not mask them (a positive mass,
    // a valid log-likelihood 0): the sums must not see them (against the port, which
    // never visits them, and the host) and the passes that write must give them back
    // bit for bit.
    let Some(gpu) = common::gpu() else { return };
    let g = Grid::new(17, 17, 5.0, 4.0, [6000.3, 4500.7], 0.2).unwrap();
    let n = g.len();
    assert_eq!(n % 4, 1, "the last quad has 3 cells of padding");
    let (mut a, mut b, dem) = twin(&gpu, g, 7);
    let cur = a.density_slot();
    let oth = cur.other();
    let d0 = read_f32(a.engine_mut(), Resource::Slot(cur), n);
    let mut dens: Vec<f32> = d0.iter().map(|&v| v as f32).collect();
    dens.extend([0.25; 3]);
    for e in [a.engine_mut() as &mut dyn Engine, b.engine_mut()] {
        e.ensure_slot(cur, n + 3).unwrap();
        e.ensure_slot(oth, n + 3).unwrap();
        e.write_slot(cur, &dens).unwrap();
        e.write_slot(oth, &vec![0.0; n + 3]).unwrap();
    }
    let groups = 2;
    let m = measurement(a.dem_reference_m(), dem.height_at(6040.0, 4470.0), 5.1);
    let lp = a.loglik_params(&dem, &m);
    let ops = [
        Op::loglik(lp, cur, oth, groups),
        Op::reduce_max(reduce(groups, slot::MAX_LL)),
        Op::weight(weight_params(n), cur, oth, groups),
        Op::reduce_sum2(reduce(groups, slot::UPDATE_SUM)),
        Op::posterior(posterior_params(n), cur, oth, groups),
        Op::sum(sum_params(n), cur, groups),
        Op::reduce_sum(reduce(groups, slot::SUM_BEFORE)),
    ];
    let rb = a.engine_mut().run(&ops).unwrap();
    let rp = b.engine_mut().run(&ops).unwrap();
    let s = |k: u32| rb.scalars[k as usize] as f64;
    for k in [slot::UPDATE_SUM, slot::UPDATE_SUM_LN_P] {
        let want = rp.scalars[k as usize] as f64;
        assert!(
            want > 0.0 && (s(k) - want).abs() <= 3e-5 * want,
            "sum {k}: {} vs port {want}",
            s(k)
        );
    }
    let host: f64 = d0.iter().sum();
    assert!(
        (s(slot::SUM_BEFORE) - host).abs() < 1e-6,
        "sum {} vs {host}",
        s(slot::SUM_BEFORE)
    );
    let w = a
        .engine_mut()
        .read_words(Resource::Slot(cur), n + 3)
        .unwrap();
    assert_eq!(
        &w[n..],
        &[0.25f32.to_bits(); 3],
        "the density's padding changed"
    );
    let w = a
        .engine_mut()
        .read_words(Resource::Slot(oth), n + 3)
        .unwrap();
    assert_eq!(
        &w[n..],
        &[0.0f32.to_bits(); 3],
        "posterior: padding changed"
    );
    let post: Vec<f64> = w[..n].iter().map(|&b| f32::from_bits(b) as f64).collect();
    // normalize, moments and mass_outside, with a finite sentinel (a NaN would keep its
    // bits through a product): normalize divides by S0 (not 1), so a padding cell it
    // scaled would change.
    let s0 = s(slot::UPDATE_SUM);
    assert!((s0 - 1.0).abs() > 1e-3, "S0 {s0} must not be 1");
    let finite = 1234.5f32;
    let mut data: Vec<f32> = post.iter().map(|&v| v as f32).collect();
    data.extend([finite; 3]);
    a.engine_mut().write_slot(oth, &data).unwrap();
    let keep = Grid::new(9, 9, 5.0, 5.0, g.center, 0.5).unwrap();
    let mo = a.mass_outside_params(&keep, 10.0, 10.0);
    let rb = a
        .engine_mut()
        .run(&[
            Op::normalize(
                NormParams {
                    n: n as u32,
                    sum_index: slot::UPDATE_SUM,
                    guard_index: NONE,
                    min_sum: 0.0,
                },
                oth,
                groups,
            ),
            Op::moments(moment_params(&g), oth, groups),
            Op::reduce_moments(reduce(groups, 0)),
            Op::mass_outside(mo, oth, groups),
            Op::reduce_sum2(reduce(groups, slot::MASS_TOTAL)),
        ])
        .unwrap();
    let w = a
        .engine_mut()
        .read_words(Resource::Slot(oth), n + 3)
        .unwrap();
    assert_eq!(
        &w[n..],
        &[finite.to_bits(); 3],
        "normalize: padding changed"
    );
    let normed: Vec<f64> = w[..n].iter().map(|&b| f32::from_bits(b) as f64).collect();
    for (x, p) in normed.iter().zip(&post) {
        assert!(
            (x - p / s0).abs() <= 1e-6 * (p / s0).abs().max(1e-30),
            "{x} vs {}",
            p / s0
        );
    }
    let mass: f64 = normed.iter().sum();
    let mo = rb.moments;
    assert!(
        (mo.s0 as f64 - mass).abs() < 1e-5 * mass,
        "moments s0 {} vs {mass}",
        mo.s0
    );
    assert!((mo.imax as usize) < n, "argmax {} in the padding", mo.imax);
    let k = normed
        .iter()
        .enumerate()
        .fold(0, |b, (k, &v)| if v > normed[b] { k } else { b });
    assert_eq!(mo.imax as usize, k, "argmax");
    let total = rb.scalars[slot::MASS_TOTAL as usize] as f64;
    assert!(
        (total - mass).abs() < 1e-5 * mass,
        "mass_outside total {total} vs {mass}"
    );
}

// ---------------------------------------------------------------------------------
// Host logic and limits (CPU only, on the port backend; the GPU shares the code)

/// The likely cells carry almost no mass: the f32 sum `Σ p·exp(ℓ − m)` underflows
/// (1e-30 < 1e-20) and the update is redone with the shift `max(ℓ + ln p)`; the f64 CPU
/// needs no redo. Both must give the same posterior and evidence. Then a grid off the
/// map: not applied, density untouched.
fn fallback_and_collapse(b: &mut dyn Backend) {
    let dem = Arc::new(analytic_dem(|x, _| 0.5 * x, 0.0, 0.0, 2000.0, 2000.0, 10.0));
    let g = Grid::new(33, 33, 5.0, 5.0, [1000.0, 1000.0], 0.0).unwrap();
    let mut d = vec![0.0; g.len()];
    d[16 * 33 + 5] = 1.0;
    d[16 * 33 + 27] = 1e-30;
    let mut c = CpuBackend::new();
    let y = dem.height_at(g.cell_to_map(27, 16)[0], 1000.0);
    for be in [&mut c as &mut dyn Backend, &mut *b] {
        be.set_terrain(dem.clone()).unwrap();
        be.set_density(g, &d).unwrap();
    }
    let m = Measurement {
        terrain_height_m: y,
        sigma_m: 1.0,
    };
    let oc = c.update(&m).unwrap();
    let ob = b.update(&m).unwrap();
    assert!(oc.applied && ob.applied);
    assert!(
        (ob.log_evidence - oc.log_evidence).abs() < 1e-5,
        "{} vs {}",
        ob.log_evidence,
        oc.log_evidence
    );
    let (dc, db) = (c.read_density().unwrap(), b.read_density().unwrap());
    assert!((dc[16 * 33 + 27] - 1.0).abs() < 1e-12);
    assert!(
        (db[16 * 33 + 27] - 1.0).abs() < 1e-6,
        "{}",
        db[16 * 33 + 27]
    );
    assert_eq!(db.iter().filter(|v| **v > 0.0).count(), 1);
    // Off the map: skipped, nothing changed.
    let g2 = g.translated([1e4, 0.0]);
    b.set_density(g2, &vec![1.0; g2.len()]).unwrap();
    let before = b.read_density().unwrap();
    let o = b.update(&m).unwrap();
    assert!(!o.applied && o.log_evidence == f64::NEG_INFINITY);
    assert_eq!(o.max_log_likelihood, f64::NEG_INFINITY);
    assert_eq!(b.read_density().unwrap(), before);
}

#[test]
fn port_underflow_fallback_and_collapse() {
    fallback_and_collapse(&mut PortBackend::new());
}

#[test]
fn gpu_underflow_fallback_and_collapse() {
    let Some(gpu) = common::gpu() else { return };
    fallback_and_collapse(&mut gpu.backend());
}

#[test]
fn limits_refused_before_allocation_with_typed_errors() {
    // An engine with a 4 KiB binding limit (1024 f32 values: grids of at most 512
    // cells, as the density and its scratch share the binding).
    let small = PortEngine::new(gpu::EngineLimits {
        target_groups: 256,
        max_storage_binding_bytes: 4096,
        max_groups: 256,
    });
    let mut b = ShaderBackend::with_engine(small).unwrap();
    let g = Grid::new(23, 23, 1.0, 1.0, [0.0, 0.0], 0.0).unwrap();
    let e = b.set_density(g, &vec![1.0; g.len()]).unwrap_err();
    match &e {
        vtrn::Error::TooLarge { needed, limit, .. } => assert_eq!((*needed, *limit), (529, 512)),
        other => panic!("{other}"),
    }
    assert!(e.to_string().contains("4096 bytes"), "{e}");
    let e = b.regrid(g).unwrap_err();
    assert!(matches!(e, vtrn::Error::TooLarge { .. }), "{e}");
    assert_eq!(b.grid().nx, 3, "the refused grid was not adopted");
    let dem = Arc::new(analytic_dem(|_, _| 0.0, 0.0, 0.0, 400.0, 400.0, 10.0));
    let e = b.set_terrain(dem).unwrap_err();
    assert!(
        matches!(e, vtrn::Error::TooLarge { needed: 1681, .. }),
        "{e}"
    );

    // Diffusion kernels beyond the shaders' tiles.
    let mut b = PortBackend::new();
    let g = Grid::new(41, 41, 1.0, 1.0, [0.0, 0.0], 0.0).unwrap();
    b.set_density(g, &vec![1.0; g.len()]).unwrap();
    let big = [[400.0, 0.0], [0.0, 400.0]]; // σ = 20 cells: radius 120 > 64
    let e = b
        .predict([0.0, 0.0], big, DiffusionMethod::Separable)
        .unwrap_err();
    assert!(matches!(e, vtrn::Error::TooLarge { limit: 129, .. }), "{e}");
    let e = b
        .predict([0.0, 0.0], big, DiffusionMethod::Auto)
        .unwrap_err();
    assert!(
        matches!(e, vtrn::Error::TooLarge { limit: 3600, .. }),
        "{e}"
    );
    assert!(e.to_string().contains("radius 22"), "{e}");
    let corr = [[4.0, 1.0], [1.0, 3.0]];
    let e = b
        .predict([0.0, 0.0], corr, DiffusionMethod::Separable)
        .unwrap_err();
    assert!(matches!(e, vtrn::Error::Invalid { .. }), "{e}");
    // Refusals leave the grid where it was.
    assert_eq!(b.grid(), &g);
    // Fft and Direct run the 2-D kernel and agree with each other exactly.
    let d0 = random_density(&g, 5);
    let run = |m| {
        let mut b = PortBackend::new();
        b.set_density(g, &d0).unwrap();
        b.predict([0.0, 0.0], corr, m).unwrap();
        b.read_density().unwrap()
    };
    assert_eq!(run(DiffusionMethod::Fft), run(DiffusionMethod::Direct));
    assert_eq!(run(DiffusionMethod::Fft), run(DiffusionMethod::Auto));
}

#[test]
fn gpu_backends_given_one_arc_dem_share_one_upload() {
    // Every Monte Carlo run builds a new backend; the device keeps the DEMs it
    // uploaded, keyed by `Arc` identity, so the second backend binds the first's buffer.
    let Some(gpu) = common::gpu() else { return };
    let dem = terrain(77, true);
    let (mut a, mut b) = (gpu.backend(), gpu.backend());
    a.set_terrain(dem.clone()).unwrap();
    b.set_terrain(dem.clone()).unwrap();
    assert_eq!(a.engine_mut().dem_uploads(), 1);
    assert_eq!(
        b.engine_mut().dem_uploads(),
        0,
        "the second backend re-uploaded"
    );
    assert_eq!(a.dem_reference_m(), b.dem_reference_m());
    // Both compute with the same posts: bit-identical updates.
    let g = Grid::new(65, 65, 5.0, 4.0, [6000.3, 4500.7], 0.2).unwrap();
    let d0 = random_density(&g, 77);
    let m = measurement(a.dem_reference_m(), dem.height_at(6040.0, 4470.0), 5.1);
    let mut post = Vec::new();
    for be in [&mut a, &mut b] {
        be.set_density(g, &d0).unwrap();
        be.update(&m).unwrap();
        post.push(be.read_density().unwrap());
    }
    assert_eq!(post[0], post[1]);
    // Identity, not content: an equal DEM in another `Arc` is uploaded again.
    let mut c = gpu.backend();
    c.set_terrain(Arc::new((*dem).clone())).unwrap();
    assert_eq!(c.engine_mut().dem_uploads(), 1);
    // Bounded: after DEM_CACHE_ENTRIES other DEMs (kept alive) the first is evicted.
    let others: Vec<Arc<Dem>> = (0..gpu::context::DEM_CACHE_ENTRIES)
        .map(|k| terrain(200 + k as u64, false))
        .collect();
    for d in &others {
        gpu.backend().set_terrain(d.clone()).unwrap();
    }
    let mut e = gpu.backend();
    e.set_terrain(dem.clone()).unwrap();
    assert_eq!(
        e.engine_mut().dem_uploads(),
        1,
        "evicted DEMs are uploaded again"
    );
    assert!(gpu.0.dem_uploads() >= 3 + others.len() as u64);
}

#[test]
fn gpu_refuses_grids_beyond_the_storage_binding() {
    let Some(gpu) = common::gpu() else { return };
    let mut b = gpu.backend();
    let lim = gpu.0.engine_limits();
    let side = (((lim.max_grid_cells() as f64).sqrt() as usize) + 2) | 1;
    let g = Grid::new(101, 101, 5.0, 5.0, [0.0, 0.0], 0.0).unwrap();
    let d0 = random_density(&g, 2);
    b.set_density(g, &d0).unwrap();
    let huge = Grid::new(side, side, 1.0, 1.0, [0.0, 0.0], 0.0).unwrap();
    let e = b.regrid(huge).unwrap_err();
    match &e {
        vtrn::Error::TooLarge { needed, limit, .. } => {
            assert_eq!(*needed, (side * side) as u64);
            assert_eq!(*limit, lim.max_grid_cells());
        }
        other => panic!("{other}"),
    }
    let msg = e.to_string();
    assert!(
        msg.contains(&lim.max_storage_binding_bytes.to_string()),
        "{msg}"
    );
    assert!(msg.contains("max_storage_buffer_binding_size"), "{msg}");
    eprintln!("refused: {msg}");
    // Nothing changed.
    assert_eq!(b.grid(), &g);
    let d = b.read_density().unwrap();
    assert!(d.iter().zip(&d0).all(|(a, c)| (a - c).abs() < 1e-9));
}

// ---------------------------------------------------------------------------------
// Device selection and the CLI

#[test]
fn device_class_is_typed_serialised_and_displayed() {
    let all = [
        DeviceClass::Cpu,
        DeviceClass::HardwareGpu,
        DeviceClass::SoftwareGpu,
    ];
    let json: Vec<String> = all
        .iter()
        .map(|c| serde_json::to_string(c).unwrap())
        .collect();
    assert_eq!(json, ["\"cpu\"", "\"hardwaregpu\"", "\"softwaregpu\""]);
    let text: Vec<String> = all.iter().map(|c| c.to_string()).collect();
    assert_eq!(text, ["cpu", "hardware gpu", "software gpu"]);
    // Every backend reports its class, through boxes and borrows too.
    assert_eq!(CpuBackend::new().kind(), DeviceClass::Cpu);
    fn kind_of(b: impl Backend) -> DeviceClass {
        b.kind()
    }
    let mut ports = PortBackend::new();
    assert_eq!(kind_of(&mut ports), DeviceClass::Cpu);
    let boxed: Box<dyn Backend> = Box::new(CpuBackend::new());
    assert_eq!(boxed.kind(), DeviceClass::Cpu);
    let Some(gpu) = common::gpu() else { return };
    // A GPU backend is a software GPU exactly when wgpu's device type is `cpu`.
    let want = if gpu.0.report().device_type == "cpu" {
        DeviceClass::SoftwareGpu
    } else {
        DeviceClass::HardwareGpu
    };
    assert_eq!(gpu.0.device_class(), want);
    assert_eq!(gpu.backend().kind(), want);
    assert_eq!(select(BackendKind::Gpu, None).unwrap().kind(), want);
}

#[test]
fn select_honours_backend_and_adapter() {
    let cpu = select(BackendKind::Cpu, None).unwrap();
    assert!(cpu.name().starts_with("cpu"), "{}", cpu.name());
    assert_eq!(cpu.kind(), DeviceClass::Cpu);
    let Some(_gpu) = common::gpu() else {
        // No adapter: auto falls back to the CPU (with one warning line on stderr) and
        // gpu is a typed error that says so.
        let a = select(BackendKind::Auto, None).unwrap();
        assert!(a.name().starts_with("cpu"), "{}", a.name());
        assert_eq!(a.kind(), DeviceClass::Cpu);
        let e = select(BackendKind::Gpu, None).err().expect("no adapter");
        assert!(
            matches!(e, vtrn::Error::Gpu(gpu::GpuError::NoAdapter { .. })),
            "{e}"
        );
        assert!(e.to_string().contains("no GPU adapter"), "{e}");
        return;
    };
    let list = gpu::adapters();
    let first = &list[0].name;
    // Auto takes a hardware GPU when one exists, but not a software adapter
    // (device type "cpu", e.g. lavapipe), which is slower than the CPU backend;
    // naming the adapter makes auto take it. Names match case-insensitively by
    // substring.
    let auto = select(BackendKind::Auto, None).unwrap();
    let best = gpu::GpuContext::shared(None).unwrap();
    if best.device_class() == DeviceClass::SoftwareGpu {
        assert!(auto.name().starts_with("cpu"), "{}", auto.name());
        assert_eq!(auto.kind(), DeviceClass::Cpu);
    } else {
        assert_eq!(auto.kind(), DeviceClass::HardwareGpu);
        assert!(
            auto.name().starts_with("gpu") && auto.name().contains(first.as_str()),
            "{}",
            auto.name()
        );
    }
    let part: String = first.chars().take(5).collect::<String>().to_uppercase();
    let named = select(BackendKind::Auto, Some(&part)).unwrap();
    assert_eq!(named.kind(), best.device_class());
    assert!(
        named.name().starts_with("gpu") && named.name().contains(first.as_str()),
        "{}",
        named.name()
    );
    let g = select(BackendKind::Gpu, Some(&part)).unwrap();
    assert!(g.name().contains(first.as_str()));
    // No match: a typed error listing the adapters (Auto too: a named adapter is a
    // requirement).
    for kind in [BackendKind::Gpu, BackendKind::Auto] {
        let e = select(kind, Some("no-such-adapter-zz9"))
            .err()
            .expect("must fail");
        match &e {
            vtrn::Error::Gpu(gpu::GpuError::AdapterNotFound { wanted, available }) => {
                assert_eq!(wanted, "no-such-adapter-zz9");
                let names: Vec<&str> = available.iter().map(|a| a.name.as_str()).collect();
                let listed: Vec<&str> = list.iter().map(|a| a.name.as_str()).collect();
                assert_eq!(names, listed);
            }
            other => panic!("{other}"),
        }
        let m = e.to_string();
        assert!(
            m.contains("no-such-adapter-zz9") && m.contains(first.as_str()),
            "{m}"
        );
    }
    // By index, as `vtrn devices` lists them (identical GPUs share a name): index 0 is
    // the first listed; an index past the list is not found.
    let by_index = select(BackendKind::Gpu, Some("0")).unwrap();
    assert!(
        by_index.name().contains(first.as_str()),
        "{}",
        by_index.name()
    );
    let past = list.len().to_string();
    assert!(matches!(
        select(BackendKind::Gpu, Some(&past)).err(),
        Some(vtrn::Error::Gpu(gpu::GpuError::AdapterNotFound { .. }))
    ));
}

#[test]
fn devices_subcommand_lists_adapters_as_text_and_json() {
    let run = |args: &[&str]| {
        let o = common::vtrn(args);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        String::from_utf8(o.stdout).unwrap()
    };
    let json: serde_json::Value = serde_json::from_str(&run(&["devices", "--json"])).unwrap();
    let arr = json.as_array().expect("a JSON array");
    let list = gpu::adapters();
    assert_eq!(arr.len(), list.len());
    for (j, r) in arr.iter().zip(&list) {
        assert_eq!(j["name"], r.name.as_str());
        assert_eq!(j["backend"], r.backend.as_str());
        assert_eq!(
            j["max_storage_buffer_binding_size"],
            r.max_storage_buffer_binding_size
        );
        assert!(j["max_compute_workgroups_per_dimension"].as_u64().unwrap() > 0);
        assert!(j["max_compute_invocations_per_workgroup"].as_u64().unwrap() > 0);
        assert!(j["driver"].is_string() && j["device_type"].is_string());
    }
    let text = run(&["devices"]);
    if list.is_empty() {
        assert!(text.contains("no GPU adapters"), "{text}");
    } else {
        assert!(
            text.contains(&list[0].name) && text.contains("max storage buffer binding"),
            "{text}"
        );
        assert!(
            text.contains("max compute workgroups per dimension"),
            "{text}"
        );
    }
}

// ---------------------------------------------------------------------------------
// Whole flights

/// Replays `rows` on the GPU and the CPU and compares every step and the final
/// densities: means within 0.01 cell, covariances within 1e-3 relative, evidence within
/// 1e-3, mass 1, no NaN; the same grids; total variation ≤ 1e-4 at the end.
fn flight_parity(
    gpu: &common::Gpu,
    name: &str,
    dem: &Arc<Dem>,
    rows: &[vtrn::sensor_log::LogRow],
    cfg: &vtrn::pmf::FilterFile,
) {
    let t = Instant::now();
    let mut gb = gpu.backend();
    let eg = common::replay(&mut gb, dem, cfg, rows);
    let tg = t.elapsed().as_secs_f64();
    let mut cb = CpuBackend::new();
    let ec = common::replay(&mut cb, dem, cfg, rows);
    let (mut dm, mut dc, mut dev) = (0.0f64, 0.0f64, 0.0f64);
    for (k, (a, b)) in eg.iter().zip(&ec).enumerate() {
        let (ma, mb) = (&a.moments, &b.moments);
        assert!(ma
            .mean
            .iter()
            .chain(ma.cov.iter().flatten())
            .all(|v| v.is_finite()));
        assert!(
            (ma.mass - 1.0).abs() < red_tol(a.cells),
            "{name} step {k}: mass {}",
            ma.mass
        );
        assert_eq!(a.cells, b.cells, "{name} step {k}: grids diverged");
        assert_eq!(a.flags, b.flags, "{name} step {k}: flags");
        let cell = cfg.grid.spacing;
        let e = (ma.mean[0] - mb.mean[0])
            .abs()
            .max((ma.mean[1] - mb.mean[1]).abs())
            / cell;
        dm = dm.max(e);
        assert!(
            e < 0.01,
            "{name} step {k}: mean {:?} vs {:?}",
            ma.mean,
            mb.mean
        );
        let scale = mb.cov[0][0].max(mb.cov[1][1]);
        for q in 0..4 {
            let e = (ma.cov[q / 2][q % 2] - mb.cov[q / 2][q % 2]).abs() / scale;
            dc = dc.max(e);
            assert!(
                e < 1e-3,
                "{name} step {k}: cov {:?} vs {:?}",
                ma.cov,
                mb.cov
            );
        }
        if let (Some(x), Some(y)) = (a.log_evidence, b.log_evidence) {
            dev = dev.max((x - y).abs());
            assert!((x - y).abs() < 1e-3, "{name} step {k}: evidence {x} vs {y}");
        }
    }
    // Re-grids centre on the mean and (adaptive grids) space the points by the
    // posterior σ, so the final grids agree in shape, and in position and spacing to
    // the moments' precision (f32 on the GPU: 1e-6 relative).
    let (ga, gc) = (gb.grid(), cb.grid());
    assert_eq!(
        (ga.nx, ga.ny, ga.rotation_rad),
        (gc.nx, gc.ny, gc.rotation_rad)
    );
    assert!(
        (ga.dx / gc.dx - 1.0).abs() < 1e-6 && (ga.dy / gc.dy - 1.0).abs() < 1e-6,
        "spacing {} × {} vs {} × {}",
        ga.dx,
        ga.dy,
        gc.dx,
        gc.dy
    );
    assert!(
        (ga.center[0] - gc.center[0])
            .abs()
            .max((ga.center[1] - gc.center[1]).abs())
            < 0.01 * ga.dx
    );
    let (pa, pb) = (gb.read_density().unwrap(), cb.read_density().unwrap());
    assert!(pa.iter().all(|v| v.is_finite() && *v >= 0.0));
    let d = tv(&pa, &pb);
    if d > 1e-4 {
        let dir = dump(&format!("flight_{name}"), gb.grid(), &pa, &pb);
        panic!("{name}: total variation {d:e} > 1e-4; densities in {dir}");
    }
    eprintln!(
        "PARITY flight {name}: {} steps on {} cells, GPU {tg:.2} s; max mean error {dm:.1e} cell, cov {dc:.1e} rel, evidence {dev:.1e}, final TV {d:.1e}",
        rows.len(),
        gb.grid().len()
    );
}

#[test]
fn gpu_flights_match_cpu_on_planar_and_rough_terrain() {
    let Some(gpu) = common::gpu() else { return };
    let planar = Arc::new(analytic_dem(
        |x, y| 500.0 + 0.08 * x - 0.05 * y,
        0.0,
        0.0,
        8000.0,
        8000.0,
        50.0,
    ));
    let rows = fly(
        &planar,
        [3000.0, 2500.0],
        [5.0, 30.0],
        30,
        2.0,
        5.0,
        0.7,
        11,
    );
    let mut cfg = config(3030.0, 2480.0, 60.0, 2.0);
    cfg.noise.odometry_sigma = 2.0;
    flight_parity(&gpu, "planar", &planar, &rows, &cfg);
    let dem = Arc::new(analytic_dem(rough, 0.0, 0.0, 8000.0, 8000.0, 30.0));
    for seed in 0..3u64 {
        let rows = fly(
            &dem,
            [3000.0, 2000.0],
            [0.0, 30.0],
            40,
            3.0,
            5.0,
            0.7,
            100 + seed,
        );
        let cfg = config(3060.0 - 40.0 * seed as f64, 1950.0, 100.0, 5.0);
        flight_parity(&gpu, &format!("rough{seed}"), &dem, &rows, &cfg);
    }
}

#[test]
fn replay_gpu_matches_cpu_to_0_1_m() {
    // `vtrn replay --backend gpu` vs `--backend cpu` (the library path the binary
    // takes: `select` then `replay::run` then the estimate CSV), on a rough flight.
    let Some(_gpu) = common::gpu() else { return };
    let dem = Arc::new(analytic_dem(rough, 0.0, 0.0, 8000.0, 8000.0, 30.0));
    let rows = fly(&dem, [2500.0, 2000.0], [10.0, 25.0], 50, 3.0, 5.0, 0.7, 5);
    let cfg = config(2550.0, 1960.0, 100.0, 4.0);
    let csv = |kind| {
        let be = select(kind, None).unwrap();
        let est = common::replay(be, &dem, &cfg, &rows);
        vtrn::report::estimates::estimates_csv(&est, &rows, &dem)
    };
    let (g, c) = (csv(BackendKind::Gpu), csv(BackendKind::Cpu));
    let parse = |s: &str| -> Vec<[f64; 2]> {
        s.lines()
            .skip(1)
            .map(|l| {
                let f: Vec<&str> = l.split(',').collect();
                [f[1].parse().unwrap(), f[2].parse().unwrap()]
            })
            .collect()
    };
    let (pg, pc) = (parse(&g), parse(&c));
    assert_eq!(pg.len(), rows.len());
    let worst = pg
        .iter()
        .zip(&pc)
        .map(|(a, b)| (a[0] - b[0]).hypot(a[1] - b[1]))
        .fold(0.0, f64::max);
    eprintln!(
        "PARITY replay gpu vs cpu: worst estimate difference {worst:.2e} m over {} rows",
        rows.len()
    );
    assert!(worst < 0.1, "GPU and CPU replays differ by {worst} m");
}

#[test]
fn replay_binary_gpu_matches_cpu_on_real_terrain() {
    // `vtrn replay --backend gpu` gives the same estimates as `--backend cpu` on a
    // real-terrain log (Säntis, SRTM3) to 0.1 m.
    let Some(_gpu) = common::gpu() else {
        return;
    };
    let Some(hgt) = common::data_file("N47E009.hgt") else {
        return;
    };
    let dem = vtrn::terrain::io::open(&hgt).unwrap();
    let f = *dem.frame().unwrap();
    let (x0, y0) = f.to_local(47.23, 9.34);
    let rows = fly(&dem, [x0, y0], [5.0, 30.0], 60, 3.0, 5.0, 0.7, 123);
    let dir = common::scratch("replay_gpu_cpu");
    let log = dir.join("log.csv");
    vtrn::sensor_log::write(&log, &rows).unwrap();
    let cfg = dir.join("filter.toml");
    std::fs::write(
        &cfg,
        "[prior]\nlat = 47.2303\nlon = 9.3405\nsigma_x = 80.0\nsigma_y = 80.0\n[grid]\nspacing = 5.0\n",
    )
    .unwrap();
    let run = |backend: &str| {
        let out = dir.join(format!("est_{backend}.csv"));
        let o = common::vtrn_replay(backend, &hgt, &log, &cfg, &out);
        assert!(
            o.status.success(),
            "{backend}: {}",
            String::from_utf8_lossy(&o.stderr)
        );
        std::fs::read_to_string(out)
            .unwrap()
            .lines()
            .skip(1)
            .map(|l| {
                let v: Vec<f64> = l.split(',').take(3).map(|x| x.parse().unwrap()).collect();
                (v[1], v[2])
            })
            .collect::<Vec<_>>()
    };
    let (c, g) = (run("cpu"), run("gpu"));
    assert_eq!(c.len(), rows.len());
    let worst = c
        .iter()
        .zip(&g)
        .map(|(a, b)| (a.0 - b.0).hypot(a.1 - b.1))
        .fold(0.0, f64::max);
    eprintln!("Säntis replay, GPU vs CPU: largest estimate difference {worst:.2e} m");
    assert!(worst < 0.1, "GPU and CPU estimates differ by {worst} m");
}

/// A steady step's inputs over `dem`: a VO-like correlated covariance and a reading.
fn steady_step(dem: &Dem, t: f64) -> filter::Step {
    filter::Step {
        t,
        shift: [10.0, 5.0],
        q: Some([[4.0, 1.5], [1.5, 3.0]]),
        terrain_height_m: Some(dem.height_at(3000.0 + 10.0 * t, 3000.0 + 5.0 * t)),
    }
}

/// Round trips of `f` between two snapshots.
fn delta(a: gpu::Transfers, b: gpu::Transfers) -> (u64, u64, u64) {
    (
        b.submissions - a.submissions,
        b.waits - a.waits,
        b.bytes_read - a.bytes_read,
    )
}

#[test]
fn round_trips_per_step_are_pinned() {
    // Submissions, waits and bytes read back in one steady filter step (predict with a
    // correlated VO-like covariance, update, estimate, no re-grid), pinned exactly so
    // that a change adding a submission, a wait or a read-back fails here.
    // The filter driver runs a GPU step through `Backend::run_step` (the backend
    // prefers the fused step): 1 / 1 / 68 bytes. Stage by stage it would be predict 1,
    // update 1 (with the posterior's moments, so estimate is free) = 2 / 2 / 136. No
    // bind group is built in a steady step: they are cached per buffer set.
    let Some(gpu) = common::gpu() else { return };
    let dem = Arc::new(analytic_dem(rough, 0.0, 0.0, 6000.0, 6000.0, 30.0));
    let cfg = config(3000.0, 3000.0, 40.0, 5.0);
    let mut f = common::new_filter(gpu.backend(), dem.clone(), &cfg, [3000.0, 3000.0]);
    f.step(&steady_step(&dem, 0.0)).unwrap();
    f.step(&steady_step(&dem, 1.0)).unwrap();
    let before = f.backend_mut().engine_mut().transfers();
    let built = f.backend_mut().engine_mut().bind_groups_built();
    let e = f.step(&steady_step(&dem, 2.0)).unwrap();
    let after = f.backend_mut().engine_mut().transfers();
    assert!(
        !e.flags.contains(vtrn::pmf::Flags::REGRIDDED),
        "{}",
        e.flags
    );
    let (subs, waits, bytes) = delta(before, after);
    println!("one driver step: {subs} submissions, {waits} waits, {bytes} bytes read back");
    assert_eq!(
        (subs, waits, bytes),
        (1, 1, 68),
        "driver step round trips (submissions, waits, bytes)"
    );
    assert_eq!(
        f.backend_mut().engine_mut().bind_groups_built(),
        built,
        "a steady step builds no bind group"
    );

    // The fused step on a backend in the same state as the filter's.
    let mut b = gpu.backend();
    let g = *f.backend_mut().grid();
    let d = f.backend_mut().read_density().unwrap();
    b.set_terrain(dem.clone()).unwrap();
    b.set_density(g, &d).unwrap();
    b.estimate().unwrap();
    let s = steady_step(&dem, 3.0);
    let pred = Prediction {
        shift: s.shift,
        q: s.q.unwrap(),
        method: DiffusionMethod::Auto,
    };
    let meas = Measurement {
        terrain_height_m: s.terrain_height_m.unwrap(),
        sigma_m: 5.0,
    };
    b.run_step(Some(&pred), Some(&meas)).unwrap();
    let t0 = b.engine_mut().transfers();
    let built = b.engine_mut().bind_groups_built();
    let out = b.run_step(Some(&pred), Some(&meas)).unwrap();
    let (subs, waits, bytes) = delta(t0, b.engine_mut().transfers());
    println!("one fused step: {subs} submissions, {waits} waits, {bytes} bytes read back");
    assert_eq!((subs, waits, bytes), (1, 1, 68), "fused step round trips");
    assert_eq!(b.engine_mut().bind_groups_built(), built);
    assert!(out.update.unwrap().applied && out.lost.unwrap() >= 0.0);
    // Estimating again right after costs nothing.
    let t1 = b.engine_mut().transfers();
    assert_eq!(b.estimate().unwrap(), out.moments);
    assert_eq!(
        b.engine_mut().transfers(),
        t1,
        "estimate after a step is free"
    );

    // The re-grid's cut check reads back 68 bytes, not the density.
    let keep = Grid::new(9, 9, 5.0, 5.0, out.moments.mean, 0.0).unwrap();
    let t2 = b.engine_mut().transfers();
    let cut = b.mass_outside(&keep, 30.0, 30.0).unwrap();
    let (subs, waits, bytes) = delta(t2, b.engine_mut().transfers());
    assert_eq!((subs, waits, bytes), (1, 1, 68), "mass_outside round trips");
    let dd = b.read_density().unwrap();
    let want = vtrn::pmf::backend::mass_outside_of(b.grid(), &dd, &keep, 30.0, 30.0);
    assert!((cut - want).abs() < 1e-5, "mass outside {cut} vs {want}");
}

/// `run_step` (one submission on the GPU) gives what the three stage calls give, on
/// twin backends from the same state, over several steps with and without readings,
/// with zero and correlated diffusion.
fn run_step_equals_stages(mut a: impl Backend, mut b: impl Backend, exact: bool) {
    let dem = Arc::new(analytic_dem(rough, 0.0, 0.0, 6000.0, 6000.0, 30.0));
    let g = Grid::new(61, 45, 5.0, 5.0, [3000.0, 3000.0], 0.1).unwrap();
    let d = random_density(&g, 7);
    for be in [&mut a as &mut dyn Backend, &mut b] {
        be.set_terrain(dem.clone()).unwrap();
        be.set_density(g, &d).unwrap();
    }
    for t in 0..6 {
        let s = steady_step(&dem, t as f64);
        let q = if t == 2 { [[0.0; 2]; 2] } else { s.q.unwrap() };
        let pred = Prediction {
            shift: s.shift,
            q,
            method: DiffusionMethod::Auto,
        };
        let meas = Measurement {
            terrain_height_m: s.terrain_height_m.unwrap(),
            sigma_m: 5.0,
        };
        let meas = (t != 3).then_some(meas);
        let p = (t != 0).then_some(pred);
        let x = a.run_step(p.as_ref(), meas.as_ref()).unwrap();
        let lost = p.map(|p| b.predict(p.shift, p.q, p.method).unwrap());
        let update = meas.map(|m| b.update(&m).unwrap());
        let m = b.estimate().unwrap();
        if exact {
            assert_eq!((x.lost, x.update, x.moments), (lost, update, m), "step {t}");
        } else {
            let (xm, mm) = (x.moments, m);
            assert!((xm.mean[0] - mm.mean[0]).hypot(xm.mean[1] - mm.mean[1]) < 1e-3);
            assert_eq!(x.update.map(|u| u.applied), update.map(|u| u.applied));
        }
    }
}

#[test]
fn port_run_step_equals_stages() {
    run_step_equals_stages(PortBackend::new(), PortBackend::new(), true);
    run_step_equals_stages(PortBackend::new(), CpuBackend::new(), false);
}

#[test]
fn gpu_run_step_equals_stages() {
    let Some(gpu) = common::gpu() else { return };
    run_step_equals_stages(gpu.backend(), gpu.backend(), true);
}

#[test]
fn workgroup_targets_follow_the_device() {
    // Thousands of groups on a hardware GPU, a few hundred on a software adapter,
    // never beyond the adapter's per-dimension limit (grid-stride loops do the rest).
    use gpu::{target_groups, HARDWARE_TARGET_GROUPS, SOFTWARE_TARGET_GROUPS};
    assert_eq!(
        target_groups(DeviceClass::HardwareGpu, 65_535),
        HARDWARE_TARGET_GROUPS
    );
    const { assert!(HARDWARE_TARGET_GROUPS >= 2048) };
    assert_eq!(target_groups(DeviceClass::HardwareGpu, 1000), 1000);
    assert_eq!(
        target_groups(DeviceClass::SoftwareGpu, 65_535),
        SOFTWARE_TARGET_GROUPS
    );
    assert_eq!(target_groups(DeviceClass::SoftwareGpu, 0), 1);
    // A 4096² grid on a GPU: one group per 256 cells would be 65 536 groups, over the
    // limit; the backend dispatches the target and loops.
    let mut b = ShaderBackend::with_engine(PortEngine::new(gpu::EngineLimits {
        max_storage_binding_bytes: 128 << 20,
        max_groups: 65_535,
        target_groups: target_groups(DeviceClass::HardwareGpu, 65_535),
    }))
    .unwrap();
    let g = Grid::new(301, 301, 5.0, 5.0, [0.0, 0.0], 0.0).unwrap();
    b.set_density(g, &vec![1.0; g.len()]).unwrap();
    let m = b.estimate().unwrap();
    assert!(m.mean[0].abs() < 1e-3 && (m.mass - 1.0).abs() < 1e-5);
}

#[test]
fn ops_out_of_range_are_refused_before_dispatch() {
    // The shaders run without runtime bounds checks; an op whose indices could leave
    // its buffers is a typed error from either engine, never a dispatch.
    let mut b = PortBackend::new();
    let g = Grid::new(9, 9, 1.0, 1.0, [0.0, 0.0], 0.0).unwrap();
    b.set_density(g, &vec![1.0; 81]).unwrap();
    let cur = b.density_slot();
    let sum = |n: u32| SumParams {
        n,
        _pad0: 0,
        _pad1: 0,
        _pad2: 0,
    };
    // The port's slots hold whole quads (81 → 84 cells), as the element-wise passes
    // read them.
    let bad = [
        Op::sum(sum(85), cur, 1),
        Op::reduce_sum(reduce(1, N_SCALARS as u32)),
        Op::reduce_sum2(reduce(1, N_SCALARS as u32 - 1)),
        Op::reduce_moments(reduce(1, 1)),
        Op::conv_x(conv(&g, 65, 0), cur, cur.other(), 1),
        Op::conv2d(conv(&g, 30, 30), cur, cur.other(), 1),
    ];
    for op in bad {
        let e = b.engine_mut().run(&[op]).unwrap_err().to_string();
        assert!(e.contains("bounds checks"), "{e}");
    }
    assert!(b.engine_mut().run(&[Op::sum(sum(84), cur, 1)]).is_ok());
    // A quad pass needs whole quads: 81 cells read 84, so a slot of exactly 81 (which
    // neither engine makes) is refused, one of 84 is not.
    let caps = |slot: usize| Capacities {
        slots: [slot, slot],
        dem: 4,
        taps: 0,
        partial_groups: 1,
    };
    let e = check_in_range(&Op::sum(sum(81), cur, 1), &caps(81)).unwrap_err();
    assert!(e.to_string().contains("84 cells in a slot of 81"), "{e}");
    assert!(check_in_range(&Op::sum(sum(81), cur, 1), &caps(84)).is_ok());
    if let Some(gpu) = common::gpu() {
        let mut a = gpu.backend();
        a.set_density(g, &vec![1.0; 81]).unwrap();
        let cur = a.density_slot();
        let e = a
            .engine_mut()
            .run(&[Op::sum(sum(1 << 20), cur, 1)])
            .unwrap_err();
        assert!(e.to_string().contains("bounds checks"), "{e}");
    }
}
