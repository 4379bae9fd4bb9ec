"""Resources: which site file, which raw archive and which warehouse a run uses."""


from pathlib import Path

import dagster as dg

from dalek_assets.paths import default_archive, default_warehouse
from dalek_assets.site import SiteConfig, load_site
from dalek_assets.warehouse.store import Warehouse


class SiteResource(dg.ConfigurableResource):
    """The site configuration; empty ``path`` means ``$DALEK_SITE`` or the packaged default."""

    path: str = ""

    def load(self) -> SiteConfig:
        return load_site(self.path or None)


class ArchiveResource(dg.ConfigurableResource):
    """Root folder of the raw video archive (``cam<N>/<YYYY-MM-DD>/*.mp4``)."""

    root: str

    @property
    def path(self) -> Path:
        return Path(self.root)


class WarehouseResource(dg.ConfigurableResource):
    """Root folder of the Parquet warehouse and its DuckDB catalogue."""

    root: str

    def get(self) -> Warehouse:
        return Warehouse(self.root)


def default_resources() -> dict[str, dg.ConfigurableResource]:
    return {
        "site": SiteResource(),
        "archive": ArchiveResource(root=str(default_archive())),
        "warehouse": WarehouseResource(root=str(default_warehouse())),
    }
