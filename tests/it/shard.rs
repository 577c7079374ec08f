//! Sharded Monte Carlo: `vtrn montecarlo --shard K/N` and `vtrn montecarlo merge` give
//! the single-process outputs byte for byte for any N and shard order, refuse shards
//! that do not belong together, and a shard killed half-way leaves nothing a merge
//! accepts.

use crate::common::{s, scratch, stderr, vtrn, vtrn_bin};
use ::vtrn::report::montecarlo::OUTPUT_FILES;
use std::path::{Path, PathBuf};

/// A 20 s paper-rough flight (fast runs) written into `dir`, with the altimeter noise
/// `altimeter_sigma` (m, 5 as built in).
fn short_scenario(dir: &Path, altimeter_sigma: &str) -> PathBuf {
    let p = dir.join("short.toml");
    let text = ::vtrn::sim::scenario::BUILTIN[0]
        .1
        .replace("duration_s = 120.0", "duration_s = 20.0")
        .replace("sigma_m = 5.0", &format!("sigma_m = {altimeter_sigma}"));
    std::fs::write(&p, text).unwrap();
    p
}

/// `vtrn montecarlo SCN --runs R --seed SEED --backend cpu [--shard K/N] --out OUT`,
/// asserting success.
fn mc(scn: &Path, runs: usize, seed: u64, shard: Option<&str>, out: &Path) {
    let (r, sd) = (runs.to_string(), seed.to_string());
    let mut args = vec!["montecarlo", s(scn), "--runs", &r, "--seed", &sd];
    args.extend(["--backend", "cpu", "--jobs", "2", "--out", s(out)]);
    if let Some(k) = shard {
        args.extend(["--shard", k]);
    }
    let o = vtrn(&args);
    assert!(o.status.success(), "{args:?}: {}", stderr(&o));
}

/// `vtrn montecarlo merge DIRS… --out OUT`.
fn merge(dirs: &[PathBuf], out: &Path) -> std::process::Output {
    let mut args = vec!["montecarlo", "merge"];
    args.extend(dirs.iter().map(|d| s(d)));
    args.extend(["--out", s(out)]);
    vtrn(&args)
}

fn assert_same_outputs(a: &Path, b: &Path) {
    for f in OUTPUT_FILES {
        let (x, y) = (
            std::fs::read(a.join(f)).unwrap(),
            std::fs::read(b.join(f)).unwrap(),
        );
        assert!(
            x == y,
            "{f} differs between {} and {}",
            a.display(),
            b.display()
        );
    }
}

#[test]
fn merged_shards_equal_the_single_process_run() {
    let dir = scratch("shard_exact");
    let scn = short_scenario(&dir, "5.0");
    let runs = 9;
    mc(&scn, runs, 4, None, &dir.join("whole"));
    for n in [1usize, 2, 7] {
        let shards: Vec<PathBuf> = (1..=n)
            .map(|k| {
                let d = dir.join(format!("n{n}/shard-{k}"));
                mc(&scn, runs, 4, Some(&format!("{k}/{n}")), &d);
                d
            })
            .collect();
        // In order, reversed and rotated: the same bytes.
        let mut reversed = shards.clone();
        reversed.reverse();
        let mut rotated = shards.clone();
        rotated.rotate_left(n / 2);
        for (tag, order) in [("in", &shards), ("rev", &reversed), ("rot", &rotated)] {
            let out = dir.join(format!("merged-{n}-{tag}"));
            let o = merge(order, &out);
            assert!(o.status.success(), "N={n} {tag}: {}", stderr(&o));
            assert_same_outputs(&dir.join("whole"), &out);
        }
    }
    // The summary is a real one (the merge did not write an empty study).
    let j: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.join("merged-7-rot/summary.json")).unwrap())
            .unwrap();
    assert_eq!(j["runs"], runs);
    assert!(j["methods"]["trn"]["rms_m"].as_f64().unwrap() > 0.0);
}

/// Runs the 3 shards of a 6-run study into `dir/base/{1,2,3}`.
fn three_shards(dir: &Path, scn: &Path, seed: u64, tag: &str) -> Vec<PathBuf> {
    (1..=3)
        .map(|k| {
            let d = dir.join(format!("{tag}/{k}"));
            mc(scn, 6, seed, Some(&format!("{k}/3")), &d);
            d
        })
        .collect()
}

fn refused(dirs: &[PathBuf], out: &Path, names: &Path, says: &str) {
    let o = merge(dirs, out);
    let e = stderr(&o);
    assert!(!o.status.success(), "merge of {dirs:?} was accepted");
    assert!(e.contains(s(names)) && e.contains(says), "{e}");
    assert!(!out.join("summary.json").exists(), "{e}");
}

#[test]
fn merge_refuses_shards_that_do_not_belong_together() {
    let dir = scratch("shard_refuse");
    let scn = short_scenario(&dir, "5.0");
    let a = three_shards(&dir, &scn, 1, "a");
    let other_seed = three_shards(&dir, &scn, 2, "seed2");
    let other_dir = dir.join("other");
    std::fs::create_dir_all(&other_dir).unwrap();
    let scn2 = short_scenario(&other_dir, "2.0");
    let other_scn = three_shards(&dir, &scn2, 1, "scn2");
    let out = dir.join("out");
    // Another seed, another scenario: named, with what differs.
    refused(
        &[a[0].clone(), a[1].clone(), other_seed[2].clone()],
        &out,
        &other_seed[2],
        "seed",
    );
    refused(
        &[a[0].clone(), other_scn[1].clone(), a[2].clone()],
        &out,
        &other_scn[1],
        "scenario",
    );
    // A shard missing, or one given twice.
    refused(
        &[a[0].clone(), a[2].clone()],
        &out,
        &a[2],
        "leave out runs 2..4",
    );
    refused(
        &[a[0].clone(), a[1].clone(), a[1].clone(), a[2].clone()],
        &out,
        &a[1],
        "overlap",
    );
    // Another build (as a rebuilt vtrn would write it).
    let hp = a[1].join("shard.json");
    let header = std::fs::read_to_string(&hp).unwrap();
    let mut j: serde_json::Value = serde_json::from_str(&header).unwrap();
    j["build"] = "0123456789abcdef".into();
    std::fs::write(&hp, serde_json::to_string(&j).unwrap()).unwrap();
    refused(&a, &out, &a[1], "build");
    std::fs::write(&hp, &header).unwrap();
    // Damaged data: one byte changed, or cut short.
    let bp = a[2].join("runs.bin");
    let bytes = std::fs::read(&bp).unwrap();
    let mut bad = bytes.clone();
    bad[100] ^= 1;
    std::fs::write(&bp, &bad).unwrap();
    refused(&a, &out, &bp, "hash");
    std::fs::write(&bp, &bytes[..bytes.len() / 2]).unwrap();
    refused(&a, &out, &bp, "bytes");
    std::fs::write(&bp, &bytes).unwrap();
    assert!(merge(&a, &out).status.success());
    // A shard's --out that holds other files is not replaced.
    std::fs::write(dir.join("out/keep.txt"), "x").unwrap();
    let o = vtrn(
        &["montecarlo", s(&scn), "--runs", "6", "--backend", "cpu"]
            .into_iter()
            .chain(["--shard", "1/3", "--out", s(&out)])
            .collect::<Vec<_>>(),
    );
    assert!(!o.status.success() && stderr(&o).contains("not a shard directory"));
    assert!(out.join("keep.txt").exists() && out.join("summary.json").exists());
}

#[test]
fn a_killed_shard_leaves_nothing_a_merge_accepts_and_a_rerun_is_identical() {
    let dir = scratch("shard_kill");
    let scn = short_scenario(&dir, "5.0");
    let shard = dir.join("shards/1");
    // A shard far longer than the wait, killed while it runs.
    let mut child = std::process::Command::new(vtrn_bin())
        .args(["montecarlo", s(&scn), "--runs", "4000", "--backend", "cpu"])
        .args(["--shard", "1/2", "--out", s(&shard)])
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    std::thread::sleep(std::time::Duration::from_millis(700));
    assert!(
        child.try_wait().unwrap().is_none(),
        "the shard ended before it was killed"
    );
    child.kill().unwrap();
    child.wait().unwrap();
    assert!(!shard.exists(), "a killed shard left {}", shard.display());
    let o = merge(std::slice::from_ref(&shard), &dir.join("out"));
    assert!(
        !o.status.success() && stderr(&o).contains("shard.json"),
        "{}",
        stderr(&o)
    );
    // A half-written shard (data, no header) is refused too.
    std::fs::create_dir_all(&shard).unwrap();
    std::fs::write(shard.join("runs.bin"), [0u8; 64]).unwrap();
    assert!(!merge(std::slice::from_ref(&shard), &dir.join("out"))
        .status
        .success());
    // The rerun (over the half-written directory) gives the bytes of a clean run.
    mc(&scn, 8, 1, Some("1/2"), &shard);
    mc(&scn, 8, 1, Some("1/2"), &dir.join("clean"));
    for f in ["shard.json", "runs.bin"] {
        assert_eq!(
            std::fs::read(shard.join(f)).unwrap(),
            std::fs::read(dir.join("clean").join(f)).unwrap(),
            "{f}"
        );
    }
    let left: Vec<_> = std::fs::read_dir(dir.join("shards")).unwrap().collect();
    assert_eq!(left.len(), 1, "temporary directories left: {left:?}");
}

/// The tiny study of the engine test: paper-rough's 20 s flight, 2 × 2 cells of 6 runs,
/// 3 shards each.
fn tiny_study(dir: &Path) -> PathBuf {
    short_scenario(dir, "5.0");
    let p = dir.join("tiny.toml");
    let text = "name = \"tiny\"\nscenario = \"short.toml\"\nruns = 6\nseed = 2\nshards = 3\n\
        late_from_s = 10.0\nover_m = 20.0\n\n[[axis]]\nname = \"altimeter_sigma_m\"\n\
        keys = [\"altimeter.sigma_m\", \"filter.noise.altimeter_sigma\"]\nvalues = [2.0, 5.0]\n\n\
        [[axis]]\nname = \"prior_sigma_m\"\nkeys = [\"filter.prior.sigma_x\", \"filter.prior.sigma_y\"]\n\
        values = [50, 100]\n";
    std::fs::write(&p, text).unwrap();
    p
}

/// The files of a merged sweep, relative to its directory, in path order.
fn sweep_files(d: &Path) -> Vec<PathBuf> {
    let mut out = vec![PathBuf::from("sweep.csv")];
    for e in std::fs::read_dir(d).unwrap() {
        let p = e.unwrap().path();
        if p.extension().is_some_and(|x| x == "svg") {
            out.push(p.strip_prefix(d).unwrap().to_path_buf());
        }
    }
    for i in 0..4 {
        out.extend(
            OUTPUT_FILES
                .iter()
                .map(|f| PathBuf::from(format!("cells/cell-{i}/{f}"))),
        );
    }
    out.sort();
    out
}

#[test]
fn a_sweep_through_dask_equals_the_single_process_sweep() {
    let have = std::process::Command::new("python3")
        .args(["-c", "import dask.distributed"])
        .output()
        .is_ok_and(|o| o.status.success());
    if !have {
        assert!(
            std::env::var_os("VTRN_REQUIRE_DASK").is_none(),
            "VTRN_REQUIRE_DASK is set but python3 cannot import dask.distributed \
             (pip install dask distributed)"
        );
        eprintln!(
            "skipped: python3 cannot import dask.distributed (pip install dask distributed; \
             VTRN_REQUIRE_DASK=1 makes this a failure)"
        );
        return;
    }
    let dir = scratch("shard_dask");
    let study = tiny_study(&dir);
    let single = dir.join("single");
    let o = vtrn(&["sweep", s(&study), "--backend", "cpu", "--out", s(&single)]);
    assert!(o.status.success(), "{}", stderr(&o));
    let started = std::time::Instant::now();
    let script = crate::common::root().join("scripts/sweep_dask.py");
    let engine = dir.join("dask");
    let o = std::process::Command::new("python3")
        .arg(&script)
        .args([
            s(&study),
            "--out",
            s(&engine),
            "--workers",
            "2",
            "--fail-first",
            "1",
        ])
        .args([
            "--vtrn",
            s(&vtrn_bin()),
            "--",
            "--backend",
            "cpu",
            "--jobs",
            "1",
        ])
        .output()
        .unwrap();
    let said = String::from_utf8_lossy(&o.stdout);
    assert!(o.status.success(), "{said}\n{}", stderr(&o));
    eprintln!(
        "dask: {said} ({:.1} s with the merge)",
        started.elapsed().as_secs_f64()
    );
    assert!(said.contains("12 shards"), "{said}");
    // The first shard's first try was killed and retried.
    assert!(engine.join("shards/.killed-0").exists());
    let merged = engine.join("merged");
    let files = sweep_files(&single);
    assert_eq!(files, sweep_files(&merged));
    assert!(files.len() >= 1 + 2 + 4 * OUTPUT_FILES.len(), "{files:?}");
    for f in &files {
        let (a, b) = (single.join(f), merged.join(f));
        assert!(
            std::fs::read(&a).unwrap() == std::fs::read(&b).unwrap(),
            "{} differs",
            f.display()
        );
    }
    let table = std::fs::read_to_string(single.join("sweep.csv")).unwrap();
    assert_eq!(table.lines().count(), 5, "{table}");
    // Without a cell's shards the sweep merge refuses, naming the cell.
    std::fs::remove_dir_all(engine.join("shards/cell-3")).unwrap();
    let o = vtrn(&[
        "sweep",
        "merge",
        s(&engine.join("shards")),
        "--out",
        s(&dir.join("m2")),
    ]);
    assert!(
        !o.status.success() && stderr(&o).contains("cells 3 of 4"),
        "{}",
        stderr(&o)
    );
}

#[test]
fn gpu_batched_shards_equal_the_whole_batched_run() {
    // The batched GPU path takes run indices from a shared counter; a shard's runs must
    // be its own indices (first + i), so its results are the whole run's, bit for bit
    // (every filter's arithmetic is its own whatever the batch).
    use ::vtrn::pmf::backend::BackendKind;
    use ::vtrn::sim::montecarlo::{run_many, run_range, Plan};
    let Some(_) = crate::common::gpu() else {
        return;
    };
    let dir = scratch("shard_gpu");
    let scn = ::vtrn::sim::scenario::Scenario::load(&short_scenario(&dir, "5.0")).unwrap();
    let terrain = scn.terrain().unwrap();
    let plan = Plan {
        jobs: 2,
        kind: BackendKind::Gpu,
        adapter: None,
        batch: 3,
    };
    let (_, _, whole) = run_many(&scn, 7, 5, &plan, &|_| {}).unwrap();
    let (kind, part) = run_range(&scn, &terrain, 2..6, 5, &plan, &|_| {}).unwrap();
    assert_eq!(kind, BackendKind::Gpu);
    assert_eq!(part.len(), 4);
    for (i, r) in part.iter().enumerate() {
        assert_eq!(r.trn, whole[2 + i].trn, "run {}", 2 + i);
        assert_eq!(r.final_nees.to_bits(), whole[2 + i].final_nees.to_bits());
    }
    assert_ne!(part[0].trn, whole[0].trn, "runs differ from one another");
}
