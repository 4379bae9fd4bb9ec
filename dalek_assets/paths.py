"""Default locations: the simulated archive, the warehouse and the Dagster instance.

Everything lives inside the project folder (git-ignored ``data/`` and ``.dagster/``) so that
``dalek demo`` and a plain ``dagster dev`` in the repository root see the same warehouse and the
same run history. ``DALEK_ARCHIVE`` and ``DALEK_WAREHOUSE`` point a deployment elsewhere.
"""

from __future__ import annotations

import os
from pathlib import Path

ARCHIVE_ENV_VAR = "DALEK_ARCHIVE"
WAREHOUSE_ENV_VAR = "DALEK_WAREHOUSE"


def project_root() -> Path:
    """The repository holding ``dagster.yaml``: the source checkout, else the working folder."""
    checkout = Path(__file__).resolve().parents[1]
    if (checkout / "dagster.yaml").is_file():
        return checkout
    return Path.cwd()


def default_archive() -> Path:
    return Path(os.environ.get(ARCHIVE_ENV_VAR) or project_root() / "data" / "archive")


def default_warehouse() -> Path:
    return Path(os.environ.get(WAREHOUSE_ENV_VAR) or project_root() / "data" / "warehouse")
