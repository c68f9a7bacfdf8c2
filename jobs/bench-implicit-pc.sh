#!/usr/bin/env bash
# KSP/PC pairs on the thermal tangent (issue #15, item 2; docs/accuracy.md, "Implicit step
# cost (issue #15, item 2)"): runs one scene with each pair and each preconditioner reuse, one
# rank, RAYON_NUM_THREADS=1, and prints one table row per run from summary.json (wall_s, the
# assembly and ksp stages, Newton and KSP iterations per step, tangents, PC set-ups, dt cuts,
# max θ). The rows of the docs:
#   bash jobs/bench-implicit-pc.sh tp jobs/scenes/two-particles-ci.toml ""
#   SF="--set laser.source=surface-flux --set laser.profile=gaussian-untruncated"
#   bash jobs/bench-implicit-pc.sh peer10-limited jobs/scenes/peer-halfspace.toml "$SF --set geometry.edge_length_m=1e-5"
#   bash jobs/bench-implicit-pc.sh peer10-galerkin jobs/scenes/peer-halfspace.toml "$SF --set geometry.edge_length_m=1e-5 --set physics.conduction=galerkin" false
#   PCS_LIST="gmres_ilu cg_icc cg_hypre cg_gamg" bash jobs/bench-implicit-pc.sh peer5-galerkin jobs/scenes/peer-halfspace.toml "$SF --set physics.conduction=galerkin" false
#   PCS_LIST="gmres_ilu cg_icc" bash jobs/bench-implicit-pc.sh peer5-limited jobs/scenes/peer-halfspace.toml "$SF"
# usage: bench-implicit-pc.sh LABEL SCENE "SETS" [REUSES (default "false run")]
# BIN (default target/release/meltpoint), PCS_LIST, OUT (default runs/implicit-pc) override.
set -u
BIN=${BIN:-${CARGO_TARGET_DIR:-target}/release/meltpoint}
OUT=${OUT:-runs/implicit-pc}
label=$1; scene=$2; sets=$3; reuses=${4:-"false run"}
export OMPI_ALLOW_RUN_AS_ROOT=1 OMPI_ALLOW_RUN_AS_ROOT_CONFIRM=1 RAYON_NUM_THREADS=${RAYON_NUM_THREADS:-1}
cd "$(dirname "$0")/.."
mkdir -p "$OUT"
declare -A PCS=(
 [gmres_ilu]="-thermal_ksp_type gmres -thermal_pc_type ilu"
 [gmres_hypre]="-thermal_ksp_type gmres -thermal_pc_type hypre"
 [cg_hypre]="-thermal_ksp_type cg -thermal_pc_type hypre"
 [cg_gamg]="-thermal_ksp_type cg -thermal_pc_type gamg"
 [cg_icc]="-thermal_ksp_type cg -thermal_pc_type bjacobi -thermal_sub_pc_type icc"
)
for pc in ${PCS_LIST:-gmres_ilu cg_hypre cg_gamg cg_icc gmres_hypre}; do
 for r in $reuses; do
  out=$OUT/run-$label-$pc-$r
  rm -rf $out
  t0=$(date +%s.%N)
  $BIN run $scene --out $out $sets --set solver.newton.reuse_preconditioner=$r ${PCS[$pc]} > $out.log 2>&1
  rc=$?
  t1=$(date +%s.%N)
  python3 - "$label" "$pc" "$r" "$out" "$rc" "$t0" "$t1" <<'PY'
import json,sys
label,pc,r,out,rc,t0,t1=sys.argv[1:]
w=float(t1)-float(t0)
try:
    s=json.load(open(out+'/summary.json'))
except Exception as e:
    print(f"| {label} | {pc} | {r} | FAILED rc={rc} | | | | | | |"); sys.exit()
c=s['counts']; st=s['stages']; steps=s['steps']
def sec(k):
    v=st.get(k); 
    if v is None: return float('nan')
    return v['seconds_max']
print(f"| {label} | {pc} | {r} | {w:.2f} | {s['wall_s']:.2f} | {sec('assembly'):.2f} | {sec('ksp'):.2f} | {c['newton_iterations']/steps:.2f} | {c['ksp_iterations']/steps:.1f} | {c['tangent_assemblies']} | {c['pc_setups']} | {c['dt_halvings']} | {s['qoi']['max_temperature_K']:.6f} |", flush=True)
PY
 done
done
