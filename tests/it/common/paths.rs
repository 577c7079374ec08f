//! Where the tests find things: the crate root, the `vtrn` binary, the real DEMs (with
//! the skip/require policy when they are absent), scratch folders, and paths as
//! command-line text.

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
/// (relative to the crate root); an empty `VTRN_DATA_DIR` counts as unset, as in vtrn.
pub fn data_dir() -> PathBuf {
    match std::env::var_os("VTRN_DATA_DIR").filter(|d| !d.is_empty()) {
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
