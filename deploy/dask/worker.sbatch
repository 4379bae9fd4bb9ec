#!/bin/bash
# Dask workers for dalek-assets as a SLURM job array, joining a scheduler started by hand:
#
#   dask scheduler --port 8786 --dashboard-address :8787 &          # on the login node
#   sbatch --array=1-16 deploy/dask/worker.sbatch tcp://login01:8786
#   DALEK_EXECUTOR=dask DALEK_DASK_ADDRESS=tcp://login01:8786 dagster dev   # UI backfills -> Dask
#
# One array task = one node share: 2 worker processes, 1 thread each (Dagster runs one step per
# thread and is not thread-safe), 4 CPUs per process for onnxruntime. The workers reload the
# code location, so they need the same environment as it (venv, DAGSTER_HOME, DALEK_*).
#SBATCH --job-name=dalek-dask
#SBATCH --partition=normal
#SBATCH --account=galileo
#SBATCH --ntasks=1
#SBATCH --cpus-per-task=8
#SBATCH --mem=16G
#SBATCH --time=24:00:00
#SBATCH --output=/scratch/dalek/dask-logs/%x-%A_%a.out
set -euo pipefail
source /project/dalek/venv/bin/activate
export DAGSTER_HOME=/project/dalek/dagster_home        # its dagster.yaml: deploy/dagster-postgres.yaml
export DALEK_WAREHOUSE=/project/dalek/warehouse DALEK_ARCHIVE=/project/dalek/archive
export DALEK_EXECUTOR=dask
# retire before the walltime: a step still running then is lost with the worker and re-run
# elsewhere by Dask, so keep the walltime well above one camera-day's detection (~72 min a core)
exec dask worker "$1" --nworkers 2 --nthreads 1 --memory-limit 8GB \
    --local-directory "${TMPDIR:-/tmp}" --lifetime 23h50m --lifetime-stagger 5m
