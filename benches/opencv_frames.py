#!/usr/bin/env python3
"""Compare `vtrn vo` with OpenCV pipelines on the Brighton survey frames.

For each successive pair of ../shared/data/brighton/ it prints the GPS baseline
(|Δ| from lat/lon and rel_alt_m, local tangent plane) and the relative error of |T|
against it for:

  vtrn        `vtrn vo` (the release binary, run here with the same camera and poses)
  sift        OpenCV SIFT (4000 features), ratio 0.75, findHomography USAC_MAGSAC 2 px
  orb         OpenCV ORB (4000 features), Hamming + cross-check, findHomography RANSAC
              2 px

For OpenCV, T/d comes from decomposeHomographyMat(H, K); the candidate with positive
depth whose normal is closest to the optical axis is kept, and |T| = |T/d| · rel_alt_m.
OpenCV works on frames downscaled by 2 (2000 × 1125) for speed; H is mapped back to
full-resolution pixels.

Usage: python3 benches/opencv_frames.py [--data ../shared/data] [--vtrn target/release/vtrn]
Needs: pip install opencv-python-headless numpy
"""

import argparse
import csv
import math
import os
import subprocess
import sys
import tempfile

import cv2
import numpy as np

FX = 2340.4
W, H = 4000, 2250
K = np.array([[FX, 0, W / 2], [0, FX, H / 2], [0, 0, 1.0]])
EARTH_R = 6371008.8


def gps_baselines(rows):
    out = []
    for a, b in zip(rows, rows[1:]):
        lat0 = math.radians(float(a["lat"]))
        dn = math.radians(float(b["lat"]) - float(a["lat"])) * EARTH_R
        de = math.radians(float(b["lon"]) - float(a["lon"])) * EARTH_R * math.cos(lat0)
        du = float(b["rel_alt_m"]) - float(a["rel_alt_m"])
        out.append((de, dn, du))
    return out


def t_norm_from_h(hpix, agl):
    n, rs, ts, ns = cv2.decomposeHomographyMat(hpix, K)
    best = None
    for r, t, nn in zip(rs, ts, ns):
        nn = nn.ravel()
        if nn[2] <= 0:  # the plane must be in front (normal towards +z)
            continue
        score = nn[2]
        if best is None or score > best[0]:
            best = (score, np.linalg.norm(t) * agl)
    return None if best is None else best[1]


def opencv_pair(img0, img1, method):
    s = 0.5
    a = cv2.resize(img0, None, fx=s, fy=s, interpolation=cv2.INTER_AREA)
    b = cv2.resize(img1, None, fx=s, fy=s, interpolation=cv2.INTER_AREA)
    if method == "sift":
        det = cv2.SIFT_create(nfeatures=4000)
        k0, d0 = det.detectAndCompute(a, None)
        k1, d1 = det.detectAndCompute(b, None)
        m = cv2.BFMatcher(cv2.NORM_L2).knnMatch(d0, d1, k=2)
        good = [x[0] for x in m if len(x) == 2 and x[0].distance < 0.75 * x[1].distance]
        flag = cv2.USAC_MAGSAC
    else:
        det = cv2.ORB_create(nfeatures=4000)
        k0, d0 = det.detectAndCompute(a, None)
        k1, d1 = det.detectAndCompute(b, None)
        good = cv2.BFMatcher(cv2.NORM_HAMMING, crossCheck=True).match(d0, d1)
        flag = cv2.RANSAC
    if len(good) < 8:
        return None
    p0 = np.float64([k0[g.queryIdx].pt for g in good]) / s
    p1 = np.float64([k1[g.trainIdx].pt for g in good]) / s
    hpix, mask = cv2.findHomography(p0, p1, flag, 2.0)
    return hpix


def run_vtrn(vtrn, data, rows, tmp):
    cam = os.path.join(tmp, "cam.toml")
    with open(cam, "w") as f:
        f.write(
            f"[camera]\nwidth_px = {W}\nheight_px = {H}\nfx_px = {FX}\nfy_px = {FX}\n"
            f"cx_px = {W / 2}\ncy_px = {H / 2}\n"
        )
    poses = os.path.join(tmp, "poses.csv")
    with open(poses, "w") as f:
        f.write("frame,t_s,agl_m,roll_deg,pitch_deg,yaw_deg\n")
        for r in rows:
            f.write(
                f"{r['frame']},{r['t_s']},{r['rel_alt_m']},{r['gimbal_roll_deg']},"
                f"{r['gimbal_pitch_deg']},{r['gimbal_yaw_deg']}\n"
            )
    out = os.path.join(tmp, "vo.csv")
    subprocess.run(
        [vtrn, "vo", "--frames", os.path.join(data, "brighton"), "--camera", cam,
         "--poses", poses, "--out", out],
        check=True,
    )
    res = []
    for r in csv.DictReader(open(out)):
        if r["status"] != "ok":
            res.append(None)
        else:
            res.append(math.sqrt(sum(float(r[c]) ** 2 for c in ("tx_m", "ty_m", "tz_m"))))
    return res


def main():
    ap = argparse.ArgumentParser()
    here = os.path.dirname(os.path.abspath(__file__))
    ap.add_argument("--data", default=os.path.join(here, "..", "..", "shared", "data"))
    ap.add_argument("--vtrn", default=os.path.join(here, "..", "target", "release", "vtrn"))
    a = ap.parse_args()
    rows = list(csv.DictReader(open(os.path.join(a.data, "brighton", "images.csv"))))
    gps = gps_baselines(rows)
    imgs = [
        cv2.imread(os.path.join(a.data, "brighton", r["frame"]), cv2.IMREAD_GRAYSCALE)
        for r in rows
    ]
    with tempfile.TemporaryDirectory() as tmp:
        vt = run_vtrn(a.vtrn, a.data, rows, tmp)
    errs = {"vtrn": [], "sift": [], "orb": []}
    print("pair            gps_m   vtrn_%   sift_%    orb_%")
    for i, g in enumerate(gps):
        base = math.sqrt(sum(x * x for x in g))
        agl = float(rows[i]["rel_alt_m"])
        line = f"{rows[i]['frame'][4:8]}->{rows[i + 1]['frame'][4:8]}  {base:7.2f}"
        vals = {"vtrn": vt[i]}
        for m in ("sift", "orb"):
            h = opencv_pair(imgs[i], imgs[i + 1], m)
            vals[m] = None if h is None else t_norm_from_h(h, agl)
        for m in ("vtrn", "sift", "orb"):
            v = vals[m]
            if v is None:
                line += "     fail"
                errs[m].append(float("inf"))
            else:
                e = 100.0 * (v - base) / base
                errs[m].append(abs(e))
                line += f" {e:+8.1f}"
        print(line)
    for m, e in errs.items():
        print(f"{m:5s} median |error| {np.median(e):5.1f} %, max {max(e):5.1f} %")


if __name__ == "__main__":
    sys.exit(main())
