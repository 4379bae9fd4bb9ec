"""The code location's executor, chosen by configuration (issue 13, item 3): no code changes to
run the same assets in one process, in a process per step, or on any Dask cluster.

``DALEK_EXECUTOR`` (read when the code location is imported, like the resources' variables):

- ``in_process`` (default): every step of a run in the run's own process. A camera-day's steps
  depend on each other (segments -> detections -> tracks -> trajectories -> ADS-B matches), so
  they run one after the other whatever the executor; a process per step only adds a code-location
  load per step (seconds) to steps of 0.02 s to minutes. Parallelism comes from the run queue
  instead (``dagster.yaml``: several camera-day runs at once, one detection run per pool slot).
- ``multiprocess``: Dagster's process per step on the run's machine (``max_concurrent`` in run
  config); the independent steps of a run overlap there.
- ``dask``: each step of a run becomes a task on any Dask cluster (dagster-dask's ``cluster``
  config: a scheduler address (``existing``), a ``LocalCluster``, SLURM, PBS, SGE, LSF, Moab or
  OAR through dask-jobqueue, YARN, SSH, Kubernetes through the dask-kubernetes operator). The run
  worker only orchestrates: independent steps, and the runs of a backfill, spread over the
  workers of a cluster the observatory already has.
- ``k8s``: dagster-k8s's ``k8s_job_executor``, a Kubernetes Job per step (the Helm deployment,
  ``deploy/helm/values.yaml``); dagster-k8s is not a dependency: the image adds it.

The Dask cluster comes from run config (``execution: config: cluster: {existing: {address:
tcp://...}}`` or ``{slurm: {...}}``, see ``deploy/dask/``), or, where a run gives none (a UI
backfill, a schedule, the sensor), from ``DALEK_DASK_ADDRESS`` (a running scheduler, read when
the run starts). With neither, a dask run fails at its start, saying so.

Departure from dagster-dask's own ``DaskExecutor`` (its config schema, cluster types and
``dagster-dask/resource_requirements`` tag are kept): with dask/distributed 2026.11 its
``client.submit`` fails on every run here, because Dask scans task arguments for futures and
Dagster's records (``DagsterRun.run_op_concurrency``, partitions definitions) forbid iteration;
its task keys (``job.step``) are the same for every run of a job, so two runs of
``camera_day_job`` on one scheduler share tasks (dagster-io/dagster#21418); and every step is
submitted up front, so a step runs even after its upstream step failed. :class:`DaskStepExecutor`
drives the plan as Dagster's multiprocess executor does (``ActiveExecution``: skips, retries with
the assets' retry policies, pools) and hands each ready step to Dask in an opaque task object,
keyed by run and attempt, its events returned serialized.

What a Dask worker needs: each task reloads this code location by module name
(``dalek_assets.definitions``), so resources are never shipped, they are rebuilt there from the
worker's environment and the run config (which travels with every task). Hence the package
installed; the same ``DALEK_*`` variables as the code location (or the resources in run config);
the Dagster instance reachable (``DAGSTER_HOME`` and, for ``deploy/dagster-postgres.yaml``, its
``DAGSTER_PG_*``; PostgreSQL across machines) and the warehouse and archive at the same paths (a
shared filesystem or ``s3://``, with the ``AWS_*`` variables). Nothing passes between steps
through an IO manager: every asset writes its Parquet partitions itself and returns a
``MaterializeResult``. The paper does not say how its pipeline is deployed; all of this is the
project's addition (issue 13).
"""

import contextlib
import importlib
import os
import sys
import time
from collections.abc import Iterator, Mapping

import dagster as dg
from dagster._core.events import DagsterEvent, EngineEventData
from dagster._core.execution.plan.active import ActiveExecution
from dagster._core.execution.plan.instance_concurrency_context import InstanceConcurrencyContext
from dagster._core.execution.retries import RetryMode, get_retries_config
from dagster._core.executor.base import Executor
from dagster._utils.error import serializable_error_info_from_exc_info
from dagster_shared.serdes import deserialize_value, serialize_value

EXECUTOR_ENV_VAR = "DALEK_EXECUTOR"
DASK_ADDRESS_ENV_VAR = "DALEK_DASK_ADDRESS"
EXECUTORS = ("in_process", "multiprocess", "dask", "k8s")
DEFAULT_EXECUTOR = "in_process"

#: dagster-dask's cluster types -> the class that makes one (``existing`` is an address).
#: ``kube`` is the dask-kubernetes operator's KubeCluster: the classic ``dask_kubernetes.
#: KubeCluster`` dagster-dask imports was removed from dask-kubernetes in 2024 (its PR #890).
CLUSTER_CLASSES = {
    "local": ("distributed", "LocalCluster", "dask"),
    "ssh": ("distributed", "SSHCluster", "dask[distributed] asyncssh"),
    "yarn": ("dask_yarn", "YarnCluster", "dask-yarn"),
    "pbs": ("dask_jobqueue", "PBSCluster", "dask-jobqueue"),
    "moab": ("dask_jobqueue", "MoabCluster", "dask-jobqueue"),
    "sge": ("dask_jobqueue", "SGECluster", "dask-jobqueue"),
    "lsf": ("dask_jobqueue", "LSFCluster", "dask-jobqueue"),
    "slurm": ("dask_jobqueue", "SLURMCluster", "dask-jobqueue"),
    "oar": ("dask_jobqueue", "OARCluster", "dask-jobqueue"),
    "kube": ("dask_kubernetes.operator", "KubeCluster", "dask-kubernetes"),
}


def executor_name(environ: Mapping[str, str] | None = None) -> str:
    """The executor ``DALEK_EXECUTOR`` names (empty or unset: ``in_process``)."""
    environ = os.environ if environ is None else environ
    name = environ.get(EXECUTOR_ENV_VAR, "").strip().lower().replace("-", "_") or DEFAULT_EXECUTOR
    if name not in EXECUTORS:
        raise ValueError(f"{EXECUTOR_ENV_VAR}={environ[EXECUTOR_ENV_VAR]!r} is not an executor "
                         f"of dalek-assets: use one of {', '.join(EXECUTORS)}")
    return name


def executor_from_env(environ: Mapping[str, str] | None = None) -> dg.ExecutorDefinition:
    """The executor of the code location and its jobs, from ``DALEK_EXECUTOR``."""
    name = executor_name(environ)
    if name == "in_process":
        return dg.in_process_executor
    if name == "multiprocess":
        return dg.multiprocess_executor
    if name == "k8s":
        try:
            from dagster_k8s import k8s_job_executor
        except ImportError as exc:
            raise ImportError(f"{EXECUTOR_ENV_VAR}=k8s needs dagster-k8s (pip install "
                              f"dagster-k8s==0.29.27, as the Dockerfile's EXTRA_PACKAGES "
                              f"build argument does)") from exc
        return k8s_job_executor
    return dask_executor_from_env(environ)


def dask_executor_from_env(environ: Mapping[str, str] | None = None) -> dg.ExecutorDefinition:
    """The ``dask`` executor: dagster-dask's ``cluster`` config, plus ``retries``; with
    ``DALEK_DASK_ADDRESS`` set, a run without ``execution`` config goes to that scheduler (the
    variable read when the run starts) and run config may still choose another cluster."""
    from dagster_dask import dask_executor

    environ = os.environ if environ is None else environ
    selector = dask_executor.config_schema.config_type.fields["cluster"].config_type
    if environ.get(DASK_ADDRESS_ENV_VAR):
        cluster = dg.Field(selector, default_value={"existing": {"address": {
            "env": DASK_ADDRESS_ENV_VAR}}}, description=f"Default: ${DASK_ADDRESS_ENV_VAR}.")
    else:
        # optional: a worker validates a step's run config without its `execution` section
        # (`run_step`); a run that names no cluster fails at its start (`_dask_step_executor`)
        cluster = dg.Field(selector, is_required=False,
                           description=f"The Dask cluster (or set {DASK_ADDRESS_ENV_VAR}).")
    return dg.ExecutorDefinition(
        name="dask",
        config_schema={"cluster": cluster, "retries": get_retries_config()},
        requirements=dg.multiple_process_executor_requirements(),
        executor_creation_fn=_dask_step_executor,
        description="Each step a task on a Dask cluster (dalek_assets.executors).",
    )


def _dask_step_executor(init_context) -> "DaskStepExecutor":
    config = init_context.executor_config
    if not config.get("cluster"):
        raise dg.DagsterInvariantViolationError(
            f"{EXECUTOR_ENV_VAR}=dask needs a Dask cluster: set {DASK_ADDRESS_ENV_VAR} to a "
            "scheduler address, or give `execution: config: cluster:` in the run config "
            "(deploy/dask/)")
    ((cluster_type, cluster_config),) = config["cluster"].items()
    return DaskStepExecutor(cluster_type, dict(cluster_config or {}),
                            RetryMode.from_config(config["retries"]))


class _StepTask:
    """One step for a Dask worker. A plain object, not a tuple: Dask does not look inside it."""

    __slots__ = ("job", "run", "run_config", "step_key", "instance_ref", "known_state",
                 "repository_load_data", "retry_mode")

    def __init__(self, **fields):
        for name, value in fields.items():
            setattr(self, name, value)


def run_step(task: _StepTask) -> str:
    """On a Dask worker: one step, as Dagster's multiprocess executor runs one in a child
    process; its events (already in the instance's event log) come back serialized. The run
    config goes without its ``execution`` section: a step does not use the executor, and the
    worker's code location may have another (its own ``DALEK_EXECUTOR``)."""
    from dagster._core.execution.api import create_execution_plan, execute_plan_iterator

    run_config = {k: v for k, v in (task.run_config or {}).items() if k != "execution"}
    with dg.DagsterInstance.from_ref(task.instance_ref) as instance:
        plan = create_execution_plan(task.job, run_config=run_config,
                                     step_keys_to_execute=[task.step_key],
                                     known_state=task.known_state,
                                     repository_load_data=task.repository_load_data)
        events = list(execute_plan_iterator(plan, task.job, task.run, instance=instance,
                                            retry_mode=task.retry_mode.for_inner_plan(),
                                            run_config=run_config))
    return serialize_value(events)


class DaskStepExecutor(Executor):
    """Dagster's plan loop here, every ready step a Dask task (see the module docstring)."""

    def __init__(self, cluster_type: str, cluster_config: dict, retries: RetryMode):
        if cluster_type != "existing" and cluster_type not in CLUSTER_CLASSES:
            raise ValueError(f"unknown Dask cluster type {cluster_type!r}")
        self.cluster_type, self.cluster_config, self._retries = (
            cluster_type, cluster_config, retries)

    @property
    def retries(self) -> RetryMode:
        return self._retries

    @contextlib.contextmanager
    def cluster(self, job_name: str):
        """A scheduler address, or a cluster made for the run and closed after it."""
        if self.cluster_type == "existing":
            yield self.cluster_config["address"]
            return
        module, cls, package = CLUSTER_CLASSES[self.cluster_type]
        try:
            factory = getattr(importlib.import_module(module), cls)
        except ImportError as exc:
            raise ImportError(f"the Dask cluster type {self.cluster_type!r} needs {package} "
                              f"installed where the run starts ({exc})") from exc
        kwargs = dict(self.cluster_config)
        if self.cluster_type == "local":
            kwargs.setdefault("threads_per_worker", 1)  # one step per worker process
        elif self.cluster_type == "kube":  # a Kubernetes object name: no underscores
            kwargs.setdefault("name", job_name.replace("_", "-"))
        elif self.cluster_type != "ssh":
            kwargs.setdefault("name", job_name)
        with factory(**kwargs) as cluster:
            yield cluster

    def execute(self, plan_context, execution_plan) -> Iterator[DagsterEvent]:
        from dagster._core.errors import raise_execution_interrupts
        from dagster_dask.executor import get_dask_resource_requirements
        from distributed import Client, wait

        if not plan_context.instance.is_persistent:
            raise dg.DagsterInvariantViolationError(
                "the dask executor needs a persistent Dagster instance (DAGSTER_HOME)")
        run = plan_context.dagster_run
        with contextlib.ExitStack() as stack:
            client = stack.enter_context(Client(stack.enter_context(
                self.cluster(plan_context.job_name))))
            yield DagsterEvent.engine_event(
                plan_context, f"Executing steps on Dask ({self.cluster_type}, scheduler "
                              f"{client.scheduler.address})", EngineEventData())
            active = stack.enter_context(ActiveExecution(
                execution_plan, retry_mode=self.retries,
                instance_concurrency_context=stack.enter_context(
                    InstanceConcurrencyContext(plan_context.instance, run))))
            running = {}
            try:
                while not active.is_complete:
                    for step in active.get_steps_to_execute():
                        attempt = active.retry_state.get_attempt_count(step.key)
                        task = _StepTask(
                            job=plan_context.reconstructable_job, run=run,
                            run_config=plan_context.run_config, step_key=step.key,
                            instance_ref=plan_context.instance.get_ref(),
                            known_state=active.get_known_state(),
                            repository_load_data=execution_plan.repository_load_data,
                            retry_mode=self.retries)
                        future = client.submit(
                            run_step, task, key=f"{step.key}-{run.run_id}-{attempt}",
                            pure=False,
                            resources=get_dask_resource_requirements(step.tags) or None)
                        running[future] = step.key
                    yield from active.concurrency_event_iterator(plan_context)
                    if running:
                        with raise_execution_interrupts():
                            try:
                                done, _ = wait(list(running), timeout=1.0,
                                               return_when="FIRST_COMPLETED")
                            except TimeoutError:  # none done yet: look for interrupts
                                done = ()
                        for future in done:
                            key = running.pop(future)
                            yield from self._step_events(plan_context, active, key, future)
                            active.verify_complete(plan_context, key)
                    else:  # waiting for a retry's delay or a pool slot
                        time.sleep(max(active.sleep_interval(), 0.05))
                    yield from active.plan_events_iterator(plan_context)
            except BaseException:
                client.cancel(list(running))
                raise

    def _step_events(self, plan_context, active, key, future) -> Iterator[DagsterEvent]:
        """The step's events; a lost worker or a task that raised fails (or retries) it."""
        try:
            events = deserialize_value(future.result(), list)
        except Exception:
            error = serializable_error_info_from_exc_info(sys.exc_info())
            step_context = plan_context.for_step(active.get_step_by_key(key))
            yield DagsterEvent.engine_event(step_context, f"Dask task of step {key} failed",
                                            EngineEventData.engine_error(error))
            events = [self.log_failure_or_retry_event_after_error(
                step_context, error, active.get_known_state())]
        for event in events:
            yield event
            active.handle_event(event)
            if event.is_resource_init_failure:
                step_context = plan_context.for_step(active.get_step_by_key(key))
                failure = self.log_failure_or_retry_event_after_error(
                    step_context, event.engine_event_data.error, active.get_known_state())
                yield failure
                active.handle_event(failure)
