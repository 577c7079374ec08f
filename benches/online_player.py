#!/usr/bin/env python3
"""Plays a rendered flight into `vtrn nav --follow` in real time and measures it.

Subcommands:

  scenario SRC OUT [--width W --height H --rate HZ --duration S]
      Writes a copy of scenario SRC with its [camera] size and rate and its duration
      replaced (the bench's flights).

  play FLIGHT --vtrn BIN --out DIR [--speed X] [--loop-to S] [--keep-files N]
              [--case NAME --results CSV] [-- EXTRA vtrn nav ARGS]
      FLIGHT is the folder `vtrn simulate --out FLIGHT/log.csv --frames FLIGHT/frames`
      wrote. Starts `vtrn nav --follow` on an empty DIR/live (telemetry: the flight's
      TELEMETRY.csv played by vtrn at the same speed), then writes each frame into
      DIR/live at its time / speed: the bytes to `NAME.tmp`, a line appended to
      frames.csv, then a rename to NAME (the convention vtrn documents). With
      --loop-to the flight is repeated (frames and telemetry shifted by the flight's
      length) until that many seconds of flight: a long replay for memory (the
      position jumps back at each repeat, so the estimates are not the point). With
      --keep-files N only the newest N frames stay in DIR/live (a camera's ring
      buffer). The RSS of vtrn (VmRSS) is sampled every second into DIR/rss.csv.
      At the end vtrn gets SIGINT; its --summary JSON gives the row appended to
      --results: case, frames, processed, dropped, p50/p99/max latency (ms), peak RSS.
Every wait is bounded (the run's length plus 120 s).
"""

import argparse
import csv
import json
import os
import shutil
import signal
import subprocess
import sys
import time
import tomllib


def toml_value(v):
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (int, float)):
        return repr(v)
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, list):
        return "[" + ", ".join(toml_value(x) for x in v) + "]"
    raise ValueError(f"cannot write {v!r}")


def write_toml(d, prefix=""):
    """A TOML text of nested tables of scalars and arrays."""
    lines, tables = [], []
    for k, v in d.items():
        if isinstance(v, dict):
            tables.append((k, v))
        else:
            lines.append(f"{k} = {toml_value(v)}")
    out = "\n".join(lines) + ("\n" if lines else "")
    for k, v in tables:
        name = f"{prefix}{k}"
        out += f"\n[{name}]\n" + write_toml(v, name + ".")
    return out


def scenario(a):
    with open(a.src, "rb") as f:
        d = tomllib.load(f)
    cam = d.setdefault("camera", {})
    if a.width:
        cam["width_px"] = a.width
    if a.height:
        cam["height_px"] = a.height
    if a.rate:
        cam["rate_hz"] = a.rate
    if a.duration:
        d.setdefault("trajectory", {})["duration_s"] = a.duration
    with open(a.out, "w") as f:
        f.write(write_toml(d))


def read_rows(path):
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def looped(flight, loop_to):
    """Frames (name, t, source path) and telemetry rows, repeated up to loop_to s."""
    frames = read_rows(os.path.join(flight, "frames", "frames.csv"))
    tel = read_rows(os.path.join(flight, "log.telemetry.csv"))
    length = float(frames[-1]["t_s"]) + (float(frames[1]["t_s"]) - float(frames[0]["t_s"]))
    reps = 1 if not loop_to else max(1, int(loop_to // length))
    out_f, out_t = [], []
    for r in range(reps):
        for row in frames:
            t = float(row["t_s"]) + r * length
            src = os.path.join(flight, "frames", row["frame"])
            out_f.append((f"r{r:04d}_{row['frame']}", t, src))
        for row in tel:
            row = dict(row)
            row["t_s"] = repr(float(row["t_s"]) + r * length)
            for k in ("truth_x_m", "truth_y_m"):
                row.pop(k, None)
            out_t.append(row)
    return out_f, out_t


def rss_kib(pid):
    try:
        with open(f"/proc/{pid}/status") as f:
            for line in f:
                if line.startswith("VmRSS:"):
                    return int(line.split()[1])
    except OSError:
        return None
    return None


def play(a, extra):
    live = os.path.join(a.out, "live")
    shutil.rmtree(a.out, ignore_errors=True)
    os.makedirs(live)
    frames, tel = looped(a.flight, a.loop_to)
    tel_path = os.path.join(a.out, "TELEMETRY.csv")
    with open(tel_path, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(tel[0].keys()))
        w.writeheader()
        w.writerows(tel)
    with open(os.path.join(live, "frames.csv"), "w") as f:
        f.write("frame,t_s\n")
    summary = os.path.join(a.out, "summary.json")
    fl = a.flight
    cmd = [a.vtrn, "nav", "--follow", "--dem", f"{fl}/log.dem.tif", "--camera", f"{fl}/log.camera.toml",
           "--config", f"{fl}/log.filter.toml", "--frames", live, "--telemetry", tel_path,
           "--play-speed", str(a.speed), "--out", os.path.join(a.out, "est.csv"),
           "--summary", summary, "--status-every-s", "10"] + extra
    err = open(os.path.join(a.out, "stderr.txt"), "w")
    nav = subprocess.Popen(cmd, stderr=err)
    # vtrn loads the DEM, starts its telemetry clock and says so on stderr.
    ready_by = time.monotonic() + 120
    while time.monotonic() < ready_by and nav.poll() is None:
        with open(os.path.join(a.out, "stderr.txt")) as f:
            if "vtrn nav --follow:" in f.read():
                break
        time.sleep(0.05)
    else:
        nav.kill()
        sys.exit(f"vtrn nav did not start ({a.out}/stderr.txt)")
    rss = open(os.path.join(a.out, "rss.csv"), "w")
    rss.write("t_s,rss_kib\n")
    start, last_rss, peak = time.monotonic(), -1.0, 0
    t0 = frames[0][1]
    written = []
    for name, t, src in frames:
        due = start + (t - t0) / a.speed
        while True:
            now = time.monotonic()
            if now - last_rss >= 1.0:
                last_rss = now
                r = rss_kib(nav.pid)
                if r is not None:
                    peak = max(peak, r)
                    rss.write(f"{now - start:.1f},{r}\n")
                    rss.flush()
            if now >= due or nav.poll() is not None:
                break
            time.sleep(min(due - now, 0.2))
        if nav.poll() is not None:
            break
        tmp = os.path.join(live, name + ".tmp")
        shutil.copyfile(src, tmp)
        with open(os.path.join(live, "frames.csv"), "a") as f:
            f.write(f"{name},{t!r}\n")
        os.rename(tmp, os.path.join(live, name))
        written.append(name)
        if a.keep_files and len(written) > a.keep_files:
            try:
                os.remove(os.path.join(live, written.pop(0)))
            except OSError:
                pass
    time.sleep(2.0)  # the last frames navigated
    nav.send_signal(signal.SIGINT)
    try:
        code = nav.wait(timeout=120)
    except subprocess.TimeoutExpired:
        nav.kill()
        sys.exit(f"vtrn nav did not end within 120 s of SIGINT ({a.out}/stderr.txt)")
    if code != 0:
        sys.exit(f"vtrn nav exited {code} ({a.out}/stderr.txt)")
    with open(summary) as f:
        s = json.load(f)
    row = {
        "case": a.case or os.path.basename(a.flight),
        "frames": len(frames),
        "processed": s["frames_processed"],
        "dropped": s["frames_dropped"],
        "p50_ms": round(s["latency_p50_ms"] or 0.0, 2),
        "p99_ms": round(s["latency_p99_ms"] or 0.0, 2),
        "max_ms": round(s["latency_max_ms"] or 0.0, 2),
        "peak_rss_mib": round(peak / 1024.0, 1),
    }
    print(json.dumps(row))
    if a.results:
        new = not os.path.exists(a.results)
        with open(a.results, "a", newline="") as f:
            w = csv.DictWriter(f, fieldnames=list(row.keys()))
            if new:
                w.writeheader()
            w.writerow(row)


def main():
    argv = sys.argv[1:]
    extra = []
    if "--" in argv:
        i = argv.index("--")
        argv, extra = argv[:i], argv[i + 1:]
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = p.add_subparsers(dest="cmd", required=True)
    s = sub.add_parser("scenario")
    s.add_argument("src")
    s.add_argument("out")
    s.add_argument("--width", type=int)
    s.add_argument("--height", type=int)
    s.add_argument("--rate", type=float)
    s.add_argument("--duration", type=float)
    q = sub.add_parser("play")
    q.add_argument("flight")
    q.add_argument("--vtrn", required=True)
    q.add_argument("--out", required=True)
    q.add_argument("--speed", type=float, default=1.0)
    q.add_argument("--loop-to", type=float, default=0.0)
    q.add_argument("--keep-files", type=int, default=0)
    q.add_argument("--case")
    q.add_argument("--results")
    a = p.parse_args(argv)
    if a.cmd == "scenario":
        scenario(a)
    else:
        play(a, extra)


if __name__ == "__main__":
    main()
