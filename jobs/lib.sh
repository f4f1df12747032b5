# Shared by the pdcdem job scripts (sourced, after ROOT is set). Site settings: jobs/README.md.
#
#   PDCDEM_SITE       a shell file sourced first in every job: module loads and site variables
#                     (default $ROOT/jobs/site.sh if it exists; untracked, see jobs/site.sh.example)
#   PDCDEM_PYTHON     interpreter (default $ROOT/.venv/bin/python, the venv `./run setup` builds)
#   PDCDEM_SRUN_MPI   srun --mpi= plugin: pmi2 for MPICH (default), pmix for Open MPI
#   PDCDEM_CACHE_DIR  numba cache base (default $ROOT/.cache/numba, shared with ./run)

die() { echo "pdcdem job: $*" >&2; exit 1; }
log() { echo "pdcdem job [$(date '+%F %T')]: $*"; }

# Site settings without editing tracked files: modules, launcher, paths.
if [[ -n ${PDCDEM_SITE:-} ]]; then
    [[ -f $PDCDEM_SITE ]] || die "PDCDEM_SITE=$PDCDEM_SITE: no such file"
fi
site="${PDCDEM_SITE:-$ROOT/jobs/site.sh}"
if [[ -f $site ]]; then
    set +u # module systems' scripts read unset variables
    # shellcheck source=/dev/null
    source "$site"
    set -u
    log "site settings: $site"
fi

PY="${PDCDEM_PYTHON:-$ROOT/.venv/bin/python}"
# The pdcdem of this repository (the scripts' own), whatever the interpreter has installed.
export PYTHONPATH="$ROOT${PYTHONPATH:+:$PYTHONPATH}"
SRUN_MPI="${PDCDEM_SRUN_MPI:-pmi2}"
# One thread per rank: the ranks already fill the cores.
export OMP_NUM_THREADS=1 NUMBA_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1
export PDCDEM_CACHE_DIR="${PDCDEM_CACHE_DIR:-$ROOT/.cache/numba}"
# Newer Slurm no longer hands --cpus-per-task from sbatch to srun.
export SRUN_CPUS_PER_TASK="${SLURM_CPUS_PER_TASK:-1}"

[[ -x $PY ]] || die "no Python at $PY: run ./run setup in $ROOT first, or set PDCDEM_PYTHON"

# A wrong PMI plugin fails silently with MPICH: every task is "rank 0 of 1" and they all write
# the same files. Refuse to start unless mpi4py sees exactly the tasks Slurm started.
check_mpi_size() {
    srun --mpi="$SRUN_MPI" "$PY" -c '
import os, sys
from mpi4py import MPI
n, want = MPI.COMM_WORLD.Get_size(), int(os.environ["SLURM_NTASKS"])
if n != want:
    sys.exit(f"pdcdem job: MPI sees {n} rank(s) for {want} Slurm task(s): srun --mpi=$PDCDEM_SRUN_MPI does not "
             "match the MPI mpi4py was built with (pmi2 for MPICH, pmix for Open MPI)")
' || die "MPI start-up check failed (srun --mpi=$SRUN_MPI)"
}

# Compile the scene's numba kernels once, in one process, before the ranks start: ranks then
# load the cache instead of compiling it concurrently (numba#4807). A one-step run builds exactly
# the kernels the scene uses. flock serialises the warm-ups of array tasks sharing the cache.
warm_up() { # SCENE [--set K=V]...
    local tmp t0
    tmp="$(mktemp -d "${TMPDIR:-/tmp}/pdcdem-warmup.XXXXXX")"
    mkdir -p "$PDCDEM_CACHE_DIR"
    t0=$(date +%s%N)
    flock "$PDCDEM_CACHE_DIR/.warmup.lock" \
        "$PY" -m pdcdem run "$@" --set time.t_end=1e-9 --set output.progress=false -o "$tmp" >"$tmp/log" 2>&1 ||
        { cat "$tmp/log" >&2; rm -rf "$tmp"; die "numba warm-up failed"; }
    rm -rf "$tmp"
    t0=$((($(date +%s%N) - t0) / 100000000)) # tenths of a second
    log "numba cache warm: $((t0 / 10)).$((t0 % 10)) s ($PDCDEM_CACHE_DIR)"
}

# PDCDEM_SET="a.b=1 c.d=x" -> --set a.b=1 --set c.d=x (into the array SETS)
sets_from_env() {
    SETS=()
    local kv
    for kv in ${PDCDEM_SET:-}; do SETS+=(--set "$kv"); done
}
