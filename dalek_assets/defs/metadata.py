"""Dagster metadata of a warehouse write: row count, schema, path, data and code version."""

from __future__ import annotations

import dagster as dg
import pyarrow as pa

from dalek_assets.warehouse.store import Lineage, WriteResult


def lineage(context: dg.AssetExecutionContext) -> Lineage:
    """Run id and the asset's code version (a multi-asset's outputs share one), stamped on
    every row it writes."""
    versions = context.assets_def.code_versions_by_key
    key = next(iter(sorted(context.selected_asset_keys)))
    return Lineage(run_id=context.run.run_id, code_version=versions.get(key) or "unversioned")


def table_schema(schema: pa.Schema) -> dg.TableSchema:
    return dg.TableSchema(
        columns=[dg.TableColumn(name=f.name, type=str(f.type)) for f in schema]
    )


def write_metadata(result: WriteResult, code_version: str, **extra) -> dict:
    return {
        "dagster/row_count": result.row_count,
        "dagster/column_schema": table_schema(result.schema),
        "path": dg.MetadataValue.path(str(result.path)),
        "data_version": result.data_version,
        "code_version": code_version,
        **extra,
    }


def materialize_result(results: list[WriteResult], code_version: str, **extra):
    """One MaterializeResult for the run's partition(s); a range run reports their sum."""
    if len(results) == 1:
        only = results[0]
        return dg.MaterializeResult(
            metadata=write_metadata(only, code_version, **extra),
            data_version=dg.DataVersion(only.data_version),
        )
    return dg.MaterializeResult(
        metadata={
            "dagster/row_count": sum(r.row_count for r in results),
            "dagster/column_schema": table_schema(results[0].schema),
            "partitions_written": len(results),
            "paths": dg.MetadataValue.json([str(r.path) for r in results]),
            "code_version": code_version,
            **extra,
        }
    )
