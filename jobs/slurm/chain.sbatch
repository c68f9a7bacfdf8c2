#!/usr/bin/env bash
#SBATCH --job-name=meltpoint-chain
# One job ("link") of a meltpoint chain. Submit the chain with jobs/slurm/chain.sh, which
# passes the options below; this script is not meant to be submitted by hand.
#   sbatch --ntasks=RANKS --time=WALL --signal=B:USR1@LEAD chain.sbatch CONF LINK FROM
#
# Slurm's warning signal goes to this batch shell only (`B:`), never to mpirun or meltpoint.
# The shell traps it and forwards SIGUSR1 to the launcher (mpirun and srun both pass SIGUSR1 on
# to every rank) once meltpoint has printed its banner, i.e. installed its signal handlers (a
# signal before that would kill it). meltpoint then finishes its step, writes a checkpoint and
# exits with status 3, and this job submits the next link with
# `--restart OUT/checkpoints/latest.h5`. Status 0 ends the chain; any other status ends it with
# an error (unless --checkpoint-wall was given and the job reached its time limit: then the
# next link continues from the newest checkpoint, if this link wrote one).
#
# One line per event goes to OUT/chain/chain.log:
#   <date> link=N job=ID event=start from=PATH
#   <date> link=N job=ID event=stopped status=3 checkpoint=chk_NNNNNN.h5 next=ID
#   <date> link=N job=ID event=timeout status=S checkpoint=chk_NNNNNN.h5 next=ID
#   <date> link=N job=ID event=done status=0
#   <date> link=N job=ID event=error status=S reason="..."
set -uo pipefail

conf=${1:-} link=${2:-} from=${3:-}
if [[ -z ${SLURM_JOB_ID:-} || -z $conf || -z $link || -z $from ]]; then
  echo "chain.sbatch: a job of a chain: submit with jobs/slurm/chain.sh (see there)" >&2
  exit 2
fi
# shellcheck source=/dev/null
if ! source "$conf"; then
  echo "chain.sbatch: error: cannot read the chain configuration $conf" >&2
  exit 2
fi
job=$SLURM_JOB_ID
log=$CHAIN_OUT/chain/chain.log
# This job's output file (chain.sh submits with --output=OUT/chain/slurm-%j.out).
own_output=$CHAIN_OUT/chain/slurm-$job.out

note() {
  local line
  line="$(date -Is) link=$link job=$job $*"
  echo "$line" >>"$log"
  echo "chain: $line"
}
fail() {
  note "event=error $*"
  exit 1
}
latest() {
  readlink "$CHAIN_OUT/checkpoints/latest.h5" 2>/dev/null || true
}

# Signals. The flags are set in the traps; the loop below acts on them.
pending=0 # a SIGUSR1 to forward once meltpoint is ready
got_term=0
trap 'pending=1' USR1
trap 'got_term=1' TERM

note "event=start from=$from ranks=$CHAIN_RANKS wall_s=$CHAIN_WALL_S lead_s=$CHAIN_LEAD_S"

export RAYON_NUM_THREADS=${RAYON_NUM_THREADS:-${SLURM_CPUS_PER_TASK:-1}}
if [[ $(id -u) -eq 0 ]]; then
  export OMPI_ALLOW_RUN_AS_ROOT=1 OMPI_ALLOW_RUN_AS_ROOT_CONFIRM=1
fi
args=()
case $from in
  *.h5)
    args=(--restart "$from")
    if ((link > 1)); then
      # The checkpoint holds the resolved scene: --set options of the first link are in it
      # already (and a restart refuses geometry.*, discretization.*, material.*, time.dt_s).
      skip=0
      for a in "${CHAIN_EXTRA[@]}"; do
        if ((skip)); then skip=0; continue; fi
        case $a in
          --set) skip=1 ;;
          --set=*) ;;
          *) args+=("$a") ;;
        esac
      done
    else
      args+=("${CHAIN_EXTRA[@]}")
    fi
    ;;
  *) args=("$from" "${CHAIN_EXTRA[@]}") ;;
esac
case $CHAIN_LAUNCHER in
  mpirun)
    launch=(mpirun -n "$CHAIN_RANKS")
    # mpirun binds each rank to one core: rayon threads need the ranks unbound.
    if ((RAYON_NUM_THREADS > 1)); then launch+=(--bind-to none); fi
    ;;
  srun) launch=(srun -n "$CHAIN_RANKS") ;;
  *) fail "status=2 reason=\"unknown launcher $CHAIN_LAUNCHER\"" ;;
esac
before=$(latest)

"${launch[@]}" "$CHAIN_BIN" run "${args[@]}" --out "$CHAIN_OUT" &
pid=$!
echo "chain: launcher pid $pid: ${launch[*]} $CHAIN_BIN run ${args[*]} --out $CHAIN_OUT"

# meltpoint's first line (rank 0, after every rank installed its handlers).
ready() { grep -q -m1 '^meltpoint ' "$own_output" 2>/dev/null; }

term_forwarded=0
while kill -0 "$pid" 2>/dev/null; do
  if ((pending)) && ready; then
    echo "chain: $(date -Is) forwarding SIGUSR1 to the launcher (pid $pid)"
    kill -USR1 "$pid" 2>/dev/null || true
    pending=0
  fi
  if ((got_term && !term_forwarded)); then
    echo "chain: $(date -Is) SIGTERM (time limit or scancel): forwarding it"
    kill -TERM "$pid" 2>/dev/null || true
    term_forwarded=1
  fi
  sleep 1
done
# Reap it; a trap that fires during `wait` returns early with 128+signal.
while :; do
  wait "$pid"
  rc=$?
  kill -0 "$pid" 2>/dev/null || break
done
after=$(latest)
# A SIGTERM at the time limit (Slurm then reports the reason TimeLimit), not from scancel.
at_limit=0
if ((got_term)); then
  reason=$(squeue -h -j "$job" -o %r 2>/dev/null || true)
  if [[ $reason == TimeLimit ]] || ((SECONDS >= CHAIN_WALL_S - 10)); then at_limit=1; fi
  echo "chain: SIGTERM after $SECONDS s, Slurm's reason: ${reason:-none}"
fi

resubmit() {
  local event=$1
  if [[ -z $after || $after == "$before" ]]; then
    fail "status=$rc reason=\"no new checkpoint in $CHAIN_OUT/checkpoints (latest: ${after:-none})\""
  fi
  if [[ -e $CHAIN_OUT/chain/STOP ]]; then
    note "event=halted status=$rc checkpoint=$after reason=\"$CHAIN_OUT/chain/STOP exists\""
    exit 0
  fi
  if ((link >= CHAIN_MAX_JOBS)); then
    fail "status=$rc checkpoint=$after reason=\"the run is not done after --max-jobs $CHAIN_MAX_JOBS jobs\""
  fi
  local next
  if ! next=$(bash "$CHAIN_HERE/chain.sh" --submit "$conf" $((link + 1)) "$CHAIN_OUT/checkpoints/latest.h5"); then
    fail "status=$rc checkpoint=$after reason=\"sbatch of the next link failed\""
  fi
  note "event=$event status=$rc checkpoint=$after next=$next"
  exit 0
}

case $rc in
  0)
    note "event=done status=0 summary=$CHAIN_OUT/summary.json"
    exit 0
    ;;
  3)
    if ((got_term && !at_limit)); then
      fail "status=3 checkpoint=$after reason=\"SIGTERM before the time limit (scancel?): chain ended\""
    fi
    if ((at_limit)); then
      echo "chain: warning: meltpoint stopped at the time limit (SIGTERM), not by the warning signal: raise --lead" >&2
    fi
    resubmit stopped
    ;;
  *)
    if ((at_limit)) && [[ -n $CHAIN_CKWALL ]]; then
      resubmit timeout
    fi
    if ((at_limit)); then
      fail "status=$rc reason=\"reached the time limit before the signal: raise --lead, or use --checkpoint-wall\""
    fi
    fail "status=$rc reason=\"meltpoint failed (see $own_output)\""
    ;;
esac
