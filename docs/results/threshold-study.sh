#!/usr/bin/env bash
# Is the TRN's gap to the PCRB over gentle and smooth real terrain the filter's or the
# bound's? Two checks, over swabia-gentle and rhine-smooth (SRTM3), 200 runs per row:
#
# 1. A reference grid: the same runs filtered on a fixed 2 m grid over ±6σ of the prior
#    (361,201 cells at the start, no adaptive spacing, no re-acquisition), i.e. the
#    posterior mean computed far finer and wider than the default filter does. If the
#    default filter's errors equal the reference's, run by run, the filter is the
#    grid-converged posterior mean and no grid change can close the gap.
# 2. The altimeter's noise swept from 5 m down to 0.5 m (the filter told the same σ).
#    The Cramér–Rao bound is the local curvature of the likelihood; it describes the
#    posterior only once the posterior sits on one peak (high SNR). An estimator that
#    falls to the bound as the SNR rises, and stays above it at low SNR, shows the
#    bound's threshold effect, not an inefficiency. The sweep uses the DEM-depth VO
#    (`[camera] scale = "depth"`), whose reported covariance leaves out the AHRS's
#    per-frame noise: that noise telescopes over successive steps (summed over 20
#    steps the VO errs 0.6-0.7 m, where a white error of its per-step σ, 0.53 m, would
#    give 2.4 m), so with the scenarios' footprint VO both the filter and the bound
#    over-count the drift, which only matters at high SNR (the footprint rows at 0.5 m
#    show it: NEES far below 2, and an RMS "below" the bound).
#
#   bash docs/results/threshold-study.sh [RUNS] > docs/results/threshold-study.csv
#
# Columns: vo is the VO's scale model (footprint: the scenario as shipped), trn_* over
# the flight after 10 s (as `vtrn montecarlo` reports them), *_last60_m the RMS over the
# steps from 60 s on (the RMS across runs at each step, then the RMS over those steps),
# pcrb_sensor_* the bound with the sensors' own noise, max_run_diff_m (reference rows)
# the largest difference of one run's terminal error between the reference and the
# default grid, runs_over_60m the runs ending more than 60 m off. Needs a release build
# and $VTRN_DATA_DIR (default ../shared/data). About 5 min on 2 cores at 200 runs.
set -euo pipefail
cd "$(dirname "$0")/../.."
runs=${1:-200}
vtrn=target/release/vtrn
export VTRN_DATA_DIR=${VTRN_DATA_DIR:-../shared/data}
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
echo "scenario,vo,grid,altimeter_sigma_m,runs,trn_rms_m,trn_cep_m,pcrb_sensor_rms_m,trn_over_bound_pct,trn_last60_m,pcrb_sensor_last60_m,trn_mean_nees,trn_diverged_pct,runs_over_60m,max_run_diff_m"
# scenario vo grid sigma: writes $tmp/<scenario>-<vo>-<grid>-<sigma>.toml and runs it.
row() {
  local s=$1 vo=$2 grid=$3 sigma=$4 name="$tmp/$1-$2-$3-$4"
  local gridlines=''
  if [ "$grid" = reference ]; then
    gridlines='[filter.grid]\nspacing = 2.0\nadaptive = false\nspan_sigma = 6.0\nreacquire = false\nmin_cells = 101\n\n'
  fi
  sed -e "s/^\[filter.prior\]/${gridlines}[filter.prior]/" \
      -e "s/^\[filter.noise\]/[filter.noise]\naltimeter_sigma = $sigma/" \
      "scenarios/$s.toml" > "$name.toml"
  printf '\n[altimeter]\nsigma_m = %s\nbias_m = 0.7\n' "$sigma" >> "$name.toml"
  if [ "$vo" = depth ]; then
    printf '\n[camera]\nscale = "depth"\n' >> "$name.toml"
  fi
  "$vtrn" montecarlo "$name.toml" --runs "$runs" --seed 1 --backend cpu --out "$name" >/dev/null 2>&1
  python3 - "$name" "$s" "$vo" "$grid" "$sigma" "$runs" "$tmp/$s-$vo-default-$sigma" <<'PY'
import csv, json, math, sys
d, s, vo, grid, sigma, runs, base = sys.argv[1:8]
j = json.load(open(f"{d}/summary.json")); m = j["methods"]["trn"]
rows = [r for r in csv.DictReader(open(f"{d}/rms.csv")) if float(r["t"]) >= 60]
last = lambda c: math.sqrt(sum(float(r[c]) ** 2 for r in rows) / len(rows))
def terminal(p):
    return {r["run"]: math.hypot(float(r["trn_e"]), float(r["trn_n"]))
            for r in csv.DictReader(open(f"{p}/terminal.csv"))}
t = terminal(d)
diff = ""
if grid == "reference":
    b = terminal(base)
    diff = f"{max(abs(t[k] - b[k]) for k in t):.2f}"
print(f'{s},{vo},{grid},{sigma},{runs},{m["rms_m"]:.1f},{m["cep_m"]:.1f},'
      f'{j["pcrb_sensor_rms_m"]:.1f},{100 * (m["rms_m"] / j["pcrb_sensor_rms_m"] - 1):+.0f},'
      f'{last("trn_rms_m"):.1f},{last("pcrb_sensor_rms_m"):.1f},{j["trn_mean_nees"]:.2f},'
      f'{100 * m["divergence_rate"]:.1f},{sum(v > 60 for v in t.values())},{diff}')
PY
}
for s in swabia-gentle rhine-smooth; do
  row "$s" footprint default 5.0
  row "$s" footprint reference 5.0
  row "$s" footprint default 0.5
  for sigma in 5.0 2.0 1.0 0.5; do
    row "$s" depth default "$sigma"
  done
done
