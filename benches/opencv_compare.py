#!/usr/bin/env python3
"""vtrn's homography translation estimate next to OpenCV's, on the same synthetic pairs.

Each synthetic pair: a nadir camera 2000 m above a ground plane (level, or with
--tilt-deg a random tilt of up to that many degrees), 640 x 480 image, 45 deg
horizontal field of view (square pixels, principal point at the image centre).
Frame 2 is ~30 m forward (along camera-1 image -y) with small random lateral and
vertical components, and rotated by random roll/pitch/yaw of at most 0.5 deg each.
Ground points are drawn uniformly over the part of the plane seen by both frames,
projected into both and given Gaussian pixel noise (0.5 px, both frames).

Conventions (as vtrn's): camera x right, y down, z the optical axis;
X2 = R X1 + T with T in the camera-2 frame; N^T X1 = d with N the unit ground
normal in camera-1 coordinates, pointing from the camera to the ground.
The true T is -R C2 (C2: camera-2 centre in camera-1 coordinates).

Estimators, each scored by |T_est - T_true| (m):
  vtrn         `vtrn homography` (DLT + Sampson refinement + decomposition +
               selection by the true normal as normal_hint), all pairs in one call
  vtrn-MSAC    the same with "ransac_threshold_px": 3
  OpenCV-LS    cv2.findHomography(p0, p1, 0) (least squares on all points),
               cv2.decomposeHomographyMat(H, K), candidates with all points in
               front of the camera (cv2.filterHomographyDecompByVisibleRefpoints on
               the normalised points), then the normal closest to the true one;
               T = t * d
  OpenCV-RANSAC the same with cv2.RANSAC, 3 px reprojection threshold (it keeps
               ~all points as inliers here, yet scores worse than OpenCV-LS: its H
               is the best minimal-sample model polished by a few LM steps; a
               least-squares refit on its inliers gives OpenCV-LS's numbers)

Prints, for n = 100 and n = 1000 points per pair, the median and mean error of
each, the share of pairs where vtrn's error <= OpenCV-LS's, and a noise-free
check (sigma = 0) that every estimator recovers T to ~0.

Usage (from the repository root, after `cargo build --release`):
    pip install opencv-python-headless numpy
    python3 benches/opencv_compare.py [--seed S] [--pairs N] [--json]
        [--tilt-deg DEG] [--sigma PX] [--vtrn PATH]
--json prints the numbers as one JSON object instead of the table.
"""
import argparse
import json
import os
import subprocess
import sys
import tempfile

import cv2
import numpy as np

W, H_PX = 640.0, 480.0
HFOV_DEG = 45.0
ALT_M = 2000.0
RANSAC_PX = 3.0
ESTIMATORS = ["vtrn", "vtrn-MSAC", "OpenCV-LS", "OpenCV-RANSAC"]


def intrinsics():
    f = 0.5 * W / np.tan(0.5 * np.radians(HFOV_DEG))
    return np.array([[f, 0.0, 0.5 * W], [0.0, f, 0.5 * H_PX], [0.0, 0.0, 1.0]])


def rotation(rx, ry, rz):
    """Rotation matrix from small angles (rad) about x, y, z: Rz @ Ry @ Rx."""
    cx, sx, cy, sy, cz, sz = np.cos(rx), np.sin(rx), np.cos(ry), np.sin(ry), np.cos(rz), np.sin(rz)
    Rx = np.array([[1, 0, 0], [0, cx, -sx], [0, sx, cx]])
    Ry = np.array([[cy, 0, sy], [0, 1, 0], [-sy, 0, cy]])
    Rz = np.array([[cz, -sz, 0], [sz, cz, 0], [0, 0, 1]])
    return Rz @ Ry @ Rx


def project(K, X):
    """Pixels of camera-frame points X (n x 3); also whether they are in front."""
    x = X @ K.T
    return x[:, :2] / x[:, 2:3], X[:, 2] > 0


def inside(p):
    return (p[:, 0] >= 0) & (p[:, 0] <= W) & (p[:, 1] >= 0) & (p[:, 1] <= H_PX)


def make_pair(rng, K, n, sigma, tilt_deg):
    """One synthetic pair: the vtrn input item and the true T."""
    # Ground plane in camera-1 coordinates: through the nadir point (0, 0, ALT_M),
    # unit normal N tilted from the optical axis by up to tilt_deg.
    tilt = np.radians(tilt_deg) * rng.uniform(0.0, 1.0)
    az = rng.uniform(0.0, 2 * np.pi)
    N = np.array([np.sin(tilt) * np.cos(az), np.sin(tilt) * np.sin(az), np.cos(tilt)])
    d = float(N @ np.array([0.0, 0.0, ALT_M]))

    # Camera 2: centre C2 in camera-1 coordinates, ~30 m forward (image -y),
    # small lateral (x) and vertical (z) components; X2 = R (X1 - C2).
    C2 = np.array([rng.normal(0.0, 2.0), -30.0 + rng.normal(0.0, 1.0), rng.normal(0.0, 1.0)])
    R = rotation(*np.radians(rng.uniform(-0.5, 0.5, 3)))
    T = -R @ C2

    # Frame-1 footprint on the plane, in an orthonormal plane basis (e1, e2).
    e1 = np.cross(N, [0.0, 1.0, 0.0])
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(N, e1)
    Kinv = np.linalg.inv(K)
    corners = np.array([[0, 0, 1], [W, 0, 1], [W, H_PX, 1], [0, H_PX, 1]]) @ Kinv.T
    corners = corners * (d / (corners @ N))[:, None]
    o = d * N
    cu, cv = (corners - o) @ e1, (corners - o) @ e2

    # Uniform over the plane area seen by both frames: rejection sampling in the
    # footprint's bounding box.
    pts = np.empty((0, 3))
    while len(pts) < n:
        a = rng.uniform(cu.min(), cu.max(), 4 * n)
        b = rng.uniform(cv.min(), cv.max(), 4 * n)
        X1 = o + a[:, None] * e1 + b[:, None] * e2
        q0, f0 = project(K, X1)
        q1, f1 = project(K, X1 @ R.T + T)
        ok = f0 & f1 & inside(q0) & inside(q1)
        pts = np.vstack([pts, X1[ok]])
    X1 = pts[:n]
    p0, _ = project(K, X1)
    p1, _ = project(K, X1 @ R.T + T)
    p0 = p0 + rng.normal(0.0, sigma, p0.shape)
    p1 = p1 + rng.normal(0.0, sigma, p1.shape)
    item = {"K": K.tolist(), "d": d, "normal_hint": N.tolist(), "p0": p0.tolist(), "p1": p1.tolist()}
    return item, T


def run_vtrn(vtrn, items, ransac_px=None):
    """T of each item from one `vtrn homography` call."""
    if ransac_px is not None:
        items = [dict(it, ransac_threshold_px=ransac_px) for it in items]
    with tempfile.TemporaryDirectory() as tmp:
        fin, fout = os.path.join(tmp, "in.json"), os.path.join(tmp, "out.json")
        with open(fin, "w") as f:
            json.dump(items, f)
        r = subprocess.run([vtrn, "homography", "--input", fin, "--out", fout],
                           capture_output=True, text=True)
        if r.returncode != 0:
            sys.exit(f"vtrn homography failed ({r.returncode}): {r.stderr.strip() or r.stdout.strip()}")
        with open(fout) as f:
            out = json.load(f)
    return [np.array(o["T"]) for o in out]


def opencv_T(item, method, stats):
    """OpenCV's metric T for one item: findHomography, decomposition, selection."""
    K = np.array(item["K"])
    N_true = np.array(item["normal_hint"])
    p0 = np.array(item["p0"])
    p1 = np.array(item["p1"])
    if method == cv2.RANSAC:
        Hpx, mask = cv2.findHomography(p0, p1, cv2.RANSAC, RANSAC_PX)
    else:
        Hpx, mask = cv2.findHomography(p0, p1, 0)
    _, Rs, ts, ns = cv2.decomposeHomographyMat(Hpx, K)
    Kinv = np.linalg.inv(K)
    x0 = np.hstack([p0, np.ones((len(p0), 1))]) @ Kinv.T
    x1 = np.hstack([p1, np.ones((len(p1), 1))]) @ Kinv.T
    keep = (mask.ravel() > 0) if mask is not None else np.ones(len(p0), bool)
    # OpenCV's filter: every (inlier) point in front of the camera in both frames.
    visible = cv2.filterHomographyDecompByVisibleRefpoints(
        Rs, ns,
        x0[keep, :2].astype(np.float32).reshape(-1, 1, 2),
        x1[keep, :2].astype(np.float32).reshape(-1, 1, 2))
    visible = [] if visible is None else [int(i) for i in np.asarray(visible).ravel()]
    # Our own check of the same thing: N . x0 > 0 for the points used.
    own = [i for i in range(len(ns)) if np.all(x0[keep] @ ns[i].ravel() > 0)]
    if sorted(visible) != sorted(own):
        stats["filter_disagree"] += 1
    cand = visible if visible else own
    if not cand:
        stats["no_candidate"] += 1
        cand = list(range(len(ns)))
    best = max(cand, key=lambda i: float(ns[i].ravel() @ N_true))
    return ts[best].ravel() * item["d"]


def run_case(rng, vtrn, K, n, pairs, sigma, tilt_deg):
    items, truth = zip(*(make_pair(rng, K, n, sigma, tilt_deg) for _ in range(pairs)))
    stats = {"filter_disagree": 0, "no_candidate": 0}
    est = {
        "vtrn": run_vtrn(vtrn, list(items)),
        "vtrn-MSAC": run_vtrn(vtrn, list(items), RANSAC_PX),
        "OpenCV-LS": [opencv_T(it, 0, stats) for it in items],
        "OpenCV-RANSAC": [opencv_T(it, cv2.RANSAC, stats) for it in items],
    }
    err = {k: np.array([np.linalg.norm(e - t) for e, t in zip(v, truth)]) for k, v in est.items()}
    res = {
        "n": n,
        "pairs": pairs,
        "sigma_px": sigma,
        "mean_true_T_m": float(np.mean([np.linalg.norm(t) for t in truth])),
        "median_m": {k: float(np.median(v)) for k, v in err.items()},
        "mean_m": {k: float(np.mean(v)) for k, v in err.items()},
        "p90_m": {k: float(np.percentile(v, 90)) for k, v in err.items()},
        "max_m": {k: float(np.max(v)) for k, v in err.items()},
        "vtrn_le_opencv_ls_share": float(np.mean(err["vtrn"] <= err["OpenCV-LS"])),
        "vtrn_le_opencv_ransac_share": float(np.mean(err["vtrn"] <= err["OpenCV-RANSAC"])),
        "opencv_filter_disagreements": stats["filter_disagree"],
        "opencv_no_visible_candidate": stats["no_candidate"],
    }
    return res


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--pairs", type=int, default=200, help="pairs per point count")
    ap.add_argument("--sigma", type=float, default=0.5, help="pixel noise (px)")
    ap.add_argument("--tilt-deg", type=float, default=0.0, help="max ground tilt (deg)")
    ap.add_argument("--json", action="store_true", help="print JSON instead of the table")
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    ap.add_argument("--vtrn", default=os.path.join(root, "target", "release", "vtrn"))
    args = ap.parse_args()

    K = intrinsics()
    rng = np.random.default_rng(args.seed)
    cases = [run_case(rng, args.vtrn, K, n, args.pairs, args.sigma, args.tilt_deg) for n in (100, 1000)]
    clean_rng = np.random.default_rng([args.seed, 0])
    clean = [run_case(clean_rng, args.vtrn, K, n, 20, 0.0, args.tilt_deg) for n in (100, 1000)]
    out = {
        "opencv_version": cv2.__version__,
        "numpy_version": np.__version__,
        "seed": args.seed,
        "tilt_deg_max": args.tilt_deg,
        "cases": cases,
        "noise_free": [{"n": c["n"], "pairs": c["pairs"], "max_m": c["max_m"]} for c in clean],
    }
    if args.json:
        json.dump(out, sys.stdout, indent=2)
        print()
        return

    print(f"OpenCV {cv2.__version__}, numpy {np.__version__}, seed {args.seed}, "
          f"{args.pairs} pairs per n, sigma {args.sigma} px, ground tilt <= {args.tilt_deg} deg, "
          f"|T| ~ {cases[0]['mean_true_T_m']:.1f} m")
    print()
    print(f"{'n':>5} {'estimator':<14} {'median (m)':>11} {'mean (m)':>9} {'p90 (m)':>8} {'max (m)':>8}")
    for c in cases:
        for k in ESTIMATORS:
            print(f"{c['n']:>5} {k:<14} {c['median_m'][k]:>11.3f} {c['mean_m'][k]:>9.3f} "
                  f"{c['p90_m'][k]:>8.3f} {c['max_m'][k]:>8.3f}")
        print(f"{'':>5} vtrn <= OpenCV-LS in {100 * c['vtrn_le_opencv_ls_share']:.1f} % of pairs, "
              f"<= OpenCV-RANSAC in {100 * c['vtrn_le_opencv_ransac_share']:.1f} %"
              f"; OpenCV visibility filter vs own check disagree {c['opencv_filter_disagreements']}, "
              f"no visible candidate {c['opencv_no_visible_candidate']}")
    print()
    print("noise-free (sigma 0), max error (m) over 20 pairs:")
    for c in clean:
        print(f"{c['n']:>5} " + "  ".join(f"{k} {c['max_m'][k]:.2e}" for k in ESTIMATORS))


if __name__ == "__main__":
    main()
