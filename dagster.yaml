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

# Backfills queue their runs; two at a time suits a 2-core machine (each camera-day run decodes
# video on one core). Raise it on a bigger host.
run_coordinator:
  module: dagster._core.run_coordinator
  class: QueuedRunCoordinator
  config:
    max_concurrent_runs: 2

telemetry:
  enabled: false
