#!/usr/bin/env bash
# The README's test command: set up a fresh Debian machine, then format check, clippy, and
# every unit, integration and `mpirun -n N` test of the workspace.
set -euo pipefail
cd "$(dirname "$0")/.."
bash jobs/setup-debian.sh
if [ "$(id -u)" -eq 0 ]; then
  export OMPI_ALLOW_RUN_AS_ROOT=1 OMPI_ALLOW_RUN_AS_ROOT_CONFIRM=1
fi
export CARGO_TERM_COLOR=never
echo "== cargo fmt --check"
cargo fmt --all -- --check
echo "== cargo clippy -D warnings"
cargo clippy --workspace --all-targets --quiet -- -D warnings
echo "== cargo test --workspace"
cargo test --workspace --no-fail-fast
