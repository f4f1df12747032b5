#!/bin/bash
# The paper's 2D shear cell (built-in scene shear_cell: 357 grains, t = 400 s) under Slurm, as a
# chain of jobs that continue each other from checkpoints (jobs/chain.sh). For any other scene,
# or a scene file: jobs/run.sbatch.
#
#   sbatch jobs/shear_cell.sbatch                         DCDEM, Np = 90 (the scene as in the paper)
#   METHOD=dem sbatch jobs/shear_cell.sbatch               standard DEM
#   sbatch jobs/shear_cell.sbatch --set time.t_end=20 --set dcdem.points=30      any scene keys
#   PDCDEM_SET="time.t_end=20 dcdem.points=30" sbatch jobs/shear_cell.sbatch     the same
#
# Sized for the work: the whole 400 s DCDEM cell takes about 80 s on one rank here (DEM 60 s),
# and at 357 grains one rank is faster than two (docs/bench.md), so 1 task and 15 minutes; a
# longer or bigger run is cut and continued by the chain.
# Variables (exported to every job of the chain):
#   METHOD            dcdem (default) or dem
#   PDCDEM_SET        extra scene overrides, space-separated KEY=VALUE
#   PDCDEM_OUT        output folder (default $ROOT/out/jobs/shear_cell-METHOD-<first job id>)
#   PDCDEM_RESTART, PDCDEM_CHAIN_MAX: jobs/chain.sh
#   PDCDEM_SITE, PDCDEM_SRUN_MPI, PDCDEM_PYTHON, PDCDEM_CACHE_DIR: jobs/lib.sh and jobs/README.md
# The signal lead time is the --signal line below (or SBATCH_SIGNAL, which the chain inherits).
#
#SBATCH --job-name=shear_cell
#SBATCH --ntasks=1
#SBATCH --cpus-per-task=1
#SBATCH --time=00:15:00
#SBATCH --signal=B:USR1@120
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
# shellcheck source=jobs/chain.sh
source "$ROOT/jobs/chain.sh"

METHOD="${METHOD:-dcdem}"
[[ $METHOD == dem || $METHOD == dcdem ]] || die "METHOD=$METHOD: use dem or dcdem"
export METHOD PDCDEM_ROOT="$ROOT"
RESUBMIT_ARGS=("$@")
args=()
while (($#)); do
    [[ $1 == --set && $# -ge 2 && $2 == *=* ]] || die "argument '$1': only --set KEY=VALUE may be given"
    args+=(--set "$2")
    shift 2
done
sets_from_env
export PDCDEM_OUT="${PDCDEM_OUT:-$ROOT/out/jobs/shear_cell-$METHOD-$SLURM_JOB_ID}"
chain_run shear_cell shear_cell --set "scene.method=$METHOD" --set output.progress=false "${args[@]}" "${SETS[@]}"
