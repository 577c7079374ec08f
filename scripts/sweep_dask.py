#!/usr/bin/env python3
"""Run a vtrn study's cells × shards on a Dask `distributed` cluster, then merge.

    python3 scripts/sweep_dask.py STUDY.toml --out DIR [--shards N] [--runs R]
        [--workers W] [--retries K] [--vtrn PATH] [--scheduler ADDRESS]
        [--fail-first F] [-- EXTRA VTRN ARGS (e.g. --backend cpu --jobs 1)]

The shard commands are the ones `vtrn sweep STUDY --list` prints (shard outputs under
DIR/shards/cell-I/shard-K); each is one Dask task, retried up to K times when it
fails (a non-zero exit, a killed process, a lost worker: a shard writes its directory
atomically, so a failed try leaves nothing the merge accepts, and a rerun writes the
same bytes). When every task has succeeded, `vtrn sweep merge DIR/shards --out
DIR/merged` writes the table (sweep.csv), the plots and each cell's outputs.

Without --scheduler a LocalCluster of W single-threaded workers runs here (W defaults
to the core count; threads of one process, or with --processes, processes: each task
only waits on its shard's own process, so threads start faster and use the cores
alike); with it, the tasks go to that running scheduler
(`dask scheduler` + `dask worker` on other machines that share DIR and the vtrn
binary). --fail-first F is a test aid: the first try of each of the first F shards is
killed half-way (SIGKILL) and reported as failed, so that the retry path runs.
"""

import argparse
import os
import shlex
import signal
import subprocess
import sys
import time


def shard_commands(vtrn, study, out, shards, runs):
    """The shard commands `vtrn sweep --list` prints, with `vtrn` as the binary."""
    cmd = [vtrn, "sweep", study, "--list", "--out", out]
    if shards is not None:
        cmd += ["--shards", str(shards)]
    if runs is not None:
        cmd += ["--runs", str(runs)]
    listing = subprocess.run(cmd, check=True, capture_output=True, text=True).stdout
    cmds = []
    for line in listing.splitlines():
        if line.startswith("  vtrn sweep "):
            argv = shlex.split(line.strip())
            cmds.append([vtrn] + argv[1:])
    if not cmds:
        raise SystemExit(f"sweep_dask: `{' '.join(cmd)}` listed no shard commands")
    return cmds


def run_shard(argv, index, fail_first, marker_dir):
    """One task: run a shard command; raise (so that Dask retries) when it fails."""
    marker = os.path.join(marker_dir, f".killed-{index}")
    if index < fail_first and not os.path.exists(marker):
        open(marker, "w").close()
        p = subprocess.Popen(argv, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        time.sleep(0.2)
        if p.poll() is None:
            os.kill(p.pid, signal.SIGKILL)
        p.wait()
        raise RuntimeError(f"shard {index} killed half-way (--fail-first)")
    r = subprocess.run(argv, capture_output=True, text=True)
    if r.returncode != 0:
        raise RuntimeError(f"{shlex.join(argv)} failed ({r.returncode}): {r.stderr.strip()}")
    return index


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("study")
    ap.add_argument("--out", required=True)
    ap.add_argument("--shards", type=int, default=None, help="shards per cell (default: the study's)")
    ap.add_argument("--runs", type=int, default=None, help="runs per cell (default: the study's)")
    ap.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    ap.add_argument("--retries", type=int, default=2)
    ap.add_argument("--vtrn", default=os.path.join(os.path.dirname(__file__), "..", "target", "release", "vtrn"))
    ap.add_argument("--scheduler", default=None, help="address of a running Dask scheduler")
    ap.add_argument("--fail-first", type=int, default=0)
    ap.add_argument("--processes", action="store_true",
                    help="local workers as processes (default: threads of one process; "
                         "the shards are processes of their own either way)")
    argv = sys.argv[1:]
    extra = argv[argv.index("--") + 1:] if "--" in argv else []
    a = ap.parse_args(argv[:argv.index("--")] if "--" in argv else argv)
    try:
        from dask.distributed import Client, LocalCluster
    except ImportError:
        raise SystemExit("sweep_dask: needs dask and distributed (pip install dask distributed)")
    vtrn = os.path.abspath(a.vtrn)
    # Absolute paths: the tasks may run in another directory (or on another machine).
    study = os.path.abspath(a.study)
    shards_dir = os.path.abspath(os.path.join(a.out, "shards"))
    os.makedirs(shards_dir, exist_ok=True)
    cmds = [c + extra for c in shard_commands(vtrn, study, shards_dir, a.shards, a.runs)]
    started = time.monotonic()
    if a.scheduler:
        client = Client(a.scheduler)
    else:
        cluster = LocalCluster(n_workers=a.workers, threads_per_worker=1,
                               processes=a.processes, dashboard_address=None)
        client = Client(cluster)
    with client:
        futures = [client.submit(run_shard, c, i, a.fail_first, shards_dir, key=f"shard-{i}",
                                 retries=a.retries, pure=False) for i, c in enumerate(cmds)]
        client.gather(futures)
    ran = time.monotonic() - started
    merged = os.path.join(a.out, "merged")
    r = subprocess.run([vtrn, "sweep", "merge", shards_dir, "--out", merged],
                       capture_output=True, text=True)
    if r.returncode != 0:
        raise SystemExit(f"sweep_dask: merge failed: {r.stderr.strip()}")
    print(f"sweep_dask: {len(cmds)} shards on {a.scheduler or f'{a.workers} local workers'} "
          f"in {ran:.1f} s (retries allowed: {a.retries}); merged into {merged}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
