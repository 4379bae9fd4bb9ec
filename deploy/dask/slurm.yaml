# Run config: a Dask cluster on SLURM made for this run and cancelled after it (dask-jobqueue's
# SLURMCluster, through dagster-dask's `slurm` cluster type). Needs `pip install dask-jobqueue`
# where the run starts (a login node with `sbatch`). Every key below is a SLURMCluster argument.
#
#   DALEK_EXECUTOR=dask dagster job execute -m dalek_assets.definitions -j camera_day_job \
#       -c deploy/dask/slurm.yaml --tags '{"dagster/partition": "1|2024-01-15"}'
#
# Each run waits for its worker jobs to leave the SLURM queue, so this suits a few big runs (a
# chunked backfill run of 31 partitions). For many small runs (one per camera-day), start one
# long-lived cluster instead (worker.sbatch, README.md) and point DALEK_DASK_ADDRESS at it.
execution:
  config:
    cluster:
      slurm:
        queue: normal                    # #SBATCH -p
        account: galileo                 # #SBATCH -A
        walltime: "04:00:00"             # #SBATCH -t, per worker job
        # Dagster runs one step per worker thread and is not thread-safe: one thread per worker
        # process (cores == processes). job_cpu books the CPUs onnxruntime's detection uses.
        cores: 2                         # Dask threads per job
        processes: 2                     # Dask worker processes per job (1 thread each)
        job_cpu: 8                       # #SBATCH --cpus-per-task
        memory: "16GB"                   # per job: 8 GB per worker process
        n_workers: 8                     # worker processes, so 4 SLURM jobs
        local_directory: /tmp            # node-local scratch for Dask's spill files
        log_directory: /scratch/dalek/dask-logs
        # The workers reload the code location (dalek_assets.definitions): same environment
        # as the code location, the instance (PostgreSQL) and the warehouse on every node.
        job_script_prologue:
          - "source /project/dalek/venv/bin/activate"
          - "export DAGSTER_HOME=/project/dalek/dagster_home"
          - "export DALEK_WAREHOUSE=/project/dalek/warehouse DALEK_ARCHIVE=/project/dalek/archive"
          - "export DALEK_EXECUTOR=dask"
        # interface: ib0                 # the nodes' network, if not the default route
        scheduler_options:
          dashboard_address: ":8787"
    retries:
      enabled: {}
