"""A real PostgreSQL server for tests (issue 13, item 4: the instance on PostgreSQL).

``DALEK_TEST_POSTGRES_URL`` (``postgresql://user:password@host:port/db``; the user needs
CREATEDB) names an existing server; otherwise a throwaway cluster of Debian's ``postgresql``
package (which ``.ci/run`` installs) is created with ``initdb`` in a temporary folder, started
with ``pg_ctl`` on a free loopback port (password authentication over TCP, as a real deployment
uses) and removed at the end of the session. Missing binaries skip the tests locally but fail
them when ``CI`` is set, so CI can never pass by skipping.

Use the fixtures by assigning them in a test module (an import would read as unused to ruff):
``pg_server = pgserver.pg_server`` and ``pg_database = pgserver.pg_database``. Outside pytest
(a benchmark), :func:`postgres_server` is the same server as a context manager.
"""

from __future__ import annotations

import contextlib
import glob
import os
import pwd
import shutil
import socket
import subprocess
import tempfile
import threading
import uuid
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from urllib.parse import quote, unquote, urlsplit

import pytest

URL_ENV = "DALEK_TEST_POSTGRES_URL"
USER, PASSWORD = "dalek", "dalek-test-password"  # a throwaway cluster's superuser


class PostgresUnavailable(RuntimeError):
    """No server given and no PostgreSQL binaries to start one."""


@dataclass(frozen=True)
class PgDatabase:
    """Connection parameters of one database."""

    host: str
    port: int
    user: str
    password: str
    db_name: str

    @property
    def url(self) -> str:
        auth = quote(self.user) + (f":{quote(self.password)}" if self.password else "")
        return f"postgresql://{auth}@{self.host}:{self.port}/{self.db_name}"

    @property
    def dagster_url(self) -> str:
        """For Dagster's ``postgres_url`` (SQLAlchemy): psycopg2 named, since SQLAlchemy 2.1's
        default driver for ``postgresql://`` is psycopg 3, which is not installed."""
        return self.url.replace("postgresql://", "postgresql+psycopg2://", 1)

    def dagster_env(self) -> dict[str, str]:
        """The variables ``deploy/dagster-postgres.yaml`` reads."""
        return {"DAGSTER_PG_HOST": self.host, "DAGSTER_PG_PORT": str(self.port),
                "DAGSTER_PG_USER": self.user, "DAGSTER_PG_PASSWORD": self.password,
                "DAGSTER_PG_DB": self.db_name}

    def connect(self):
        import psycopg2

        return psycopg2.connect(host=self.host, port=self.port, user=self.user,
                                password=self.password, dbname=self.db_name)

    @classmethod
    def from_url(cls, url: str) -> PgDatabase:
        u = urlsplit(url)
        if u.scheme not in ("postgresql", "postgres") or not u.hostname:
            raise ValueError(f"{URL_ENV} is not a postgresql://user:password@host:port/db URL")
        return cls(host=u.hostname, port=u.port or 5432, user=unquote(u.username or ""),
                   password=unquote(u.password or ""), db_name=u.path.lstrip("/") or "postgres")


class PgServer:
    """A server the tests may create databases on (through ``admin``)."""

    def __init__(self, admin: PgDatabase):
        self.admin = admin

    def _execute(self, statement) -> None:
        conn = self.admin.connect()
        try:
            conn.autocommit = True  # CREATE/DROP DATABASE cannot run in a transaction
            with conn.cursor() as cur:
                cur.execute(statement)
        finally:
            conn.close()

    def create_database(self, name: str | None = None) -> PgDatabase:
        """A new, empty database (a unique name unless given)."""
        from psycopg2 import sql

        name = name or f"dalek_test_{uuid.uuid4().hex[:12]}"
        self._execute(sql.SQL("CREATE DATABASE {}").format(sql.Identifier(name)))
        a = self.admin
        return PgDatabase(a.host, a.port, a.user, a.password, name)

    def drop_database(self, name: str) -> None:
        from psycopg2 import sql

        # FORCE (PostgreSQL >= 13): a connection pool left open must not keep it alive.
        self._execute(sql.SQL("DROP DATABASE IF EXISTS {} WITH (FORCE)").format(
            sql.Identifier(name)))


def find_bindir() -> Path | None:
    """The folder with ``initdb`` and ``pg_ctl``: ``pg_config --bindir``, else the newest
    ``/usr/lib/postgresql/*/bin`` (Debian's ``postgresql`` puts them there, not on PATH)."""
    candidates = []
    if shutil.which("pg_config"):
        out = subprocess.run(["pg_config", "--bindir"], capture_output=True, text=True)
        if out.returncode == 0:
            candidates.append(Path(out.stdout.strip()))

    def version(path: str) -> tuple[int, ...]:
        v = Path(path).parent.name
        return tuple(int(x) for x in v.split(".") if x.isdigit())

    candidates += [Path(p) for p in sorted(glob.glob("/usr/lib/postgresql/*/bin"), key=version,
                                           reverse=True)]
    for c in candidates:
        if (c / "initdb").is_file() and (c / "pg_ctl").is_file():
            return c
    return None


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _as_server_user(argv: list[str]) -> list[str]:
    """PostgreSQL refuses to run as root: drop to the ``postgres`` user when we are root."""
    return ["runuser", "-u", "postgres", "--", *argv] if os.geteuid() == 0 else argv


@contextlib.contextmanager
def _throwaway_cluster() -> Iterator[PgServer]:
    bindir = find_bindir()
    if bindir is None:
        raise PostgresUnavailable(
            "no PostgreSQL binaries (initdb, pg_ctl): install Debian's postgresql package "
            f"(`.ci/run` does) or set {URL_ENV}")
    if os.geteuid() == 0:
        try:
            owner = pwd.getpwnam("postgres")
        except KeyError as e:
            raise PostgresUnavailable("running as root and there is no `postgres` user") from e
    # In /tmp itself (pytest's tmp folders are root-only, and the socket path must stay short).
    base = Path(tempfile.mkdtemp(prefix="dalek-pg-"))
    data, sock, pwfile, log = base / "data", base / "sock", base / "pw", base / "server.log"
    sock.mkdir()
    pwfile.write_text(PASSWORD + "\n")
    if os.geteuid() == 0:
        for p in (base, sock, pwfile):
            os.chown(p, owner.pw_uid, owner.pw_gid)

    def run(*argv: str, check: bool = True) -> subprocess.CompletedProcess:
        out = subprocess.run(_as_server_user([str(bindir / argv[0]), *argv[1:]]),
                             capture_output=True, text=True, timeout=120)
        if check and out.returncode != 0:
            tail = log.read_text()[-2000:] if log.exists() else ""
            raise RuntimeError(f"{argv[0]} failed ({out.returncode}):\n{out.stdout}\n"
                               f"{out.stderr}\n{tail}")
        return out

    started = False
    try:
        # Password (SCRAM) over TCP, as a deployment connects; the Unix socket trusts the
        # server user only (it lives in our private folder). No fsync: a test cluster.
        run("initdb", "-D", str(data), "-U", USER, f"--pwfile={pwfile}", "-E", "UTF8",
            "--auth-local=trust", "--auth-host=scram-sha-256", "--no-sync")
        for _attempt in range(3):  # the free port may be taken between probe and bind
            port = _free_port()
            opts = (f"-p {port} -k {sock} -c listen_addresses=127.0.0.1 -c fsync=off "
                    "-c full_page_writes=off -c synchronous_commit=off -c max_connections=200")
            out = run("pg_ctl", "-D", str(data), "-l", str(log), "-w", "-t", "60", "-o", opts,
                      "start", check=False)
            if out.returncode == 0:
                started = True
                break
        if not started:
            raise RuntimeError(f"pg_ctl start failed:\n{out.stdout}\n{out.stderr}\n"
                               f"{log.read_text()[-2000:] if log.exists() else ''}")
        yield PgServer(PgDatabase("127.0.0.1", port, USER, PASSWORD, "postgres"))
    finally:
        if started:
            run("pg_ctl", "-D", str(data), "-m", "immediate", "-w", "stop", check=False)
        shutil.rmtree(base, ignore_errors=True)


@contextlib.contextmanager
def postgres_server() -> Iterator[PgServer]:
    """``DALEK_TEST_POSTGRES_URL``'s server, else a throwaway cluster for the ``with`` block."""
    if os.environ.get(URL_ENV):
        yield PgServer(PgDatabase.from_url(os.environ[URL_ENV]))
        return
    with _throwaway_cluster() as server:
        yield server


def under_ci() -> bool:
    return os.environ.get("CI", "").strip().lower() not in ("", "0", "false", "no")


# One server per test process, however many modules register the fixture (each module's
# assignment is a fixture definition of its own, and pytest would start one per definition).
_lock = threading.Lock()
_shared: dict = {"stack": None, "server": None, "users": 0}


def _acquire() -> PgServer:
    with _lock:
        if _shared["server"] is None:
            stack = contextlib.ExitStack()
            _shared["server"] = stack.enter_context(postgres_server())
            _shared["stack"] = stack
        _shared["users"] += 1
        return _shared["server"]


def _release() -> None:
    with _lock:
        _shared["users"] -= 1
        if _shared["users"] == 0:
            stack, _shared["stack"], _shared["server"] = _shared["stack"], None, None
            stack.close()


@pytest.fixture(scope="session")
def pg_server() -> Iterator[PgServer]:
    """A running PostgreSQL server for the session (skipped locally without binaries, failed
    under CI)."""
    try:
        server = _acquire()
    except PostgresUnavailable as e:
        if under_ci():
            pytest.fail(f"PostgreSQL is required under CI: {e}")
        pytest.skip(str(e))
    try:
        yield server
    finally:
        _release()


@pytest.fixture
def pg_database(pg_server: PgServer) -> Iterator[PgDatabase]:
    """A fresh database for one test, dropped afterwards."""
    db = pg_server.create_database()
    try:
        yield db
    finally:
        pg_server.drop_database(db.db_name)
