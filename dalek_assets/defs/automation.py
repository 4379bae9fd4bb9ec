"""How the assets run at archive scale: backfill policies, the detector pool, declarative
automation and retries (issue 13, item 1). The asset decorators use these; ``dagster.yaml``
holds the instance side (run queue, pool limit, run retries).

Backfill policies, from the measured per-partition compute (``compute_s`` of the demo's
materializations) against a run's fixed cost (3-7 s to start a run worker, ~2 s of Dagster per
run, README "Runs in one process"):

* ``CHUNKED`` (cheap camera-day and site-day assets: ``video_segments``,
  ``recording_efficiency``, ``adsb_states``, ``weather_hourly``): 0.02-0.19 s per demo
  camera-day (4-6 segments; ~0.02 s a segment, so ~6 s for a full day of 288) and 0.7-2.2 s per
  site-day, so one run per partition would be mostly orchestration. A run covers up to 31
  partitions (a month of one camera, or of the site): a five-month backfill is 8 x 7 = 56
  camera-day runs and 7 site-day runs instead of 1,704 and 213, and a failed run repeats at most
  a month of cheap work.
* ``PER_CAMERA_DAY`` (``detections`` and what follows it on the same camera-day: ``tracks``,
  ``trajectories``, ``adsb_projections``, ``adsb_matches``): detection is minutes per camera-day
  (a full day is 864,000 frames at ~200 frames/s: ~72 min), so the run's start is noise, and one
  camera-day per run is what spreads over workers, retries and resumes by the camera-day. The
  assets after it take 0.03-1 s and share its policy on purpose: Dagster puts a parent and a
  child in one run only when their policies are equal, so they ride in the detection run instead
  of costing runs of their own. It is Dagster's default (``None``) rather than
  ``multi_run(1)``: the same runs, but tagged ``dagster/partition`` (what the schedules' runs,
  the UI's run list and the overhead benchmark read) instead of a one-key partition range.
* ``extrinsic_refit`` keeps Dagster's default (one run per camera-week, as the weekly schedule
  launches): its ``orientation_alarm`` check is partitioned, one verdict per camera-week, and
  its body reports one alarm result per run, so a run over several weeks would give them one.
* ``trajectory_census`` (camera-month): ``single_run`` -- one run per key range (Dagster cuts a
  multi-partition selection into ranges along its smaller dimension), a few cheap runs.
* The archive-wide assets are unpartitioned: always one run, no policy needed.
"""

from __future__ import annotations

import warnings

import dagster as dg

#: ``backfill_policy`` is Dagster "beta": its warning at every asset decorator, at every import
#: of the code location, is noise (the partition mappings silence theirs the same way).
warnings.filterwarnings("ignore", message="Parameter `backfill_policy`", category=dg.BetaWarning)

CHUNK = 31
CHUNKED = dg.BackfillPolicy.multi_run(max_partitions_per_run=CHUNK)
PER_CAMERA_DAY: dg.BackfillPolicy | None = None  # one camera-day per run (Dagster's default)
SINGLE_RUN = dg.BackfillPolicy.single_run()

#: Detection runs share this concurrency pool; ``dagster.yaml`` limits it (``pools:
#: default_limit``, ``granularity: run``: at most that many runs holding a detection step in
#: progress; a queued detection run waits in the queue, not in a run slot).
DETECTOR_POOL = "detector"

#: No dependency's blocking check failed on its latest materialization. Not Dagster's
#: ``all_deps_blocking_checks_passed()``: that one also waits for checks with no result yet, and
#: the checks of a dependency requested on the same tick have none, so the chain would advance
#: one asset per tick and per run instead of in one run. Our checks are not partitioned: a failed
#: one holds the asset's followers (every partition) until a later run of it passes.
NO_DEP_CHECK_FAILED = ~dg.AutomationCondition.any_deps_match(
    dg.AutomationCondition.any_checks_match(dg.AutomationCondition.check_failed(),
                                            blocking_only=True)
).with_label("no_dep_blocking_check_failed")

#: Follow the upstream: eager() without its "latest time window only" clause, so a backfill of
#: a past ``video_segments`` day brings its downstream along too; never while a dependency is
#: missing or in progress, never while the partition itself is in a run or a backfill (so the
#: daily schedule's runs and UI backfills that select the downstream are not doubled), and not
#: after a failed blocking check of a dependency. A dependency updated by a run that also
#: updated the asset does not count (``any_deps_updated``), so a schedule's camera-day run,
#: which materializes the whole chain, triggers nothing.
FOLLOW_UPSTREAM = (
    dg.AutomationCondition.eager().without(dg.AutomationCondition.in_latest_time_window())
    & NO_DEP_CHECK_FAILED
).with_label("follow_upstream")

#: Transient I/O (a network API answering 429/5xx, a shared file system or object store
#: hiccup): 3 retries after ~30, 60 and 120 s (+-jitter, so parallel runs do not retry in
#: step). Bounded: a deterministic failure fails after three retries (~4 min), never loops.
#: Not used on detection (a retry repeats minutes of work; a crashed run is retried by
#: ``run_retries`` in ``dagster.yaml`` instead).
TRANSIENT_IO = dg.RetryPolicy(max_retries=3, delay=30, backoff=dg.Backoff.EXPONENTIAL,
                              jitter=dg.Jitter.PLUS_MINUS)
