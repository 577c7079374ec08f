//! GPU backend tests: naga validation of every shader (CPU only), the reference
//! backend (the shaders' f32 CPU ports) against the f64 CPU backend (CPU only), and,
//! when an adapter exists (see `common::gpu`), the parity suite: per op against the
//! f32 ports, per stage against the f64 CPU backend fed the same f32-rounded inputs,
//! and whole flights.
//!
//! Tolerances (each stated where it is used, with its justification) are measured
//! maxima on lavapipe with a margin of roughly 3-10×.

use crate::common;
use crate::pmf::{analytic_dem, config, fly, rough};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::sync::Arc;
use std::time::Instant;
use vtrn::pmf::backend::cpu::CpuBackend;
use vtrn::pmf::backend::gpu::engine::{Engine, Op, Res, Slot};
use vtrn::pmf::backend::gpu::params::*;
use vtrn::pmf::backend::gpu::shaders::Shader;
use vtrn::pmf::backend::gpu::{self, F32Backend, ReferenceBackend, ReferenceEngine};
use vtrn::pmf::backend::{select, BackendKind, Measurement};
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

fn read_f32(e: &mut impl Engine, r: Res, n: usize) -> Vec<f64> {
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
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("shaders");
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
        let _ = info;
        assert_eq!(module.entry_points.len(), 1, "{}", sh.name());
        let ep = &module.entry_points[0];
        assert_eq!(ep.name, "main");
        assert_eq!(ep.stage, naga::ShaderStage::Compute);
        assert_eq!(ep.workgroup_size, [WG, 1, 1], "{}", sh.name());
        // Bindings: exactly those the host declares, and the uniform has the size of
        // its Rust copy ("keep in sync").
        let mut bindings: Vec<(u32, &naga::GlobalVariable)> = module
            .global_variables
            .iter()
            .filter_map(|(_, v)| v.binding.as_ref().map(|b| (b.binding, v)))
            .collect();
        bindings.sort_by_key(|b| b.0);
        assert_eq!(bindings.len(), sh.bindings().len(), "{}", sh.name());
        let uniform = bindings[0].1;
        assert_eq!(uniform.space, naga::AddressSpace::Uniform, "{}", sh.name());
        let size = module.types[uniform.ty].inner.size(module.to_ctx());
        let rust = match sh {
            Shader::Loglik => std::mem::size_of::<LoglikParams>(),
            Shader::Weight => std::mem::size_of::<WeightParams>(),
            Shader::ReduceMax | Shader::ReduceSum | Shader::ReduceMoments => {
                std::mem::size_of::<ReduceParams>()
            }
            Shader::Sum => std::mem::size_of::<SumParams>(),
            Shader::Normalize => std::mem::size_of::<NormParams>(),
            Shader::Moments => std::mem::size_of::<MomentParams>(),
            Shader::ConvX | Shader::ConvY | Shader::Conv2d => std::mem::size_of::<ConvParams>(),
            Shader::Regrid => std::mem::size_of::<RegridParams>(),
        };
        assert_eq!(size as usize, rust, "{}: uniform size", sh.name());
        for (k, (b, v)) in bindings.iter().enumerate() {
            assert_eq!(*b as usize, k);
            let want = match sh.bindings()[k] {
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
