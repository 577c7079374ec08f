#!/usr/bin/env python3
"""The `vtrn bench` filter step written the straightforward numpy/scipy way, for the
side-by-side comparison in BENCHMARKS.md.

One step on an N x N grid: bilinear DEM lookup (scipy.ndimage.map_coordinates,
order=1), Gaussian log-likelihood, max-shift normalisation, separable Gaussian
diffusion with sigma = 2 cells (scipy.ndimage.gaussian_filter1d along both axes,
zero padding, truncate = 6 as vtrn's kernels), mean and covariance by numpy
reductions. Prints JSON: {"grid": N, "ms_per_step": median, "stages": {...}}.

Usage: python3 benches/numpy_step.py [N] [STEPS]
"""
import json
import sys
import time

import numpy as np
from scipy import ndimage

n = int(sys.argv[1]) if len(sys.argv) > 1 else 1024
steps = int(sys.argv[2]) if len(sys.argv) > 2 else 10
rng = np.random.default_rng(1)
spacing, cell = 5.0, 30.0
side = max(n * spacing, 1000.0) + 600.0
m = int(side / cell) + 1
# Rough terrain stand-in: smooth random field of a few hundred metres of relief.
dem = ndimage.gaussian_filter(rng.standard_normal((m, m)), 4) * 2000.0 + 1500.0
c0 = (m - 1) / 2.0
idx = (np.arange(n) - (n - 1) / 2.0) * spacing / cell
rows, cols = np.meshgrid(c0 - idx, c0 + idx, indexing="ij")
coords = np.stack([rows.ravel(), cols.ravel()])
u = (np.arange(n) - (n - 1) / 2.0) * spacing
U, V = np.meshgrid(u, u, indexing="xy")
p = np.exp(-0.5 * (U**2 + V**2) / (n * spacing / 6.0) ** 2)
p /= p.sum()
y = ndimage.map_coordinates(dem, [[c0 + 5.0], [c0 - 8.0]], order=1)[0]
sigma = 30.0


def step(p):
    t0 = time.perf_counter()
    h = ndimage.map_coordinates(dem, coords, order=1, mode="constant", cval=np.nan).reshape(n, n)
    ll = -0.5 * ((y - h) / sigma) ** 2
    ll = np.where(np.isnan(ll), -np.inf, ll)
    mx = ll[p > 0].max()
    w = p * np.exp(ll - mx)
    p = w / w.sum()
    t1 = time.perf_counter()
    p = ndimage.gaussian_filter1d(p, 2.0, axis=1, mode="constant", truncate=6.0)
    p = ndimage.gaussian_filter1d(p, 2.0, axis=0, mode="constant", truncate=6.0)
    p /= p.sum()
    t2 = time.perf_counter()
    s = p.sum()
    mu, mv = (p * U).sum() / s, (p * V).sum() / s
    cuu = (p * U * U).sum() / s - mu * mu
    cuv = (p * U * V).sum() / s - mu * mv
    cvv = (p * V * V).sum() / s - mv * mv
    t3 = time.perf_counter()
    return p, (t1 - t0, t2 - t1, t3 - t2, t3 - t0), (mu, mv, cuu, cuv, cvv)


p, _, _ = step(p)
times = []
for _ in range(steps):
    p, t, _ = step(p)
    times.append(t)
med = np.median(np.array(times), axis=0) * 1e3
print(json.dumps({"grid": n, "backend": "numpy/scipy", "numpy": np.__version__,
                  "ms_per_step": med[3],
                  "stages": {"update": med[0], "predict": med[1], "estimate": med[2]}}))
