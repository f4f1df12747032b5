#!/bin/bash
# The paper's 2D shear cell (built-in scene shear_cell: 357 grains, t = 400 s) under Slurm, as a
# chain of jobs: Slurm signals the job a lead time before its limit, the run writes a final
# checkpoint and exits, and the job resubmits itself to continue from that checkpoint.
#
#   sbatch jobs/shear_cell.sbatch                         DCDEM, Np = 90 (the scene as in the paper)
#   METHOD=dem sbatch jobs/shear_cell.sbatch               standard DEM
#   sbatch --ntasks=4 --time=08:00:00 jobs/shear_cell.sbatch
#   PDCDEM_SET="time.t_end=20 dcdem.points=30" sbatch jobs/shear_cell.sbatch    any scene keys
#
# Variables (exported to every job of the chain):
#   METHOD            dcdem (default) or dem
#   PDCDEM_SET        extra scene overrides, space-separated KEY=VALUE
#   PDCDEM_OUT        output folder (default $ROOT/out/jobs/shear_cell-METHOD-<first job id>)
#   PDCDEM_RESTART    checkpoint to continue from (set by the chain; set it to continue by hand)
#   PDCDEM_CHAIN_MAX  most jobs in one chain (default 50)
#   PDCDEM_SRUN_MPI, PDCDEM_PYTHON, PDCDEM_CACHE_DIR: see jobs/lib.sh and jobs/README.md
# The signal lead time is the --signal line below (or SBATCH_SIGNAL, which the chain inherits).
#
#SBATCH --job-name=shear_cell
#SBATCH --ntasks=2
#SBATCH --cpus-per-task=1
#SBATCH --time=04:00:00
#SBATCH --signal=B:USR1@300
#SBATCH --output=%x-%j.out
set -euo pipefail

job_field() { # the first FIELD=value of this job's record
    scontrol show job -o "$SLURM_JOB_ID" | awk -v k="$1=" '{for (i = 1; i <= NF; i++) if (!n && index($i, k) == 1) {print substr($i, length(k) + 1); n = 1}}'
}
# the script's own path: Slurm runs a copy from its spool folder
self="$(job_field Command)"
ROOT="${PDCDEM_ROOT:-$(cd "$(dirname "$self")/.." && pwd)}"
# shellcheck source=jobs/lib.sh
source "$ROOT/jobs/lib.sh"

METHOD="${METHOD:-dcdem}"
[[ $METHOD == dem || $METHOD == dcdem ]] || die "METHOD=$METHOD: use dem or dcdem"
sets_from_env
SETS=(--set "scene.method=$METHOD" --set output.progress=false "${SETS[@]}")
export METHOD PDCDEM_ROOT="$ROOT"
export PDCDEM_OUT="${PDCDEM_OUT:-$ROOT/out/jobs/shear_cell-$METHOD-$SLURM_JOB_ID}"
export PDCDEM_CHAIN_LINK=$((${PDCDEM_CHAIN_LINK:-0} + 1))
CHAIN_MAX="${PDCDEM_CHAIN_MAX:-50}"
mkdir -p "$PDCDEM_OUT"

step_of() { "$PY" -c 'import h5py, sys; print(int(h5py.File(sys.argv[1], "r").attrs["step"]))' "$1"; }
# a continued run appends to the snapshot file next to its checkpoint (so no -o)
if [[ -n ${PDCDEM_RESTART:-} ]]; then
    [[ -f $PDCDEM_RESTART ]] || die "PDCDEM_RESTART=$PDCDEM_RESTART: no such checkpoint"
    run=(run shear_cell "${SETS[@]}" --restart "$PDCDEM_RESTART")
    start_step=$(step_of "$PDCDEM_RESTART") # the checkpoint is replaced in place: read it now
else
    run=(run shear_cell "${SETS[@]}" -o "$PDCDEM_OUT")
fi
log "job $SLURM_JOB_ID, link $PDCDEM_CHAIN_LINK of the chain, $SLURM_NTASKS task(s), method $METHOD," \
    "output $PDCDEM_OUT${PDCDEM_RESTART:+, continuing from $PDCDEM_RESTART}"

# Slurm's warning signal reaches this shell only (B:). It is passed on as SIGTERM to the run's
# tasks (scancel signals the job steps, not this shell; srun itself would end the step on a
# TERM), which makes pdcdem stop all ranks at one step, write a final checkpoint and exit 0.
# It is passed on once the run has printed its start line ("N rank(s), dt = ..."): a TERM
# that reached Python before pdcdem's handler (interpreter start, imports) would just kill it.
warned=0
trap 'warned=1' USR1
stdout_file="$(job_field StdOut)"
run_started() { grep -q ' rank(s), dt = ' "$stdout_file" 2>/dev/null; }

warm_up shear_cell "${SETS[@]}"
check_mpi_size

srun --mpi="$SRUN_MPI" --kill-on-bad-exit=1 "$PY" -m pdcdem "${run[@]}" &
pid=$!
cut=0
while kill -0 "$pid" 2>/dev/null; do
    if ((warned && !cut)) && run_started; then
        cut=1
        log "time limit near: asking the run for a final checkpoint"
        scancel --signal=TERM "$SLURM_JOB_ID"
    fi
    sleep 1 # the trap runs between commands: at most 1 s late
done
set +e
wait "$pid"
rc=$?
set -e
trap - USR1
((rc == 0)) || die "run failed (exit $rc); the chain stops here"
((cut)) || { log "run complete"; exit 0; }

shopt -s nullglob
ckpts=("$PDCDEM_OUT"/*.checkpoint.h5)
((${#ckpts[@]} == 1)) || die "expected one checkpoint in $PDCDEM_OUT, found ${#ckpts[@]}"
now=$(step_of "${ckpts[0]}")
if [[ -n ${PDCDEM_RESTART:-} ]] && ((now <= start_step)); then
    die "no progress since the last checkpoint (step $now): not resubmitting; give the job more time"
fi
((PDCDEM_CHAIN_LINK < CHAIN_MAX)) || die "PDCDEM_CHAIN_MAX = $CHAIN_MAX jobs reached at step $now"

# Keep this job's resources; everything else comes from the #SBATCH lines and the environment
# (SBATCH_* variables included). afterany: the next job starts once this one has ended.
limit="$(job_field TimeLimit)"
export PDCDEM_RESTART="${ckpts[0]}"
next=$(sbatch --parsable --dependency="afterany:$SLURM_JOB_ID" --ntasks="$SLURM_NTASKS" \
    --cpus-per-task="${SLURM_CPUS_PER_TASK:-1}" --time="$limit" --job-name="$SLURM_JOB_NAME" \
    ${SLURM_JOB_PARTITION:+--partition="$SLURM_JOB_PARTITION"} "$self")
log "checkpoint at step $now; continuing in job $next"
