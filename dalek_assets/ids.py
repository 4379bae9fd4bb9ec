"""Row ids that are unique across the whole warehouse without any coordination between runs.

A camera-day partition owns the id block ``camera * 10**15 + YYYYMMDD * 10**7 + [1, 10**7)``,
so parallel backfill runs never hand out the same id, and an id says where it came from
(``1202401150000042``: camera 1, 2024-01-15, number 42).
"""

from __future__ import annotations

from datetime import date

import numpy as np

BLOCK = 10**7


def camera_day_id_base(camera: int, day: date) -> int:
    return int(camera) * 10**15 + int(day.strftime("%Y%m%d")) * BLOCK


class IdBlockOverflowError(ValueError):
    """A camera-day produced more rows than its id block holds (they would take the next day's)."""


def require_in_block(camera: int, day: date, first: int, last: int) -> None:
    """Numbers ``first … last`` of a camera-day fit its block, or a loud error.

    An id past the block would be a valid-looking id of the *next* day (``YYYYMMDD + 1``), so the
    partition refuses to be written rather than wrap.
    """
    if first < 1 or last >= BLOCK:
        raise IdBlockOverflowError(
            f"camera {camera} on {day}: rows numbered {first:,} to {last:,} need ids past the "
            f"camera-day's block of {BLOCK - 1:,}; they would collide with the next day's ids. "
            "Split the day or widen the block (a warehouse-wide id change)."
        )


def camera_day_ids(camera: int, day: date, n: int, first: int = 1):
    """Ids ``base + first … base + first + n - 1`` of the camera-day's block."""
    if n:
        require_in_block(camera, day, first, first + n - 1)
    return camera_day_id_base(camera, day) + np.arange(first, first + n, dtype=np.int64)


def in_block(ids, camera: int, day: date):
    """Boolean mask: which ``ids`` lie inside the camera-day's block (number 1 … 10**7 - 1)."""
    offset = np.asarray(ids, dtype=np.int64) - camera_day_id_base(camera, day)
    return (offset >= 1) & (offset < BLOCK)
