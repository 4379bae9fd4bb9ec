# The Dagster instance of dalek-assets on PostgreSQL (dagster-postgres): the variant of the root
# `dagster.yaml` for a deployment where the webserver, the daemon and the run workers live on
# several machines (or in several containers) and so cannot share one SQLite file.
#
#   export DAGSTER_HOME=/srv/dagster          # any folder; copy this file there as dagster.yaml
#   cp deploy/dagster-postgres.yaml "$DAGSTER_HOME/dagster.yaml"
#   export DAGSTER_PG_HOST=db.example.org DAGSTER_PG_PORT=5432 DAGSTER_PG_USER=dagster \
#          DAGSTER_PG_PASSWORD=... DAGSTER_PG_DB=dagster
#   dagster instance migrate                  # creates or upgrades the schema (idempotent)
#   dagster dev -m dalek_assets.definitions   # or dagster-webserver + dagster-daemon run
#
# Everything except `storage` is the root dagster.yaml's, section for section
# (tests/test_postgres_instance.py fails when the two drift apart): change both together.

# Runs, the event log (materializations, data versions, checks) and schedule/sensor state, all
# in one PostgreSQL database. Each field is read from the environment when the instance loads,
# so no password is written to disk; every process that opens the instance (webserver, daemon,
# each run worker) needs the same five variables. `scheme` names the driver: SQLAlchemy 2.1's
# default for `postgresql://` is psycopg 3, but dagster-postgres installs psycopg2 (-binary).
storage:
  postgres:
    postgres_db:
      scheme: postgresql+psycopg2
      hostname:
        env: DAGSTER_PG_HOST
      port:
        env: DAGSTER_PG_PORT
      username:
        env: DAGSTER_PG_USER
      password:
        env: DAGSTER_PG_PASSWORD
      db_name:
        env: DAGSTER_PG_DB

# local_artifact_storage and compute_logs are left at Dagster's defaults: $DAGSTER_HOME and
# $DAGSTER_HOME/storage (the stdout/stderr of each step). The project's assets write the
# warehouse themselves (no IO manager pickles land here), so only the compute logs matter.
# On several machines a run worker writes its step logs on its own disk, and the UI's log
# viewer (on the webserver's machine) finds them only if $DAGSTER_HOME is on a filesystem every
# machine mounts (NFS, a shared Kubernetes volume), or with a compute log manager on object
# storage instead, e.g. (needs dagster-aws, which this project does not install):
#
# compute_logs:
#   module: dagster_aws.s3.compute_log_manager
#   class: S3ComputeLogManager
#   config:
#     bucket: {env: DALEK_COMPUTE_LOG_BUCKET}
#     prefix: dagster/compute-logs
#     endpoint_url: {env: DALEK_S3_ENDPOINT}   # a non-AWS S3 server
#
# Without either, runs and their events are still complete (they are in PostgreSQL); only the
# raw step logs of runs executed elsewhere are missing from the UI.

# --- the root dagster.yaml's settings, unchanged (see its comments for the reasons) ---

run_coordinator:
  module: dagster._core.run_coordinator
  class: QueuedRunCoordinator
  # As the root dagster.yaml: a free run slot is looked for every second, two launches at once.
  config:
    dequeue_interval_seconds: 1
    dequeue_use_threads: true
    dequeue_num_workers: 2

concurrency:
  runs:
    max_concurrent_runs: 2
  pools:
    default_limit: 1
    granularity: run

run_retries:
  enabled: true
  max_retries: 2
  retry_on_asset_or_op_failure: false

auto_materialize:
  use_sensors: true

telemetry:
  enabled: false
