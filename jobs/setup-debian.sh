#!/usr/bin/env bash
# Installs everything meltpoint needs on a fresh Debian 12 machine. Idempotent: packages that
# are already installed are skipped, and nothing is downloaded when all are present.
#
#   bash jobs/setup-debian.sh           # what the build, the tests and the plots need
#   bash jobs/setup-debian.sh --peer    # also the peer benchmark's FEniCSx stack (jobs/bench-peer.sh):
#                                       # python3-dolfinx python3-matplotlib python3-scipy
#                                       # (or MELTPOINT_PEER=1). The default set-up never installs them.
set -euo pipefail

PEER=${MELTPOINT_PEER:-0}
for a in "$@"; do
  case "$a" in
    --peer) PEER=1 ;;
    *) echo "setup-debian: unknown option $a (known: --peer)" >&2; exit 2 ;;
  esac
done

PACKAGES=(
  petsc-dev libopenmpi-dev openmpi-bin libhdf5-openmpi-dev hdf5-tools
  libclang-dev clang pkg-config cmake
  gmsh
  paraview python3-paraview xvfb xauth
  fonts-dejavu-core libfontconfig1-dev libfreetype6-dev
  slurm-wlm munge
  liggghts
)
# Optional: the FEM peer (FEniCSx/dolfinx 0.5 on bookworm), the plot and the quadrature of
# jobs/bench-peer.sh. They are Debian's Python 3 modules, for /usr/bin/python3.
PEER_PACKAGES=(python3-dolfinx python3-matplotlib python3-scipy)
if [ "$PEER" = 1 ]; then
  PACKAGES+=("${PEER_PACKAGES[@]}")
fi

missing=()
for p in "${PACKAGES[@]}"; do
  if ! dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed"; then
    missing+=("$p")
  fi
done

if [ ${#missing[@]} -eq 0 ]; then
  echo "setup-debian: all ${#PACKAGES[@]} packages present"
else
  echo "setup-debian: installing ${missing[*]}"
  SUDO=""
  if [ "$(id -u)" -ne 0 ]; then SUDO="sudo"; fi
  export DEBIAN_FRONTEND=noninteractive
  $SUDO apt-get update -qq
  $SUDO apt-get install -y -qq --no-install-recommends "${missing[@]}"
fi

# The OpenMPI flavour of HDF5 must be the one pkg-config reports (a serial libhdf5-dev can
# flip the alternative).
if ! pkg-config --libs hdf5 2>/dev/null | grep -q openmpi; then
  echo "setup-debian: warning: pkg-config hdf5 is not the OpenMPI flavour:" \
       "$(pkg-config --libs hdf5 2>/dev/null || echo none)" >&2
fi
