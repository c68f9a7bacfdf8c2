#!/bin/bash
# Slurm job for a meltpoint run on a cluster. Build first on a login node with the cluster's
# MPI, PETSc and parallel HDF5 (modules or Spack), e.g.
#   module load openmpi petsc hdf5/parallel       # or: spack load petsc hdf5+mpi
#   export PETSC_DIR=... PETSC_ARCH=...  HDF5_DIR=...
#   cargo build --release
# then: sbatch jobs/slurm/run.sbatch jobs/scenes/two-particles.toml
# For a run longer than one job's time limit use jobs/slurm/chain.sh (a chain of jobs).
#SBATCH --job-name=meltpoint
#SBATCH --nodes=1
#SBATCH --ntasks-per-node=16
#SBATCH --cpus-per-task=1
#SBATCH --time=04:00:00
# Ask Slurm to send SIGUSR1 to the job step (srun's tasks, i.e. meltpoint) about 10 minutes
# before the limit: meltpoint checkpoints and exits with status 3. Not `B:`, which signals only
# this batch shell (it would die of the signal and never pass it on).
#SBATCH --signal=USR1@600
set -euo pipefail
SCENE=${1:?usage: sbatch run.sbatch SCENE [options]}
shift
OUT=runs/$(basename "$SCENE" .toml)-$SLURM_JOB_ID
export RAYON_NUM_THREADS=${SLURM_CPUS_PER_TASK:-1}
srun target/release/meltpoint run "$SCENE" --out "$OUT" "$@"
