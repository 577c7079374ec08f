//! Shared fixtures: where the real DEMs live and the skip/require policy.
#![allow(dead_code)]

use std::path::PathBuf;

/// A path the build compiled in, unless the environment variable `var` names another:
/// a test binary built on one machine and run from a copy of the checkout elsewhere (a
/// device machine without network, `benches/gpu_device.sh`) points these at its copy.
fn relocatable(var: &str, built: &str) -> PathBuf {
    std::env::var_os(var).map_or_else(|| PathBuf::from(built), PathBuf::from)
}

/// The crate root: `VTRN_TEST_ROOT`, default the one the tests were built in.
pub fn root() -> PathBuf {
    relocatable("VTRN_TEST_ROOT", env!("CARGO_MANIFEST_DIR"))
}

/// The `vtrn` binary the CLI tests run: `VTRN_TEST_VTRN`, default the one built with
/// the tests.
pub fn vtrn_bin() -> PathBuf {
    relocatable("VTRN_TEST_VTRN", env!("CARGO_BIN_EXE_vtrn"))
}

/// Directory of the real DEM files: `VTRN_DATA_DIR`, default `../shared/data`
/// (relative to the crate root).
pub fn data_dir() -> PathBuf {
    match std::env::var_os("VTRN_DATA_DIR") {
        Some(d) => {
            let p = PathBuf::from(d);
            if p.is_absolute() {
                p
            } else {
                root().join(p)
            }
        }
        None => root().join("../shared/data"),
    }
}

/// The path of a real data file, or `None` (with a printed reason) when it is absent
/// and `VTRN_REQUIRE_DATA` is unset. Panics (fails the test) when it is absent and
/// `VTRN_REQUIRE_DATA=1`.
pub fn data_file(name: &str) -> Option<PathBuf> {
    let p = data_dir().join(name);
    if p.is_file() {
        return Some(p);
    }
    if std::env::var("VTRN_REQUIRE_DATA").as_deref() == Ok("1") {
        panic!(
            "VTRN_REQUIRE_DATA=1 but {} is missing (set VTRN_DATA_DIR)",
            p.display()
        );
    }
    eprintln!(
        "SKIP: {} not found (set VTRN_DATA_DIR to the shared data folder)",
        p.display()
    );
    None
}

/// A tiny portable PRNG (SplitMix64) so the random points are the same everywhere.
pub struct SplitMix(pub u64);
impl SplitMix {
    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }
    /// Uniform in [a, b).
    pub fn uniform(&mut self, a: f64, b: f64) -> f64 {
        a + (b - a) * (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64
    }
    pub fn below(&mut self, n: usize) -> usize {
        (self.next_u64() % n.max(1) as u64) as usize
    }
}

/// A path as `&str`, for command-line arguments.
pub fn s(p: &std::path::Path) -> &str {
    p.to_str().expect("UTF-8 path")
}

/// A fresh scratch directory under the target directory, unique per test name.
pub fn scratch(name: &str) -> PathBuf {
    let p = relocatable("VTRN_TEST_TMP", env!("CARGO_TARGET_TMPDIR")).join(name);
    let _ = std::fs::remove_dir_all(&p);
    std::fs::create_dir_all(&p).expect("create scratch dir");
    p
}

/// The shared GPU device of this test process, as a backend factory.
pub struct Gpu(pub std::sync::Arc<vtrn::pmf::backend::gpu::GpuContext>);

impl Gpu {
    /// A fresh GPU backend (own buffers) on the shared device.
    pub fn backend(&self) -> vtrn::pmf::backend::gpu::GpuBackend {
        vtrn::pmf::backend::gpu::GpuBackend::new(self.0.clone()).expect("GPU backend")
    }
}

/// The shared GPU backend factory (one device per test process, created on first use
/// and shared by every test), or `None` with a printed `SKIP:` reason when no adapter
/// exists. Panics (fails the test) when no adapter exists and `VTRN_REQUIRE_GPU=1`.
/// An adapter that exists but fails to create a device always fails the test.
pub fn gpu() -> Option<Gpu> {
    use vtrn::pmf::backend::gpu;
    if gpu::adapters().is_empty() {
        if std::env::var("VTRN_REQUIRE_GPU").as_deref() == Ok("1") {
            panic!(
                "VTRN_REQUIRE_GPU=1 but no GPU adapter exists (for lavapipe: WGPU_BACKEND=vulkan VK_DRIVER_FILES=/usr/share/vulkan/icd.d/lvp_icd.x86_64.json)"
            );
        }
        eprintln!("SKIP: no GPU adapter (set VTRN_REQUIRE_GPU=1 to make this a failure)");
        return None;
    }
    Some(Gpu(
        gpu::GpuContext::shared(None).expect("an adapter exists, so its device must work")
    ))
}

/// Parses a small comma-separated file with a header row into one map per row (column
/// name → text); no quoting (the test outputs have none).
pub fn read_csv(p: &std::path::Path) -> Vec<std::collections::HashMap<String, String>> {
    let text = std::fs::read_to_string(p).unwrap();
    let mut lines = text.lines();
    let head: Vec<String> = lines.next().unwrap().split(',').map(String::from).collect();
    lines
        .map(|l| {
            head.iter()
                .cloned()
                .zip(l.split(',').map(String::from))
                .collect()
        })
        .collect()
}
