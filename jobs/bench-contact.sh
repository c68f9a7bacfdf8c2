#!/usr/bin/env bash
# Issue #14, item 3: heat through a sphere-plate neck, separately meshed bodies (meltpoint's
# TetGen sphere and box, coupled only by supports that reach across) against one conforming
# gmsh mesh of their union. Uniform heating (0.1 W over both bodies), constant SS316L-like
# properties, plate bottom held at 300 K, implicit to steady state (12 ms); the steady rise
# of the hottest node (the sphere top) measures the neck's resistance in series with the
# plate's. Prints one row per edge length; docs/accuracy.md has the table.
#   bash jobs/bench-contact.sh [EDGES_UM...]      (default 10 8 6 5 4)
set -euo pipefail
cd "$(dirname "$0")/.."
EDGES=("$@")
[ ${#EDGES[@]} -eq 0 ] && EDGES=(10 8 6 5 4)
if [ "$(id -u)" -eq 0 ]; then
  export OMPI_ALLOW_RUN_AS_ROOT=1 OMPI_ALLOW_RUN_AS_ROOT_CONFIRM=1
fi
cargo build --release --quiet
BIN=$PWD/target/release/meltpoint
W=$(mktemp -d)
trap 'rm -rf "$W"' EXIT
D=$(python3 -c "import math; print(math.sqrt(20**2 - 5**2))")
common() {
  cat <<TOML
[material]
initial_temperature_K = 300.0
[material.constant]
density_kg_m3 = 8000.0
conductivity_W_mK = 20.0
heat_capacity_J_kgK = 500.0
[heating]
power_W = 0.1
[time]
end_s = 1.2e-2
dt_s = 5e-5
scheme = "implicit"
[physics]
conduction = "galerkin"
[output]
qoi_every_steps = 16
fields_every_steps = 0
TOML
}
rise() { python3 -c "import csv,sys; r=list(csv.reader(open(sys.argv[1]))); print(float(r[-1][2]) - 300.0)" "$1"; }
printf '%8s %10s %10s %14s %8s %8s %8s %12s %12s\n' "h [um]" "nodes conf" "nodes sep" "rise conf [K]" "sep 0" "sep +10nm" "sep -10nm" "min sep/conf" "max sep/conf"
for h in "${EDGES[@]}"; do
  gmsh -3 jobs/contact/sphere-neck-plate.geo -setnumber h "$h" -o "$W/neck$h.msh" -format msh41 >"$W/gmsh$h.log" 2>&1
  { printf 'title = "neck, conforming, h = %s um"\n[geometry]\nedge_length_m = %se-6\n' "$h" "$h"
    printf '[[geometry.mesh]]\nname = "union"\nfile = "neck%s.msh"\nscale_to_m = 1e-6\n' "$h"
    printf '[[boundary.fixed]]\nbody = "union"\nface = "z-"\ntemperature_K = 300.0\n'
    common; } >"$W/conf$h.toml"
  for j in 0 1 2; do
    # The same neck with the sphere moved sideways by 0, +10, -10 nm: the separately meshed
    # contact's sensitivity to where TetGen's nodes fall (the neck itself is unchanged).
    x=$(python3 -c "print(40 + [0, 0.01, -0.01][$j])")
    { printf 'title = "neck, separate bodies, h = %s um"\n[geometry]\nedge_length_m = %se-6\n' "$h" "$h"
      printf '[[geometry.box]]\nname = "plate"\nmin_m = [0.0, 0.0, 0.0]\nmax_m = [80e-6, 80e-6, 40e-6]\n'
      printf '[[geometry.sphere]]\nname = "p"\ncenter_m = [%se-6, 40e-6, %se-6]\nradius_m = 20e-6\n' "$x" "$(python3 -c "print(40 + $D)")"
      printf '[[boundary.fixed]]\nbody = "plate"\nface = "z-"\ntemperature_K = 300.0\n'
      common; } >"$W/sep$h-$j.toml"
  done
  (cd "$W" && "$BIN" run "conf$h.toml" --out "out-conf$h" >"conf$h.log" 2>&1)
  rs=()
  for j in 0 1 2; do
    (cd "$W" && "$BIN" run "sep$h-$j.toml" --out "out-sep$h-$j" >"sep$h-$j.log" 2>&1)
    rs+=("$(rise "$W/out-sep$h-$j/qoi.csv")")
  done
  nc=$(python3 -c "import json,sys; print(json.load(open(sys.argv[1]))['counts']['nodes'])" "$W/out-conf$h/summary.json")
  ns=$(python3 -c "import json,sys; print(json.load(open(sys.argv[1]))['counts']['nodes'])" "$W/out-sep$h-0/summary.json")
  rc=$(rise "$W/out-conf$h/qoi.csv")
  printf '%8s %10s %10s %14.3f %8.3f %8.3f %8.3f %12.4f %12.4f\n' "$h" "$nc" "$ns" "$rc" "${rs[@]}" \
    "$(python3 -c "print(min(${rs[0]}, ${rs[1]}, ${rs[2]}) / $rc)")" "$(python3 -c "print(max(${rs[0]}, ${rs[1]}, ${rs[2]}) / $rc)")"
done
