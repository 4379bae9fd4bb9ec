# Run config: the steps of a run on a Dask scheduler that is already running (any Dask cluster:
# `dask scheduler` + `dask worker` by hand or from SLURM (worker.sbatch), a dask-jobqueue or
# dask-kubernetes cluster). The same as setting DALEK_DASK_ADDRESS, for one run.
#
#   DALEK_EXECUTOR=dask dagster job execute -m dalek_assets.definitions -j camera_day_job \
#       -c deploy/dask/existing.yaml --tags '{"dagster/partition": "1|2024-01-15"}'
#
# or paste it into the UI's Launchpad (DALEK_EXECUTOR=dask set where `dagster dev` runs).
execution:
  config:
    cluster:
      existing:
        address: tcp://login01.example.org:8786   # or {env: DALEK_DASK_ADDRESS}
    retries:
      enabled: {}        # the assets' retry policies (weather, ADS-B reads), as in process
