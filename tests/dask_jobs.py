"""A small job for the Dask executor's plan semantics (tests/test_dask_executor.py): a step that
fails once and is retried by its retry policy, and a failing step whose downstream step must not
run. Its own module, light to import, because every Dask worker imports it."""

from pathlib import Path

import dagster as dg

from dalek_assets.executors import dask_executor_from_env


@dg.op(config_schema={"marker": str}, retry_policy=dg.RetryPolicy(max_retries=1))
def flaky(context):
    """Fails on its first attempt (it leaves a marker file), succeeds on the retry."""
    marker = Path(context.op_config["marker"])
    if not marker.exists():
        marker.write_text("attempt 1\n")
        raise RuntimeError("transient failure, attempt 1")


@dg.op
def fails():
    raise RuntimeError("a deterministic failure")


@dg.op(ins={"start": dg.In(dg.Nothing)})
def after_failure():
    raise AssertionError("ran after its upstream step failed")


@dg.job(executor_def=dask_executor_from_env({}))
def plan_semantics_job():
    flaky()
    after_failure(start=fails())


def plan_semantics():
    return plan_semantics_job
