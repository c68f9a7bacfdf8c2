#!/usr/bin/env bash
# Peer benchmark (issue 15, item 4): meltpoint against FEniCSx (dolfinx 0.5, P1, backward
# Euler, CG + BoomerAMG) on one moving-Gaussian half-space problem with constant properties,
# both against the exact Green's-function solution (jobs/peer/exact.py). Prints the error at
# the probes against the wall time of each whole run, writes runs/peer/peer.csv,
# runs/peer/probes.csv and runs/peer/pareto.png (error against wall time).
#
#   bash jobs/bench-peer.sh [options]             # ~3 min on the 2-core machine
#     --scene FILE            default jobs/scenes/peer-halfspace.toml (…-ci.toml: seconds)
#     --meltpoint-edges LIST  comma-separated edge lengths [m], default 1e-5,6.6666666666666667e-6,5e-6
#     --fenicsx-edges LIST    the same for FEniCSx (P1 cell size)
#     --dt S                  time step of both codes (default: the scene's)
#     --ranks LIST            MPI rank counts, default 1 (e.g. 1,2)
#     --meltpoint-forms LIST  meltpoint's source forms, default layer,surface (also: layer-on-body, surface-galerkin):
#                             the scene's gaussian layer, the (5.4) surface flux, the layer at the
#                             beam's power on the body
#     --no-dt-check           skip FEniCSx at its finest edge with dt/2 (the time-step error)
#     --repeat N              runs per configuration, interleaved; the fastest counts (default 3)
#     --out DIR               default runs/peer
# Edges that divide 20 µm (20/n µm) put every probe on a grid vertex; others interpolate.
# Installs the optional FEniCSx set (jobs/setup-debian.sh --peer) if it is missing; uses
# Debian's /usr/bin/python3 (the FEniCSx modules are Debian's).
set -euo pipefail
cd "$(dirname "$0")/.."
bash jobs/setup-debian.sh --peer
if [ "$(id -u)" -eq 0 ]; then
  export OMPI_ALLOW_RUN_AS_ROOT=1 OMPI_ALLOW_RUN_AS_ROOT_CONFIRM=1
fi
cargo build --release --quiet --bin meltpoint
BIN=${CARGO_TARGET_DIR:-target}/release/meltpoint
exec /usr/bin/python3 jobs/peer/bench.py --bin "$BIN" "$@"
