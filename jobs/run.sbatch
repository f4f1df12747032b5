#!/bin/bash
# Any scene under Slurm: a built-in scene name or a .toml file, with --set overrides, as a chain
# of jobs that continue each other from checkpoints (jobs/chain.sh): a run longer than the time
# limit is cut, checkpointed and continued in the next job, bit for bit.
#
#   sbatch jobs/run.sbatch SCENE [--set KEY=VALUE]...
#   sbatch jobs/run.sbatch shear_cell --set scene.method=dem
#   sbatch jobs/run.sbatch my_scene.toml --set time.t_end=50 --set dcdem.points=30
#   sbatch --ntasks=2 --time=02:00:00 jobs/run.sbatch big_cell.toml    resources on the command line win
#
# Defaults are sized for the paper's cell (357 grains, 400 s: about 80 s on one rank here, and one
# rank is faster than two at that size, docs/bench.md): 1 task, 30 minutes. A bigger scene needs
# --ntasks and --time on the command line; the chain makes --time a matter of queue policy.
# Variables (exported to every job of the chain):
#   PDCDEM_SET        more scene overrides, space-separated KEY=VALUE (after the arguments')
#   PDCDEM_OUT, PDCDEM_RESTART, PDCDEM_CHAIN_MAX: jobs/chain.sh
#   PDCDEM_SITE, PDCDEM_SRUN_MPI, PDCDEM_PYTHON, PDCDEM_CACHE_DIR: jobs/lib.sh and jobs/README.md
#
#SBATCH --job-name=pdcdem
#SBATCH --ntasks=1
#SBATCH --cpus-per-task=1
#SBATCH --time=00:30:00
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
export PDCDEM_ROOT="$ROOT"

usage="usage: sbatch jobs/run.sbatch SCENE [--set KEY=VALUE]... (SCENE: a built-in scene or a .toml file)"
(($#)) || die "no scene given; $usage"
scene=$1
shift
RESUBMIT_ARGS=("$scene" "$@")
if [[ $scene == *.toml ]]; then
    [[ -f $scene ]] || die "scene file $scene: no such file (relative paths are from the submit folder $PWD)"
    scene="$(cd "$(dirname "$scene")" && pwd)/$(basename "$scene")"
    RESUBMIT_ARGS[0]=$scene
fi
sets=()
while (($#)); do
    case "$1" in
    --set)
        (($# >= 2)) && [[ $2 == *=* ]] || die "--set needs KEY=VALUE after it; $usage"
        sets+=(--set "$2")
        shift 2
        ;;
    --set=*=*) sets+=(--set "${1#--set=}") && shift ;;
    *) die "argument '$1': only --set KEY=VALUE may follow the scene (the chain sets -o and --restart); $usage" ;;
    esac
done
sets_from_env
name="$(basename "$scene" .toml)"
chain_run "$name" "$scene" --set output.progress=false "${sets[@]}" "${SETS[@]}"
