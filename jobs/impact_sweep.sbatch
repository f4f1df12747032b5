#!/bin/bash
# Impact studies as a Slurm job array: one array task per case (method, number of surface
# points Np), each a separate run of the same impact scene (paper Figs. 5-10).
#
#   sbatch jobs/impact_sweep.sbatch                                  normal_impact, the 7 cases below
#   SCENE=oblique_impact sbatch jobs/impact_sweep.sbatch
#   PDCDEM_CASES="dem dcdem:50 dcdem:300" sbatch --array=0-2 jobs/impact_sweep.sbatch
#   PDCDEM_SET="contact.e_n=0.8" sbatch jobs/impact_sweep.sbatch      any scene keys, for every case
#
# Variables:
#   SCENE          impact scene (default normal_impact; oblique_impact, soft_oblique_impact, a .toml)
#   PDCDEM_CASES   space-separated cases, `dem` or `dcdem:NP`; the --array range must index them
#   PDCDEM_SET     extra scene overrides, space-separated KEY=VALUE
#   PDCDEM_OUT     output folder (default $ROOT/out/jobs/impact_sweep-<array job id>), one
#                  subfolder per case: SCENE-dem, SCENE-dcdem-Np50, ...
#   PDCDEM_SRUN_MPI, PDCDEM_PYTHON, PDCDEM_CACHE_DIR: see jobs/lib.sh and jobs/README.md
# Two grains need one rank; more tasks only add halo traffic. An impact runs in about a second
# (plus the numba warm-up, ~15 s with a cold cache): 10 minutes is ample.
#
#SBATCH --job-name=impact_sweep
#SBATCH --array=0-6
#SBATCH --ntasks=1
#SBATCH --cpus-per-task=1
#SBATCH --time=00:10:00
#SBATCH --output=%x-%A_%a.out
set -euo pipefail

# the script's own path (Slurm runs a copy from its spool folder); an array shows one line per task
self="$(scontrol show job -o "$SLURM_JOB_ID" | awk '{for (i = 1; i <= NF; i++) if (!n && sub(/^Command=/, "", $i)) {print $i; n = 1}}')"
ROOT="${PDCDEM_ROOT:-$(cd "$(dirname "$self")/.." && pwd)}"
# shellcheck source=jobs/lib.sh
source "$ROOT/jobs/lib.sh"

SCENE="${SCENE:-normal_impact}"
read -ra CASES <<<"${PDCDEM_CASES:-dem dcdem:30 dcdem:50 dcdem:90 dcdem:150 dcdem:300 dcdem:900}"
task="${SLURM_ARRAY_TASK_ID:?not an array job: submit with sbatch --array=0-$((${#CASES[@]} - 1))}"
((task < ${#CASES[@]})) || die "array index $task, but only ${#CASES[@]} cases (${CASES[*]}): use --array=0-$((${#CASES[@]} - 1))"
case="${CASES[$task]}"
case "$case" in
dem) method=dem name="$SCENE-dem" point_set=() ;;
dcdem:[0-9]*) method=dcdem np="${case#dcdem:}" name="$SCENE-dcdem-Np$np" point_set=(--set "dcdem.points=$np") ;;
*) die "case '$case': use dem or dcdem:NP" ;;
esac
sets_from_env
SETS=(--set "scene.method=$method" "${point_set[@]}" --set output.progress=false "${SETS[@]}")
OUT="${PDCDEM_OUT:-$ROOT/out/jobs/impact_sweep-${SLURM_ARRAY_JOB_ID:-$SLURM_JOB_ID}}/$name"
mkdir -p "$OUT"
log "array task $task: $SCENE, $case, $SLURM_NTASKS task(s), output $OUT"

warm_up "$SCENE" "${SETS[@]}"
check_mpi_size
srun --mpi="$SRUN_MPI" --kill-on-bad-exit=1 "$PY" -m pdcdem run "$SCENE" "${SETS[@]}" -o "$OUT"
log "done: $OUT"
