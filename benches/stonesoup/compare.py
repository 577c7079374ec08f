#!/usr/bin/env python3
"""vtrn's point-mass filter against Stone Soup's on the same sensor logs.

For each seed, `vtrn simulate benches/stonesoup/santis-200.toml --seed S` writes one
Säntis flight (200 frames from a 150 m fix; the log, the filter file and the DEM as the
filter reads it). `vtrn replay` filters it; Stone Soup 1.9.1's Lagrangian point-mass
filter (`PointMassPredictor` + `PointMassUpdater`, the grid re-designed every step over
±4σ of the predictive moments, rotated to their axes, 121 × 121 points: the prior's
±600 m at 10 m) filters the same rows with the same models:

- prediction: the row's VO displacement (dx, dy) is applied by translating the grid
  (exact), the process noise is the row's VO covariance plus odometry_sigma² I, as vtrn
  adds it;
- update: the measured terrain height alt − (agl − bias) with σ² = altimeter_sigma² +
  map_sigma², against the DEM's bilinear height at each grid point (the same surface
  vtrn interpolates: the GeoTIFF's post centres mapped to vtrn's local east/north frame,
  src/geo.rs).

Reported per seed: the tail RMS (radial RMS error over the last half of the flight) of
both, and the wall time of each filter. The goal: vtrn's median tail RMS below Stone
Soup's, and its worst seed no worse than Stone Soup's worst + 10 %.

    pip install stonesoup==1.9.1 pillow
    cargo build --release
    python3 benches/stonesoup/compare.py [--seeds 10] [--out benches/results/stonesoup-santis.csv]

Needs the SRTM tile N47E009.hgt under $VTRN_DATA_DIR (default ../shared/data).
"""
import argparse
import csv
import datetime
import math
import os
import statistics
import subprocess
import sys
import tempfile
import time
import tomllib

import numpy as np
from PIL import Image
from scipy.interpolate import RegularGridInterpolator

import stonesoup
from stonesoup.base import Property
from stonesoup.functions import grid_creation
from stonesoup.models.base import GaussianModel, LinearModel
from stonesoup.models.measurement.base import MeasurementModel
from stonesoup.models.transition.base import TransitionModel
from stonesoup.predictor.pointmass import PointMassPredictor
from stonesoup.types.array import CovarianceMatrix, StateVectors
from stonesoup.types.detection import Detection
from stonesoup.types.hypothesis import SingleHypothesis
from stonesoup.types.state import PointMassState
from stonesoup.updater.pointmass import PointMassUpdater

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
SCENARIO = os.path.join(ROOT, "benches", "stonesoup", "santis-200.toml")

# WGS84, as src/geo.rs.
A = 6378137.0
F = 1.0 / 298.257223563


def local_frame(lat0, lon0):
    """Metres per degree of latitude and longitude at the origin (src/geo.rs)."""
    e2 = F * (2.0 - F)
    phi = math.radians(lat0)
    w = math.sqrt(1.0 - e2 * math.sin(phi) ** 2)
    m = A * (1.0 - e2) / w**3
    n = A / w
    k = math.pi / 180.0
    return m * k, n * math.cos(phi) * k


def load_dem(path, lat0, lon0):
    """The DEM GeoTIFF that `vtrn simulate` writes (geographic, PixelIsArea) as a
    bilinear interpolant over local east/north metres (NaN outside)."""
    im = Image.open(path)
    z = np.array(im, dtype=np.float64)
    tie = im.tag_v2[33922]
    scale = im.tag_v2[33550]
    geokeys = im.tag_v2[34735]
    # GTRasterTypeGeoKey (1025): 1 = PixelIsArea, 2 = PixelIsPoint.
    keys = {geokeys[i]: geokeys[i + 3] for i in range(4, len(geokeys), 4)}
    half = 0.5 if keys.get(1025, 1) == 1 else 0.0
    rows, cols = z.shape
    lon = tie[3] + (np.arange(cols) + half) * scale[0]
    lat = tie[4] - (np.arange(rows) + half) * scale[1]
    m_lat, m_lon = local_frame(lat0, lon0)
    east = (lon - lon0) * m_lon
    north = (lat - lat0) * m_lat
    # Ascending north for the interpolator.
    interp = RegularGridInterpolator(
        (north[::-1], east), z[::-1, :], method="linear", bounds_error=False, fill_value=np.nan
    )
    return interp


class StepTransition(TransitionModel, LinearModel, GaussianModel):
    """x_k = x_{k−1} + w_k, w_k ~ N(0, q): the VO displacement is applied beforehand by
    translating the grid; q is set per step."""

    q: np.ndarray = Property(doc="This step's process noise (m²)")

    @property
    def ndim_state(self):
        return 2

    def matrix(self, **kwargs):
        return np.eye(2)

    def covar(self, **kwargs):
        return CovarianceMatrix(self.q)


class TerrainHeight(MeasurementModel, GaussianModel):
    """y = h(x) + v, v ~ N(0, σ²), h the DEM's bilinear height (NaN off the map counts
    as no likelihood)."""

    dem: object = Property(doc="interpolant (north, east) -> height")
    sigma: float = Property(doc="measurement σ (m)")

    @property
    def ndim_meas(self):
        return 1

    def function(self, state, noise=False, **kwargs):
        sv = np.asarray(state.state_vector, dtype=np.float64)
        h = self.dem(np.column_stack([sv[1], sv[0]]))
        h = np.where(np.isfinite(h), h, -1e9)
        return h.reshape(1, -1)

    def covar(self, **kwargs):
        return CovarianceMatrix([[self.sigma**2]])


def run_stonesoup(rows, cfg, dem):
    prior = cfg["prior"]
    noise = cfg["noise"]
    grid = cfg["grid"]
    s_fac = grid["span_sigma"]
    n_axis = 2 * math.ceil(s_fac * prior["sigma_x"] / grid["spacing"]) + 1
    npa = np.array([n_axis, n_axis])
    mean = np.array([[prior["x"]], [prior["y"]]])
    p0 = np.diag([prior["sigma_x"] ** 2, prior["sigma_y"] ** 2])
    g, delta, dims, _, eig = grid_creation(mean, p0, s_fac, 2, npa)
    d = g - mean
    w = np.exp(-0.5 * np.sum(d * np.linalg.solve(p0, d), axis=0))
    w = w / (np.sum(w) * np.prod(delta))
    t0 = datetime.datetime(2026, 1, 1)
    state = PointMassState(
        state_vector=StateVectors(g),
        weight=w,
        grid_delta=np.array(delta),
        grid_dim=dims,
        center=mean,
        eigVec=eig,
        Npa=npa,
        timestamp=t0,
    )
    trans = StepTransition(q=np.eye(2))
    predictor = PointMassPredictor(trans, sFactor=s_fac)
    updater = PointMassUpdater(None, sFactor=s_fac)
    sigma = math.hypot(noise["altimeter_sigma"], noise["map_sigma"])
    meas = TerrainHeight(ndim_state=2, mapping=(0, 1), dem=dem, sigma=sigma)
    odo = noise["odometry_sigma"]
    bias = noise["altimeter_bias"]
    errs = []
    for k, r in enumerate(rows):
        ts = t0 + datetime.timedelta(seconds=float(r["t"]))
        if k > 0:
            u = np.array([[float(r["dx"])], [float(r["dy"])]])
            q = np.array(
                [
                    [float(r["q_xx"] or 0) + odo**2, float(r["q_xy"] or 0)],
                    [float(r["q_xy"] or 0), float(r["q_yy"] or 0) + odo**2],
                ]
            )
            trans.q = q
            shifted = PointMassState(
                state_vector=StateVectors(np.asarray(state.state_vector) + u),
                weight=state.weight,
                grid_delta=state.grid_delta,
                grid_dim=state.grid_dim,
                center=state.center + u,
                eigVec=state.eigVec,
                Npa=state.Npa,
                timestamp=state.timestamp,
            )
            state = predictor.predict(shifted, timestamp=ts)
        if r["agl"] != "":
            y = float(r["alt"]) - (float(r["agl"]) - bias)
            det = Detection(np.array([[y]]), timestamp=ts, measurement_model=meas)
            state = updater.update(SingleHypothesis(state, det))
        m = np.asarray(state.mean, dtype=np.float64).ravel()
        errs.append(math.hypot(m[0] - float(r["true_x"]), m[1] - float(r["true_y"])))
    return errs


def tail_rms(errs):
    tail = errs[len(errs) // 2 :]
    return math.sqrt(sum(e * e for e in tail) / len(tail))


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seeds", type=int, default=10)
    ap.add_argument("--scenario", default=SCENARIO, help="scenario TOML (default: %(default)s)")
    ap.add_argument("--vtrn", default=os.path.join(ROOT, "target", "release", "vtrn"))
    ap.add_argument("--out", default=os.path.join(ROOT, "benches", "results", "stonesoup-santis.csv"))
    a = ap.parse_args()
    print(f"stonesoup {stonesoup.__version__}, numpy {np.__version__}", flush=True)
    out_rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for seed in range(1, a.seeds + 1):
            log = os.path.join(tmp, f"s{seed}.csv")
            subprocess.run(
                [a.vtrn, "simulate", a.scenario, "--seed", str(seed), "--out", log],
                check=True, stdout=subprocess.DEVNULL,
            )
            stem = log[: -len(".csv")]
            cfg_path, dem_path, est = stem + ".filter.toml", stem + ".dem.tif", stem + ".est.csv"
            t = time.perf_counter()
            subprocess.run(
                [a.vtrn, "replay", "--backend", "cpu", "--dem", dem_path, "--log", log,
                 "--config", cfg_path, "--out", est],
                check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
            )
            tv = time.perf_counter() - t
            v_err = [float(r["err_m"]) for r in csv.DictReader(open(est))]
            with open(cfg_path, "rb") as f:
                cfg = tomllib.load(f)
            fr = cfg["frame"]
            dem = load_dem(dem_path, fr["origin_lat"], fr["origin_lon"])
            rows = list(csv.DictReader(open(log)))
            t = time.perf_counter()
            s_err = run_stonesoup(rows, cfg, dem)
            ts = time.perf_counter() - t
            rec = dict(seed=seed, vtrn_tail_rms_m=tail_rms(v_err), stonesoup_tail_rms_m=tail_rms(s_err),
                       vtrn_final_m=v_err[-1], stonesoup_final_m=s_err[-1], vtrn_s=tv, stonesoup_s=ts)
            out_rows.append(rec)
            print(f"seed {seed:2}: tail RMS vtrn {rec['vtrn_tail_rms_m']:7.2f} m  stonesoup "
                  f"{rec['stonesoup_tail_rms_m']:7.2f} m   (vtrn {tv:5.2f} s, stonesoup {ts:6.2f} s)", flush=True)
    v = [r["vtrn_tail_rms_m"] for r in out_rows]
    s = [r["stonesoup_tail_rms_m"] for r in out_rows]
    print(f"median tail RMS: vtrn {statistics.median(v):.3f} m, stonesoup {statistics.median(s):.3f} m")
    print(f"worst seed:      vtrn {max(v):.3f} m, stonesoup {max(s):.3f} m (goal ≤ {1.1 * max(s):.3f})")
    ok = statistics.median(v) < statistics.median(s) and max(v) <= 1.1 * max(s)
    print("goal met" if ok else "goal NOT met")
    os.makedirs(os.path.dirname(a.out), exist_ok=True)
    with open(a.out, "w", newline="") as f:
        wr = csv.DictWriter(f, fieldnames=list(out_rows[0].keys()))
        wr.writeheader()
        for r in out_rows:
            wr.writerow({k: (f"{x:.4f}" if isinstance(x, float) else x) for k, x in r.items()})
    print(f"wrote {a.out}")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
