"""A real S3 endpoint for tests: moto's server on 127.0.0.1 (an ephemeral port), one bucket.

Import the fixtures where needed (they are plain pytest fixtures, no plugin)::

    from tests.s3server import s3_env, s3_server  # noqa: F401  (fixtures)

    def test_x(s3_env):                  # AWS_* set in os.environ for this test
        root = s3_env.uri("my-test")     # s3://dalek-test/<unique>/my-test
        Warehouse(root) ...

``s3_server`` (session-scoped: one server per xdist worker) yields an :class:`S3Server` whose
``env`` holds the variables a client needs (``AWS_ENDPOINT_URL`` http://127.0.0.1:PORT,
``AWS_ACCESS_KEY_ID``, ``AWS_SECRET_ACCESS_KEY``, ``AWS_DEFAULT_REGION``, ``AWS_REGION``); pass
them to a subprocess, or use ``with server.environ():`` in a module-scoped fixture. ``s3_env``
sets them in ``os.environ`` for one test. Objects stay in the server's memory until the session
ends, so each test takes its own prefix (``uri``).
"""

from __future__ import annotations

import logging
import uuid
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field

import pyarrow.fs as pafs
import pytest

BUCKET = "dalek-test"
REGION = "us-east-1"


@dataclass
class S3Server:
    endpoint: str
    bucket: str
    env: dict[str, str] = field(default_factory=dict)

    def uri(self, name: str = "") -> str:
        """A fresh ``s3://bucket/<unique>/name`` (nothing there yet)."""
        prefix = f"{uuid.uuid4().hex[:12]}/{name}".rstrip("/")
        return f"s3://{self.bucket}/{prefix}"

    def filesystem(self, **kwargs) -> pafs.S3FileSystem:
        """A pyarrow client of this server (for listing or planting objects in tests)."""
        return pafs.S3FileSystem(endpoint_override=self.endpoint, access_key="testing",
                                 secret_key="testing", region=REGION, **kwargs)

    def keys(self, uri: str) -> list[str]:
        """Every object key under ``uri`` (relative to it), sorted."""
        base = uri.removeprefix("s3://").rstrip("/")
        infos = self.filesystem().get_file_info(
            pafs.FileSelector(base, recursive=True, allow_not_found=True))
        return sorted(i.path[len(base) + 1:] for i in infos if i.type == pafs.FileType.File)

    @contextmanager
    def environ(self) -> Iterator[dict[str, str]]:
        """``env`` set in ``os.environ`` inside the block (restored after)."""
        with pytest.MonkeyPatch.context() as mp:
            for k, v in self.env.items():
                mp.setenv(k, v)
            for k in ("AWS_ENDPOINT_URL_S3", "AWS_SESSION_TOKEN", "AWS_PROFILE"):
                mp.delenv(k, raising=False)
            yield self.env


@pytest.fixture(scope="session")
def s3_server() -> Iterator[S3Server]:
    from moto.server import ThreadedMotoServer

    logging.getLogger("werkzeug").setLevel(logging.ERROR)  # no line per request
    server = ThreadedMotoServer(ip_address="127.0.0.1", port=0, verbose=False)
    server.start()
    try:
        host, port = server.get_host_and_port()
        endpoint = f"http://{host}:{port}"
        s3 = S3Server(endpoint, BUCKET, {
            "AWS_ENDPOINT_URL": endpoint, "AWS_ACCESS_KEY_ID": "testing",
            "AWS_SECRET_ACCESS_KEY": "testing", "AWS_DEFAULT_REGION": REGION,
            "AWS_REGION": REGION})
        s3.filesystem(allow_bucket_creation=True).create_dir(BUCKET)
        yield s3
    finally:
        server.stop()


@pytest.fixture
def s3_env(s3_server: S3Server) -> Iterator[S3Server]:
    with s3_server.environ():
        yield s3_server


__all__ = ["BUCKET", "S3Server", "s3_env", "s3_server"]
