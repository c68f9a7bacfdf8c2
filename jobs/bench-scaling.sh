#!/usr/bin/env bash
# Strong scaling 1 → 2 ranks on a ≥ 1e5-point thermal scene, and ranks against rayon threads
# (issue #6). Runs each configuration REPS times (default 3) and prints the median time per
# step of the stepping stages (sources + explicit update + halo exchange, the max over ranks),
# the speedup and parallel efficiency against one rank with one thread, and the same for one
# rank with two rayon threads. Setup (meshing, supports, LME) is replicated on every rank and
# is reported separately.
#
#   bash jobs/bench-scaling.sh [SCENE] [REPS]
set -euo pipefail
cd "$(dirname "$0")/.."
SCENE=${1:-jobs/scenes/scaling-cube.toml}
REPS=${2:-3}
export OMPI_ALLOW_RUN_AS_ROOT=1 OMPI_ALLOW_RUN_AS_ROOT_CONFIRM=1
cargo build --release --quiet
BIN=target/release/meltpoint
OUT=$(mktemp -d)
run() { # name ranks threads
  local name=$1 n=$2 t=$3
  for r in $(seq "$REPS"); do
    local d="$OUT/$name-$r"
    if [ "$n" = 1 ]; then
      RAYON_NUM_THREADS=$t "$BIN" run "$SCENE" --out "$d" >"$d.log" 2>&1
    else
      mpirun -n "$n" --bind-to none -x RAYON_NUM_THREADS="$t" "$BIN" run "$SCENE" --out "$d" >"$d.log" 2>&1
    fi
  done
}
# Interleave the configurations so that machine noise hits them alike.
for r in $(seq "$REPS"); do
  REPS=1 run "r1t1-$r" 1 1
  REPS=1 run "r2t1-$r" 2 1
  REPS=1 run "r1t2-$r" 1 2
done
python3 - "$OUT" "$REPS" <<'PY'
import json, sys, glob, statistics
out, reps = sys.argv[1], int(sys.argv[2])
def fig(name):
    per_step, setup, wall = [], [], []
    for d in sorted(glob.glob(f"{out}/{name}-*-1")):
        s = json.load(open(d + "/summary.json"))
        st = s["stages"]
        step = sum(st[k]["seconds_max"] for k in ("sources", "explicit_update", "halo_exchange") if k in st)
        per_step.append(step / s["steps"])
        setup.append(st["shape_functions"]["seconds_max"] + st.get("decomposition", {}).get("seconds_max", 0))
        wall.append(s["wall_s"])
        halo = st.get("halo_exchange", {}).get("seconds_max", 0.0) / s["steps"]
        ranks = s["counts"]["decomposition"]["ranks"]
        pts = s["counts"]["points"]
    return statistics.median(per_step), statistics.median(setup), statistics.median(wall), halo, ranks, pts
base = fig("r1t1")
print(f"scene points: {base[5]}, repetitions: {reps} (medians)")
print(f"{'configuration':<28}{'step [ms]':>10}{'speedup':>9}{'efficiency':>11}{'halo/step [ms]':>15}{'setup [s]':>10}{'wall [s]':>9}")
for name, label, cores in (("r1t1", "1 rank  x 1 thread", 1), ("r2t1", "2 ranks x 1 thread", 2), ("r1t2", "1 rank  x 2 threads", 2)):
    f = fig(name)
    sp = base[0] / f[0]
    print(f"{label:<28}{f[0]*1e3:>10.3f}{sp:>9.2f}{sp/cores*100:>10.1f}%{f[3]*1e3:>15.3f}{f[1]:>10.2f}{f[2]:>9.2f}")
r2 = fig("r2t1")[4]
print("2-rank parts:", ", ".join(f"rank {r['rank']}: {r['owned_points']} points + {r['ghost_points']} ghosts, {r['owned_nodes']} nodes + {r['ghost_nodes']} ghosts" for r in r2))
PY
rm -rf "$OUT"
