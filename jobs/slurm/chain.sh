#!/usr/bin/env bash
# A chain of Slurm jobs for one meltpoint run that is longer than a job's time limit. Submits
# the first job (jobs/slurm/chain.sbatch); each job runs meltpoint until Slurm's warning signal
# shortly before the limit, which the job forwards to meltpoint: meltpoint finishes its step,
# writes a checkpoint and exits with status 3, and the job submits the next one with
# `--restart OUT/checkpoints/latest.h5`. Status 0 ends the chain; any other status ends it
# with an error.
#
#   jobs/slurm/chain.sh [options] SCENE|CHECKPOINT.h5 RANKS WALL OUT [meltpoint/PETSc options...]
#
#   SCENE          a scene (.toml); a checkpoint (.h5) continues a run (e.g. a broken chain)
#   RANKS          MPI ranks (sbatch --ntasks)
#   WALL           time limit of each job, in Slurm's format (MIN, MIN:SEC, H:MM:SS, D-H:MM)
#   OUT            meltpoint's --out directory; the chain's logs go to OUT/chain/
#   options after OUT go to `meltpoint run` (PETSc options to every job; --set only to the
#                  first: its checkpoints hold the resolved scene)
#
# options:
#   --lead S              send the signal S seconds before the limit (default: WALL/10, at
#                         least 20 and at most 600). Slurm sends it from a check every 30 s or
#                         more, so it may come ~30 s early or, on a busy controller, some
#                         seconds late: S must cover that, one step and a checkpoint.
#   --launcher L          mpirun (default) or srun (set SLURM_MPI_TYPE, e.g. pmix, if the
#                         cluster has no MpiDefault)
#   --checkpoint-wall S   also checkpoint every S s of wall time (output.checkpoint_wall_s),
#                         and let a job that reached its time limit without stopping (the
#                         signal came too late or not at all) continue from its newest
#                         checkpoint instead of ending the chain (a scene that sets
#                         output.checkpoint_wall_s itself: pass the same S to get this)
#   --max-jobs N          end the chain with an error after N jobs (default 100)
#   --bin PATH            the meltpoint binary (default: target/release/meltpoint)
#   --name NAME           Slurm job name (default: mp-<basename of OUT>)
#
# Other sbatch settings (partition, account, cpus per task) come from sbatch's environment
# variables: SBATCH_PARTITION, SBATCH_ACCOUNT, SLURM_CPUS_PER_TASK, ... Create OUT/chain/STOP
# to end the chain after the running job. Prints the first job's id.
set -euo pipefail

here=$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)

die() {
  echo "chain: error: $*" >&2
  exit 2
}

usage() {
  {
    echo "usage: jobs/slurm/chain.sh [options] SCENE|CHECKPOINT.h5 RANKS WALL OUT [meltpoint options...]"
    sed -n '/^#   SCENE  /,/^# Other sbatch/p' "${BASH_SOURCE[0]}" | sed '$d' | sed 's/^# \{0,1\}//'
  } >&2
  exit 2
}

# Seconds of a Slurm time limit: MIN, MIN:SEC, H:MM:SS, D-H, D-H:MM, D-H:MM:SS.
wall_seconds() {
  local t=$1 d=0 rest h=0 m=0 s=0
  [[ $t =~ ^[0-9]+(-[0-9]+)?(:[0-9]+){0,2}$ ]] || return 1
  if [[ $t == *-* ]]; then
    d=${t%%-*}
    rest=${t#*-}
    IFS=: read -r h m s <<<"$rest"
  else
    local parts
    IFS=: read -r -a parts <<<"$t"
    case ${#parts[@]} in
      1) m=${parts[0]} ;;
      2) m=${parts[0]} s=${parts[1]} ;;
      3) h=${parts[0]} m=${parts[1]} s=${parts[2]} ;;
    esac
  fi
  echo $((10#$d * 86400 + 10#${h:-0} * 3600 + 10#${m:-0} * 60 + 10#${s:-0}))
}

# Submit link LINK of the chain whose configuration is in CONF, starting from FROM (a scene or
# a checkpoint). Prints the job id.
submit() {
  local conf=$1 link=$2 from=$3
  # shellcheck source=/dev/null
  source "$conf"
  local opts=(
    --parsable
    --job-name="$CHAIN_NAME"
    --ntasks="$CHAIN_RANKS"
    --time="$CHAIN_WALL"
    --signal="B:USR1@$CHAIN_LEAD_S"
    --output="$CHAIN_OUT/chain/slurm-%j.out"
    --open-mode=append
  )
  local id
  if ! id=$(sbatch "${opts[@]}" "$CHAIN_HERE/chain.sbatch" "$conf" "$link" "$from"); then
    echo "chain: error: sbatch failed for link $link" >&2
    return 1
  fi
  id=${id%%;*}
  echo "$id"
}

if [[ ${1:-} == --submit ]]; then
  # Internal: a job of the chain submits the next one.
  [[ $# -eq 4 ]] || die "--submit CONF LINK FROM"
  submit "$2" "$3" "$4"
  exit
fi

lead=""
launcher=mpirun
ckwall=""
max_jobs=100
bin=""
name=""
while [[ $# -gt 0 ]]; do
  case $1 in
    --lead) lead=${2:?--lead needs seconds}; shift 2 ;;
    --launcher) launcher=${2:?--launcher needs mpirun or srun}; shift 2 ;;
    --checkpoint-wall) ckwall=${2:?--checkpoint-wall needs seconds}; shift 2 ;;
    --max-jobs) max_jobs=${2:?--max-jobs needs a number}; shift 2 ;;
    --bin) bin=${2:?--bin needs a path}; shift 2 ;;
    --name) name=${2:?--name needs a name}; shift 2 ;;
    -h | --help) usage ;;
    --) shift; break ;;
    -*) die "unknown option $1 (see --help)" ;;
    *) break ;;
  esac
done
[[ $# -ge 4 ]] || usage
from=$1 ranks=$2 wall=$3 out=$4
shift 4
extra=("$@")
for a in "${extra[@]}"; do
  case $a in
    --out | --out=* | --restart | --restart=*) die "$a: the chain sets meltpoint's --out and --restart itself" ;;
  esac
done

[[ -f $from ]] || die "SCENE or CHECKPOINT $from: no such file"
from=$(realpath "$from")
case $from in
  *.toml | *.h5) ;;
  *) die "SCENE|CHECKPOINT $from: expected a .toml scene or an .h5 checkpoint" ;;
esac
[[ $ranks =~ ^[1-9][0-9]*$ ]] || die "RANKS $ranks: expected a positive integer"
wall_s=$(wall_seconds "$wall") || die "WALL $wall: expected MIN, MIN:SEC, H:MM:SS or D-H:MM:SS"
[[ $wall_s -ge 60 ]] || die "WALL $wall: Slurm's smallest time limit is 1 minute"
if [[ -z $lead ]]; then
  lead=$((wall_s / 10))
  ((lead < 20)) && lead=20
  ((lead > 600)) && lead=600
fi
[[ $lead =~ ^[0-9]+$ && $lead -gt 0 ]] || die "--lead $lead: expected positive seconds"
((lead < wall_s)) || die "--lead $lead s: must be shorter than WALL ($wall_s s)"
if ((lead + 30 >= wall_s)); then
  echo "chain: warning: --lead $lead s + Slurm's 30 s check period reaches the start of a" \
    "$wall_s s job: a job may stop right after it started" >&2
fi
case $launcher in mpirun | srun) ;; *) die "--launcher $launcher: expected mpirun or srun" ;; esac
if [[ -n $ckwall ]]; then
  [[ $ckwall =~ ^[0-9]+([.][0-9]+)?$ ]] || die "--checkpoint-wall $ckwall: expected seconds"
  extra+=(--set "output.checkpoint_wall_s=$ckwall")
fi
[[ $max_jobs =~ ^[1-9][0-9]*$ ]] || die "--max-jobs $max_jobs: expected a positive integer"
if [[ -z $bin ]]; then
  bin=$here/../../target/release/meltpoint
fi
[[ -x $bin ]] || die "meltpoint binary $bin not found: cargo build --release (or --bin PATH)"
bin=$(realpath "$bin")
out=$(realpath -m "$out")
[[ -n $name ]] || name=mp-$(basename "$out")

command -v sbatch >/dev/null || die "sbatch not found: is Slurm installed (and SLURM_CONF set)?"
mkdir -p "$out/chain" || die "cannot create $out/chain"
rm -f "$out/chain/STOP"
conf=$out/chain/config
{
  echo "# meltpoint chain configuration, written by jobs/slurm/chain.sh on $(date -Is)"
  printf 'CHAIN_HERE=%q\n' "$here"
  printf 'CHAIN_BIN=%q\n' "$bin"
  printf 'CHAIN_RANKS=%q\n' "$ranks"
  printf 'CHAIN_WALL=%q\n' "$wall"
  printf 'CHAIN_WALL_S=%q\n' "$wall_s"
  printf 'CHAIN_LEAD_S=%q\n' "$lead"
  printf 'CHAIN_OUT=%q\n' "$out"
  printf 'CHAIN_NAME=%q\n' "$name"
  printf 'CHAIN_LAUNCHER=%q\n' "$launcher"
  printf 'CHAIN_CKWALL=%q\n' "$ckwall"
  printf 'CHAIN_MAX_JOBS=%q\n' "$max_jobs"
  printf 'CHAIN_EXTRA=('
  if ((${#extra[@]})); then printf ' %q' "${extra[@]}"; fi
  printf ' )\n'
} >"$conf"

id=$(submit "$conf" 1 "$from") || exit 1
echo "chain: submitted job $id (link 1: $ranks ranks, $wall_s s limit, signal $lead s before); log $out/chain/chain.log" >&2
echo "$id"
