"""Row ids that are unique across the whole warehouse without any coordination between runs.

A camera-day partition owns the id block ``camera * 10**15 + YYYYMMDD * 10**7 + [1, 10**7)``,
so parallel backfill runs never hand out the same id, and an id says where it came from
(``1202401150000042``: camera 1, 2024-01-15, number 42).
"""

from __future__ import annotations

from datetime import date

BLOCK = 10**7


def camera_day_id_base(camera: int, day: date) -> int:
    return int(camera) * 10**15 + int(day.strftime("%Y%m%d")) * BLOCK
