#!/usr/bin/env bash
# The README's main job: set up a fresh Debian machine, build meltpoint in release mode and
# run the default scene on 2 MPI ranks. Output goes to runs/<scene name>/.
#   bash jobs/run.sh [SCENE] [extra meltpoint/PETSc options...]
set -euo pipefail
cd "$(dirname "$0")/.."
bash jobs/setup-debian.sh
SCENE=${1:-jobs/scenes/two-particles-ci.toml}
shift || true
if [ "$(id -u)" -eq 0 ]; then
  export OMPI_ALLOW_RUN_AS_ROOT=1 OMPI_ALLOW_RUN_AS_ROOT_CONFIRM=1
fi
cargo build --release --quiet
name=$(basename "$SCENE" .toml)
target/release/meltpoint check "$SCENE"
mpirun -n 2 --bind-to none target/release/meltpoint run "$SCENE" --out "runs/$name" "$@"
