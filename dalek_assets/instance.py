"""The project's Dagster instance, for commands that run or record outside ``dagster dev``
(``dalek demo``, ``dalek backfill --in-process``, ``dalek review import``)."""

from __future__ import annotations

import contextlib
import os
from collections.abc import Iterator
from pathlib import Path

#: Resource settings that are paths: made absolute before the chdir below, so a relative
#: ``DALEK_WAREHOUSE=data/x`` still means the caller's folder.
PATH_ENV_VARS = ("DALEK_ARCHIVE", "DALEK_WAREHOUSE", "DALEK_SITE", "DALEK_DETECTOR_MODEL")


@contextlib.contextmanager
def project_instance() -> Iterator:
    """``$DAGSTER_HOME``'s instance if set, else the repository's (what ``dagster dev`` uses:
    ``dagster.yaml``'s storage paths are relative to the repository root)."""
    import dagster as dg

    from dalek_assets.paths import project_root

    for name in PATH_ENV_VARS:
        if os.environ.get(name):
            os.environ[name] = str(Path(os.environ[name]).resolve())
    if os.environ.get("DAGSTER_HOME"):
        with dg.DagsterInstance.get() as instance:
            yield instance
        return
    root = project_root()
    with contextlib.chdir(root), dg.DagsterInstance.from_config(str(root)) as instance:
        yield instance
