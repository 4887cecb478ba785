#!/bin/bash
#SBATCH -J beak-study
#SBATCH -N 1 --ntasks-per-node=4 -c 8 -t 04:00:00
# The workflow in one SLURM allocation: one make drives it, and each DEM recipe (the bed and every penetration) is
# its own job step, started with `srun --exclusive` on a free slot of SLURM_CPUS_PER_TASK cores; the other recipes
# (fits, meshes, designs, models, the report) run in the batch step. Submit from the repository root:
#   sbatch workflow/slurm/paper-study.sbatch                       # the paper preset, seed 0
#   sbatch --array=0-2 workflow/slurm/paper-study.sbatch           # seeds 0, 1, 2 (one allocation each)
#   sbatch -n 2 -c 1 --export=ALL,PRESET=test workflow/slurm/paper-study.sbatch
# Environment it reads: PRESET (paper), SEED (the array index, else 0), B (build folder; default
# $SCRATCH/beak/<preset>-s<seed>, or build/<preset>-s<seed> without SCRATCH), VENV, NUMBA_CACHE_DIR (default
# .numba_cache in the repository, which every node of the allocation must see). A killed or timed-out job resumes
# where it stopped when submitted again with the same B.
set -euo pipefail
cd "${SLURM_SUBMIT_DIR:-.}"
if [[ ! -f workflow.mk ]]; then
    echo "paper-study.sbatch: error: $PWD is not the beakplanter repository; submit from its root" >&2
    exit 2
fi
PRESET=${PRESET:-paper}
SEED=${SEED:-${SLURM_ARRAY_TASK_ID:-0}}
THREADS=${SLURM_CPUS_PER_TASK:-1}
SLOTS=${SLURM_NTASKS:-1}
if [[ -n ${SCRATCH:-} ]]; then
    B=${B:-$SCRATCH/beak/$PRESET-s$SEED}
else
    B=${B:-build/$PRESET-s$SEED}
fi
# One numba cache for the allocation, on a filesystem every node sees, compiled once here (in the batch step)
# before any job step starts: the steps only load it. HDF5's file locks are off for network filesystems.
export NUMBA_CACHE_DIR=${NUMBA_CACHE_DIR:-$PWD/.numba_cache}
export HDF5_USE_FILE_LOCKING=FALSE
make venv
make warm
make -j "$SLOTS" PRESET="$PRESET" SEED="$SEED" THREADS="$THREADS" B="$B" \
     LAUNCH="srun --exclusive -N1 -n1 -c$THREADS"
