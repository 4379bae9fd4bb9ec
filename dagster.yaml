# Local Dagster instance of dalek-assets. `dagster dev` run in this folder reads this file with no
# flags and no DAGSTER_HOME; `dalek demo` uses it too, so the UI shows what the demo materialized.
# Relative paths resolve against the repository root (git-ignored .dagster/).
storage:
  sqlite:
    base_dir: .dagster/storage

local_artifact_storage:
  module: dagster._core.storage.root
  class: LocalArtifactStorage
  config:
    base_dir: .dagster

compute_logs:
  module: dagster._core.storage.local_compute_log_manager
  class: LocalComputeLogManager
  config:
    base_dir: .dagster/compute_logs

# Backfills queue their runs (the queued run coordinator; the limits are under `concurrency`,
# which Dagster >= 1.10 reads instead of the coordinator's own config). Two runs at a time suits a
# 2-core machine; raise it on a bigger host.
run_coordinator:
  module: dagster._core.run_coordinator
  class: QueuedRunCoordinator
  # The daemon looks for a free run slot every second, not every 5 s (Dagster's default): a
  # finished run's slot otherwise stays idle for 2.5 s on average before the next queued run is
  # launched, which at ~1,900 runs of a five-month backfill is over an hour of idle slots. Each
  # pass is one query of the run storage. Two threads launch two dequeued runs at once (a launch
  # is ~1 s: the code server starts a run worker process), so they do not start one by one.
  config:
    dequeue_interval_seconds: 1
    dequeue_use_threads: true
    dequeue_num_workers: 2

concurrency:
  runs:
    max_concurrent_runs: 2
  pools:
    # The only pool is `detector` (the detections asset): at most one run with detection in
    # progress. onnxruntime uses every core a run may use, so a second detection run would only
    # split the cores; the other run slot goes to cheap chunked runs. `run`: a detection run
    # waits in the queue, not holding a run slot (and in-process runs, `dalek demo` and the
    # tests, claim no slot). On an N-core worker pool: the number of detection workers.
    default_limit: 1
    granularity: run

# A run whose worker crashed (killed, lost node) is retried, twice at most; a run that failed in
# an asset or a check is not (deterministic: the assets' own retry policies cover transient I/O).
run_retries:
  enabled: true
  max_retries: 2
  retry_on_asset_or_op_failure: false

# Declarative automation (downstream camera-day assets follow upstream materializations) runs
# as the default automation condition sensor; the daemon evaluates it every 30 s once it is on
# (UI: Automation > default_automation_condition_sensor, or `dagster sensor start`).
auto_materialize:
  use_sensors: true

telemetry:
  enabled: false
