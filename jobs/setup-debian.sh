#!/usr/bin/env bash
# Installs everything meltpoint needs on a fresh Debian 12 machine. Idempotent: packages that
# are already installed are skipped, and nothing is downloaded when all are present.
set -euo pipefail

PACKAGES=(
  petsc-dev libopenmpi-dev openmpi-bin libhdf5-openmpi-dev hdf5-tools
  libclang-dev clang pkg-config cmake
  gmsh
  paraview python3-paraview xvfb xauth
  fonts-dejavu-core libfontconfig1-dev libfreetype6-dev
  slurm-wlm munge
)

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
