#!/usr/bin/env bash
# The README's main job on a machine it shares (issue #18, item 5): its wall time alone and
# beside busy competing processes, with meltpoint's launch defaults (one thread per core and
# rank, Open MPI yielding when idle) and with the launch of sessions 1-7 (2 rayon threads per
# rank, busy-polling MPI). Prints every run and the ratios; docs/parallel.md has the figures.
#   bash jobs/bench-shared.sh [--busy N] [--repeat R] [--scene SCENE]
set -euo pipefail
cd "$(dirname "$0")/.."
BUSY=1
REPEAT=3
SCENE=jobs/scenes/two-particles-ci.toml
while [ $# -gt 0 ]; do
  case "$1" in
    --busy) BUSY=$2; shift 2 ;;
    --repeat) REPEAT=$2; shift 2 ;;
    --scene) SCENE=$2; shift 2 ;;
    *) echo "unknown option $1" >&2; exit 2 ;;
  esac
done
if [ "$(id -u)" -eq 0 ]; then
  export OMPI_ALLOW_RUN_AS_ROOT=1 OMPI_ALLOW_RUN_AS_ROOT_CONFIRM=1
fi
cargo build --release --quiet
BIN=target/release/meltpoint
OUT=$(mktemp -d)
PIDS=()
stop_busy() {
  for p in "${PIDS[@]:-}"; do [ -n "$p" ] && kill "$p" 2>/dev/null || true; done
  PIDS=()
}
trap 'stop_busy; rm -rf "$OUT"' EXIT

# One run of the main job; prints its wall time in seconds. $1 = defaults | legacy.
run_once() {
  local t0 t1
  rm -rf "$OUT/run"
  t0=$(date +%s.%N)
  if [ "$1" = legacy ]; then
    env -u RAYON_NUM_THREADS RAYON_NUM_THREADS=2 OMPI_MCA_mpi_yield_when_idle=0 \
      mpirun -n 2 --bind-to none "$BIN" run "$SCENE" --out "$OUT/run" >"$OUT/log" 2>&1
  else
    env -u RAYON_NUM_THREADS -u OMPI_MCA_mpi_yield_when_idle \
      mpirun -n 2 --bind-to none "$BIN" run "$SCENE" --out "$OUT/run" >"$OUT/log" 2>&1
  fi
  t1=$(date +%s.%N)
  echo "$t1 - $t0" | bc
}

median() { sort -g | awk '{a[NR]=$1} END {print (NR % 2) ? a[(NR + 1) / 2] : (a[NR / 2] + a[NR / 2 + 1]) / 2}'; }

declare -A T
echo "scene $SCENE, $(nproc) cores, $BUSY busy process(es), $REPEAT repetitions (median)"
for phase in quiet busy; do
  if [ "$phase" = busy ]; then
    for _ in $(seq "$BUSY"); do
      (while :; do :; done) &
      PIDS+=($!)
    done
  fi
  for cfg in defaults legacy; do
    times=()
    for _ in $(seq "$REPEAT"); do
      times+=("$(run_once "$cfg")")
    done
    T[$phase-$cfg]=$(printf '%s\n' "${times[@]}" | median)
    printf '%-6s %-9s runs [s]: %s  median %.2f s  load %s\n' "$phase" "$cfg" "${times[*]}" "${T[$phase-$cfg]}" \
      "$(cut -d' ' -f1 /proc/loadavg)"
  done
  stop_busy
done
ratio() { echo "scale=2; $1 / $2" | bc; }
echo "busy/quiet, defaults: $(ratio "${T[busy-defaults]}" "${T[quiet-defaults]}")  (goal <= 2)"
echo "busy/quiet, legacy  : $(ratio "${T[busy-legacy]}" "${T[quiet-legacy]}")"
echo "legacy/defaults busy: $(ratio "${T[busy-legacy]}" "${T[busy-defaults]}")"
