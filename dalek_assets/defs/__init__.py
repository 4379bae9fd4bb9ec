"""Dagster definitions: partitions, resources, assets and schedules (thin wrappers over the
pure functions in the science subpackages)."""
