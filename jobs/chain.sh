# The checkpoint/restart chain of jobs/run.sbatch and jobs/shear_cell.sbatch (sourced, after
# lib.sh, with `self` the submitted script and RESUBMIT_ARGS its arguments).
#
# Slurm signals the job shell a lead time before the time limit (#SBATCH --signal=B:USR1@120);
# the shell passes it on as SIGTERM to the run's tasks, the run writes a final checkpoint and
# exits 0, and the job submits itself again to continue from that checkpoint.
#
#   chain_run NAME SCENE [--set KEY=VALUE]...
#
#   PDCDEM_OUT        output folder (default $ROOT/out/jobs/NAME-<first job id>)
#   PDCDEM_RESTART    checkpoint to continue from (set by the chain; set it to continue by hand)
#   PDCDEM_CHAIN_MAX  most jobs in one chain (default 50)

step_of() { "$PY" -c 'import h5py, sys; print(int(h5py.File(sys.argv[1], "r").attrs["step"]))' "$1"; }

chain_run() { # NAME SCENE [--set K=V]...
    local name=$1 scene=$2
    shift 2
    local sets=("$@")
    export PDCDEM_OUT="${PDCDEM_OUT:-$ROOT/out/jobs/$name-$SLURM_JOB_ID}"
    export PDCDEM_CHAIN_LINK=$((${PDCDEM_CHAIN_LINK:-0} + 1))
    local chain_max="${PDCDEM_CHAIN_MAX:-50}" run start_step=0
    mkdir -p "$PDCDEM_OUT"
    # a continued run appends to the snapshot file next to its checkpoint (so no -o)
    if [[ -n ${PDCDEM_RESTART:-} ]]; then
        [[ -f $PDCDEM_RESTART ]] || die "PDCDEM_RESTART=$PDCDEM_RESTART: no such checkpoint"
        run=(run "$scene" "${sets[@]}" --restart "$PDCDEM_RESTART")
        start_step=$(step_of "$PDCDEM_RESTART") # the checkpoint is replaced in place: read it now
    else
        run=(run "$scene" "${sets[@]}" -o "$PDCDEM_OUT")
    fi
    log "job $SLURM_JOB_ID, link $PDCDEM_CHAIN_LINK of the chain, $SLURM_NTASKS task(s), scene $scene" \
        "${sets[*]:+(${sets[*]})}, output $PDCDEM_OUT${PDCDEM_RESTART:+, continuing from $PDCDEM_RESTART}"

    # Slurm's warning signal reaches this shell only (B:). It is passed on as SIGTERM to the
    # run's tasks (scancel signals the job steps, not this shell; srun itself would end the step
    # on a TERM), which makes pdcdem stop all ranks at one step, write a final checkpoint and
    # exit 0. It is passed on once the run has printed its start line ("N rank(s), dt = ..."):
    # a TERM that reached Python before pdcdem's handler (interpreter start) would just kill it.
    warned=0
    trap 'warned=1' USR1
    local stdout_file
    stdout_file="$(job_field StdOut)"

    warm_up "$scene" "${sets[@]}"
    check_mpi_size

    srun --mpi="$SRUN_MPI" --kill-on-bad-exit=1 "$PY" -m pdcdem "${run[@]}" &
    local pid=$! cut=0 rc
    while kill -0 "$pid" 2>/dev/null; do
        if ((warned && !cut)) && grep -q ' rank(s), dt = ' "$stdout_file" 2>/dev/null; then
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
    ((cut)) || { log "run complete"; return 0; }
    # the warning can come as the run ends on its own: it then ignores the TERM, completes and
    # says nothing of a stop; continuing from its final checkpoint would add a link with no steps
    if ! grep -q 'stopped on request' "$stdout_file" 2>/dev/null; then
        log "run complete (the time-limit warning came as it ended)"
        return 0
    fi

    shopt -s nullglob
    local ckpts=("$PDCDEM_OUT"/*.checkpoint.h5) now limit next
    ((${#ckpts[@]} == 1)) || die "expected one checkpoint in $PDCDEM_OUT, found ${#ckpts[@]}"
    now=$(step_of "${ckpts[0]}")
    if [[ -n ${PDCDEM_RESTART:-} ]] && ((now <= start_step)); then
        die "no progress since the last checkpoint (step $now): not resubmitting; give the job more time"
    fi
    ((PDCDEM_CHAIN_LINK < chain_max)) || die "PDCDEM_CHAIN_MAX = $chain_max jobs reached at step $now"

    # Keep this job's resources; everything else comes from the #SBATCH lines and the
    # environment (SBATCH_* variables included). afterany: the next job starts once this one
    # has ended. The script's own arguments (scene, --set) go again.
    limit="$(job_field TimeLimit)"
    export PDCDEM_RESTART="${ckpts[0]}"
    next=$(sbatch --parsable --dependency="afterany:$SLURM_JOB_ID" --ntasks="$SLURM_NTASKS" \
        --cpus-per-task="${SLURM_CPUS_PER_TASK:-1}" --time="$limit" --job-name="$SLURM_JOB_NAME" \
        ${SLURM_JOB_PARTITION:+--partition="$SLURM_JOB_PARTITION"} "$self" "${RESUBMIT_ARGS[@]}")
    log "checkpoint at step $now; continuing in job $next"
}
