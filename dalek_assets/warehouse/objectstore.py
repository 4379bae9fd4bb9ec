"""Where a warehouse's files live: a local folder, or an S3 prefix ``s3://bucket/prefix``.

:class:`~dalek_assets.warehouse.store.Warehouse` sees the same few operations on both (write a
Parquet file whole, read one, its footer, list files, a lock), so its layout, lineage and data
versions are identical on a disk and in a bucket (issue 13, "object storage"). The paper keeps
its dataset on local disks; object storage is this project's addition for a deployment whose
workers share no filesystem.

**Atomic replace.** Locally a partition is written to a hidden temporary file in its folder,
fsynced and renamed over the old one (POSIX ``rename`` is atomic). S3 has no rename, and needs
none: one partition is one object, serialised whole in memory first and then sent in one
``PutObject`` (or, above the multipart threshold, one multipart upload). S3 makes an object
visible only when that request (or ``CompleteMultipartUpload``) succeeds, and then whole; a failed
or interrupted upload leaves the old object in place (an abandoned multipart upload is invisible
to GET and LIST; a bucket lifecycle rule ``AbortIncompleteMultipartUpload`` reclaims its parts).
No temporary object is ever listed. A reader reads a partition with one GET of the whole object
(:meth:`S3Store.read_table`), which S3 serves from a single version, and checks that it got
exactly the size it was told; if the object was replaced between the two, the bytes do not
parse or the size differs, and it reads again. So a reader gets the old partition or the new
one, never half of one.

**Locks.** S3 has no shared lock, so :meth:`S3Store.lock` serialises only the processes of one
host (an flock in the temporary folder, keyed by the URI). What needs one (the calibration
registry's version numbers) is safe across hosts only with a single writer host.

Configuration comes from the standard AWS variables: ``AWS_ENDPOINT_URL_S3`` or
``AWS_ENDPOINT_URL`` (MinIO, Ceph, moto; ``http://`` selects plain HTTP), ``AWS_ACCESS_KEY_ID``,
``AWS_SECRET_ACCESS_KEY``, ``AWS_SESSION_TOKEN``, ``AWS_REGION`` or ``AWS_DEFAULT_REGION``;
without keys, pyarrow's default AWS credential chain (config files, instance metadata) applies.
"""

from __future__ import annotations

import fcntl
import hashlib
import os
import tempfile
import uuid
from collections.abc import Iterator, Mapping
from contextlib import contextmanager
from pathlib import Path
from urllib.parse import urlsplit

import pyarrow as pa
import pyarrow.fs as pafs
import pyarrow.parquet as pq

S3_SCHEME = "s3://"
#: Reads of an object that was replaced mid-read before giving up.
READ_ATTEMPTS = 4


def is_s3(root: str | os.PathLike) -> bool:
    """``s3://bucket/prefix``; also ``s3:/bucket/prefix``, what ``Path`` makes of it (it
    collapses the double slash), so a URI that went through ``Path()`` or ``str(Path())``
    still works."""
    return str(root).startswith("s3:/")


def s3_filesystem(env: Mapping[str, str] | None = None) -> pafs.S3FileSystem:
    """A pyarrow S3 filesystem configured from the standard AWS environment variables."""
    env = os.environ if env is None else env
    kwargs: dict = {}
    endpoint = env.get("AWS_ENDPOINT_URL_S3") or env.get("AWS_ENDPOINT_URL")
    if endpoint:
        parts = urlsplit(endpoint if "://" in endpoint else f"https://{endpoint}")
        kwargs["endpoint_override"] = parts.netloc + parts.path.rstrip("/")
        kwargs["scheme"] = parts.scheme
    region = env.get("AWS_REGION") or env.get("AWS_DEFAULT_REGION")
    if region:
        kwargs["region"] = region
    if env.get("AWS_ACCESS_KEY_ID") and env.get("AWS_SECRET_ACCESS_KEY"):
        kwargs.update(access_key=env["AWS_ACCESS_KEY_ID"], secret_key=env["AWS_SECRET_ACCESS_KEY"],
                      session_token=env.get("AWS_SESSION_TOKEN") or None)
    # allow_delayed_open: a small object is one PutObject at close() (no multipart round trips)
    return pafs.S3FileSystem(allow_delayed_open=True, **kwargs)


def _parquet_bytes(table: pa.Table, **write_options) -> pa.Buffer:
    sink = pa.BufferOutputStream()
    pq.write_table(table, sink, **write_options)
    return sink.getvalue()


class LocalStore:
    """A warehouse folder: temporary file + fsync + rename, flocks."""

    is_local = True

    def __init__(self, root: str | os.PathLike):
        self.root = Path(root).resolve()

    def location(self, rel: str) -> Path:
        return self.root / rel

    def exists(self, rel: str) -> bool:
        return (self.root / rel).is_file()

    def write_parquet(self, rel: str, table: pa.Table, **write_options) -> Path:
        final = self.root / rel
        final.parent.mkdir(parents=True, exist_ok=True)
        tmp = final.parent / f".{final.name}.{uuid.uuid4().hex}.tmp"
        try:
            pq.write_table(table, tmp, **write_options)
            with open(tmp, "rb") as fh:
                os.fsync(fh.fileno())
            os.replace(tmp, final)
        finally:
            tmp.unlink(missing_ok=True)
        return final

    def read_table(self, rel: str, columns: list[str] | None = None) -> pa.Table:
        return pq.read_table(self.root / rel, columns=columns)

    def read_metadata(self, rel: str) -> pq.FileMetaData:
        return pq.read_metadata(self.root / rel)

    def glob(self, rel_dir: str, depth: int, name: str) -> list[tuple[str, ...]]:
        """Files called ``name`` exactly ``depth`` folders below ``rel_dir``: their folders."""
        base = self.root / rel_dir
        return [p.relative_to(base).parts[:-1]
                for p in base.glob("/".join(["*"] * depth + [name]))]

    def top_dirs_with(self, name: str) -> set[str]:
        """First-level folders holding a file called ``name`` at any depth."""
        if not self.root.is_dir():
            return set()
        return {d.name for d in self.root.iterdir()
                if d.is_dir() and any(d.glob(f"**/{name}"))}

    @contextmanager
    def lock(self, rel: str) -> Iterator[None]:
        """An exclusive flock on ``rel`` (blocking), shared by every process of this host and of
        any host mounting the folder with working flocks."""
        path = self.root / rel
        path.parent.mkdir(parents=True, exist_ok=True)
        with open(path, "w") as fh:
            fcntl.flock(fh, fcntl.LOCK_EX)
            try:
                yield
            finally:
                fcntl.flock(fh, fcntl.LOCK_UN)


class S3Store:
    """An S3 prefix (see the module docstring for why writes are atomic without a rename)."""

    is_local = False

    def __init__(self, uri: str | os.PathLike, fs: pafs.FileSystem | None = None):
        text = str(uri)
        rest = text.removeprefix("s3:/").removeprefix("/")
        bucket, _, prefix = rest.strip("/").partition("/")
        if len(bucket) < 3:
            raise ValueError(f"not an S3 URI s3://bucket[/prefix]: {text!r}")
        self.bucket, self.prefix = bucket, prefix.strip("/")
        self.root = f"{S3_SCHEME}{self.base}"
        self.fs = fs if fs is not None else s3_filesystem()

    @property
    def base(self) -> str:
        """``bucket/prefix``: pyarrow's path of the root."""
        return f"{self.bucket}/{self.prefix}" if self.prefix else self.bucket

    def _key(self, rel: str) -> str:
        return f"{self.base}/{rel}" if rel else self.base

    def location(self, rel: str) -> str:
        return f"{S3_SCHEME}{self._key(rel)}"

    def exists(self, rel: str) -> bool:
        return self.fs.get_file_info(self._key(rel)).type == pafs.FileType.File

    def write_parquet(self, rel: str, table: pa.Table, **write_options) -> str:
        """The whole file is built in memory, then sent in one request (one PutObject, or one
        multipart upload completed at ``close()``): S3 shows the new object whole, or not at
        all. Nothing is written before the file is complete, so an exception while
        serialising never reaches S3."""
        data = _parquet_bytes(table, **write_options)
        out = self.fs.open_output_stream(self._key(rel))
        out.write(data)
        out.close()
        return self.location(rel)

    def _read_object(self, rel: str) -> pa.Buffer:
        """The whole object in one GET; ``ValueError`` if it changed size under the read."""
        with self.fs.open_input_file(self._key(rel)) as fh:  # HEAD: the current size
            size = fh.size()
            data = fh.read_buffer(size)  # one ranged GET of [0, size)
        if data.size != size:
            raise ValueError(f"{self.location(rel)}: read {data.size} of {size} bytes")
        return data

    def read_table(self, rel: str, columns: list[str] | None = None) -> pa.Table:
        """One partition, whole: old or new, never a mix (see the module docstring)."""
        for attempt in range(READ_ATTEMPTS):
            try:
                return pq.read_table(pa.BufferReader(self._read_object(rel)), columns=columns)
            except FileNotFoundError:
                raise
            except (ValueError, OSError, pa.ArrowException):
                if attempt == READ_ATTEMPTS - 1:  # not a replace race: a bad object
                    raise
        raise AssertionError("unreachable")

    def read_metadata(self, rel: str) -> pq.FileMetaData:
        """The footer alone (a HEAD and one ranged GET of the file's tail), read again if the
        object was replaced between the two."""
        for attempt in range(READ_ATTEMPTS):
            try:
                return pq.read_metadata(self._key(rel), filesystem=self.fs)
            except FileNotFoundError:
                raise
            except (OSError, pa.ArrowException):
                if attempt == READ_ATTEMPTS - 1:
                    raise
        raise AssertionError("unreachable")

    def _files(self, rel_dir: str, name: str) -> list[tuple[str, ...]]:
        """Every object called ``name`` below ``rel_dir`` (one paginated LIST), as the parts of
        its key below ``rel_dir``."""
        base = self._key(rel_dir)
        infos = self.fs.get_file_info(pafs.FileSelector(base, recursive=True,
                                                        allow_not_found=True))
        out = []
        for info in infos:
            if info.type == pafs.FileType.File and info.base_name == name:
                out.append(tuple(info.path[len(base) + 1:].split("/")))
        return out

    def glob(self, rel_dir: str, depth: int, name: str) -> list[tuple[str, ...]]:
        return [parts[:-1] for parts in self._files(rel_dir, name) if len(parts) == depth + 1]

    def top_dirs_with(self, name: str) -> set[str]:
        return {parts[0] for parts in self._files("", name) if len(parts) > 1}

    @contextmanager
    def lock(self, rel: str) -> Iterator[None]:
        """S3 has no lock: this flock serialises the processes of this host only."""
        digest = hashlib.sha256(self.location(rel).encode()).hexdigest()[:16]
        folder = Path(tempfile.gettempdir()) / "dalek-s3-locks"
        folder.mkdir(parents=True, exist_ok=True)
        with open(folder / f"{digest}.lock", "w") as fh:
            fcntl.flock(fh, fcntl.LOCK_EX)
            try:
                yield
            finally:
                fcntl.flock(fh, fcntl.LOCK_UN)


Store = LocalStore | S3Store


def open_store(root: str | os.PathLike) -> Store:
    """The store of a warehouse root: ``s3://bucket/prefix`` or a local folder."""
    return S3Store(root) if is_s3(root) else LocalStore(root)
