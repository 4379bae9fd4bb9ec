"""Where the raw archive lives: a local folder, or object storage (``s3://bucket/prefix``).

Issue 13, item 4 (storage that several machines share; the paper's archive is one file server,
section "The Dalek Infrared Camera Array"): ``DALEK_ARCHIVE`` / the ``archive`` resource's
``root`` may be an ``s3://`` URI, read through :class:`pyarrow.fs.S3FileSystem`, configured as
the warehouse's (:func:`dalek_assets.warehouse.objectstore.s3_filesystem`: the endpoint and
credentials from the standard AWS variables, never from the code).

* **Listing** (:meth:`ArchiveRoot.files`, :meth:`ArchiveRoot.dirs`) asks for one prefix at a time
  with the ``/`` delimiter (a ``ListObjectsV2`` per camera-day folder, 1,000 keys a page): the
  ingest never lists the bucket. S3 has no folders: a "folder" exists while an object (or a
  ``…/`` marker) is under its prefix.
* **Decoding**: OpenCV reads local files only. :func:`open_local` copies one object to a
  temporary folder in 8 MiB chunks (memory bounded whatever the segment's size), yields the
  local path, and deletes it when the block ends; the frames are then streamed from that file as
  from the local archive, never a segment in memory. The temporary copy keeps the object's key
  as folders, so the file name and its day folder parse as in the archive (``bucket/prefix/cam1/
  2024-01-10/cam1_….mp4``). A local path passes through unchanged: one code path for both.

A missing or unreadable object raises :class:`OSError` (``FileNotFoundError`` when it is gone),
which the readers record like a local file that cannot be read (``video_segments``: ``corrupt``
with the reason; ``detection_segments``: ``error``), never a failed run.
"""

from __future__ import annotations

import os
import tempfile
from collections.abc import Iterator
from contextlib import ExitStack, contextmanager
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path, PurePath, PurePosixPath

import pyarrow.fs as pafs

from dalek_assets.warehouse.objectstore import S3_SCHEME, is_s3, s3_filesystem

CHUNK_BYTES = 8 << 20


def is_remote(root: str | os.PathLike) -> bool:
    """``root`` names object storage: ``s3://…`` (or ``s3:/…``, what :class:`Path` makes of it)."""
    return is_s3(root)


def _normal_uri(root: str | os.PathLike) -> str:
    text = os.fspath(root)
    rest = text[len("s3:/"):].lstrip("/").rstrip("/")
    if not rest:
        raise ValueError(f"{text!r}: an s3 archive root names a bucket (s3://bucket[/prefix])")
    return S3_SCHEME + rest


@lru_cache(maxsize=8)
def _filesystem(settings: tuple) -> pafs.S3FileSystem:
    return s3_filesystem(dict(settings))


def archive_filesystem() -> pafs.S3FileSystem:
    """The warehouse's S3 client configuration
    (:func:`dalek_assets.warehouse.objectstore.s3_filesystem`: the standard AWS variables), one
    client per distinct set of those variables."""
    return _filesystem(tuple(sorted((k, v) for k, v in os.environ.items()
                                    if k.startswith("AWS_"))))


@dataclass(frozen=True)
class ObjectStat:
    """What a listing says of one object: the fields :mod:`os.stat_result` users read."""

    st_size: int
    st_mtime_ns: int


class ArchiveRoot:
    """The archive root, local or ``s3://``: paths under it, listings, existence.

    Local paths are :class:`Path`; object paths are :class:`PurePosixPath` of ``bucket/key``
    (pyarrow's form); :meth:`uri_of` turns either into what the tables store and the readers
    accept.
    """

    def __init__(self, root: str | os.PathLike) -> None:
        self.remote = is_remote(root)
        if self.remote:
            self.uri = _normal_uri(root)
            self.base: PurePath = PurePosixPath(self.uri[len(S3_SCHEME):])
            self.fs = archive_filesystem()
        else:
            self.base = Path(root)
            self.uri = str(self.base)
            self.fs = None

    def __repr__(self) -> str:
        return f"ArchiveRoot({self.uri!r})"

    @property
    def root(self) -> str | Path:
        """What :func:`~dalek_assets.ingest.archive.list_segments` takes: a Path or the URI."""
        return self.uri if self.remote else self.base

    def join(self, rel: str) -> PurePath:
        return self.base / rel if rel else self.base

    def locate(self, rel: str) -> str | Path:
        """``rel`` (posix, under the root) as a reader's argument: a Path, or an s3 URI."""
        return self.uri_of(self.join(rel)) if self.remote else self.join(rel)

    def uri_of(self, path: PurePath) -> str:
        return S3_SCHEME + path.as_posix() if self.remote else str(path)

    def relative(self, path: PurePath) -> str:
        return path.relative_to(self.base).as_posix()

    def is_dir(self, path: PurePath | None = None) -> bool:
        """The root (or ``path`` under it) exists as a folder; on S3: objects are under it."""
        path = self.base if path is None else path
        if not self.remote:
            return Path(path).is_dir()
        return self.fs.get_file_info(path.as_posix()).type == pafs.FileType.Directory

    def _list(self, path: PurePath, recursive: bool = False) -> list[pafs.FileInfo]:
        return self.fs.get_file_info(pafs.FileSelector(path.as_posix(), allow_not_found=True,
                                                       recursive=recursive))

    def dirs(self, path: PurePath) -> list[PurePosixPath]:
        """The sub-"folders" of an object prefix (its common prefixes), one listing."""
        return sorted(PurePosixPath(i.path) for i in self._list(path)
                      if i.type == pafs.FileType.Directory)

    def files(self, path: PurePath, recursive: bool = False
              ) -> list[tuple[PurePosixPath, ObjectStat]]:
        """(path, size and mtime) of the objects under a prefix, non-hidden names only."""
        out = []
        for i in self._list(path, recursive):
            p = PurePosixPath(i.path)
            if i.type == pafs.FileType.File and not p.name.startswith("."):
                out.append((p, ObjectStat(int(i.size), int(i.mtime_ns or 0))))
        return sorted(out)

    def size(self, path: PurePath, listed: int | None = None) -> int:
        if listed is not None:
            return listed
        if not self.remote:
            return Path(path).stat().st_size
        return int(self.fs.get_file_info(path.as_posix()).size)


def _fetch(fs: pafs.FileSystem, key: str, uri: str, dest: Path) -> None:
    try:
        with fs.open_input_stream(key) as src, open(dest, "wb") as dst:
            while chunk := src.read(CHUNK_BYTES):
                dst.write(chunk)
    except FileNotFoundError:
        raise FileNotFoundError(f"{uri}: no such object") from None
    except OSError as exc:
        raise OSError(f"{uri}: cannot be fetched: {exc}") from exc


@contextmanager
def open_local(uri: str | os.PathLike) -> Iterator[Path]:
    """A local file holding ``uri`` for the block: the path itself when local, else a temporary
    copy of the object (streamed in :data:`CHUNK_BYTES` chunks, deleted afterwards).

    Raises :class:`OSError` (``FileNotFoundError`` for a missing object) before the block runs
    when the object cannot be fetched."""
    if not is_remote(uri):
        yield Path(uri)
        return
    uri = _normal_uri(uri)
    key = uri[len(S3_SCHEME):]
    with tempfile.TemporaryDirectory(prefix="dalek-segment-") as tmp:
        local = Path(tmp, *PurePosixPath(key).parts)
        local.parent.mkdir(parents=True, exist_ok=True)
        _fetch(archive_filesystem(), key, uri, local)
        yield local


@contextmanager
def open_video(path: str | os.PathLike) -> Iterator[Path]:
    """:func:`open_local` for the video readers: an object that cannot be fetched raises
    :class:`ValueError`, as a local file the decoder cannot open does."""
    with ExitStack() as stack:
        try:
            local = stack.enter_context(open_local(path))
        except OSError as exc:
            raise ValueError(f"{os.fspath(path)}: cannot be opened as a video ({exc})") from exc
        yield local
