"""Shared fixtures: every test runs with its own config and data folders.

A developer's own station config or database decides nothing here.

The database tests get a throw-away PostgreSQL cluster: Debian's server binaries run in a
temporary folder, as the unprivileged ``postgres`` user when the tests run as root
(PostgreSQL refuses root), on a free loopback port, with password authentication. Without
the binaries those tests are skipped, unless ``PMT_LAB_REQUIRE_POSTGRES=1`` (as in CI)
makes that a failure.
"""

from __future__ import annotations

import os
import pwd
import shutil
import socket
import subprocess
import tempfile
import uuid
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import pytest
from sqlalchemy import create_engine
from sqlalchemy.pool import NullPool

PASSWORD = "pmt-test-only-pw"
USER = "pmt"


@dataclass(frozen=True)
class PostgresServer:
    """A running test cluster."""

    host: str
    port: int
    user: str
    password: str

    def url(self, database: str) -> str:
        """URL without the password (it comes from the environment, as in production)."""
        return f"postgresql+psycopg://{self.user}@{self.host}:{self.port}/{database}"

    def url_with_password(self, database: str) -> str:
        """URL with the password, for the test's own admin connections."""
        return (
            f"postgresql+psycopg://{self.user}:{self.password}@{self.host}:{self.port}/{database}"
        )


def find_bindir() -> Path | None:
    """Return the newest installed PostgreSQL server bin folder, if any."""
    candidates = sorted(
        Path("/usr/lib/postgresql").glob("*/bin/initdb"),
        key=lambda p: int(p.parts[-3]) if p.parts[-3].isdigit() else 0,
    )
    return candidates[-1].parent if candidates else None


def _free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return int(sock.getsockname()[1])


def start_server() -> Iterator[PostgresServer]:
    """Start a cluster, yield it, stop it and delete its folder."""
    bindir = find_bindir()
    if bindir is None:
        message = "PostgreSQL server binaries (initdb, pg_ctl) are not installed"
        if os.environ.get("PMT_LAB_REQUIRE_POSTGRES") == "1":
            pytest.fail(message + " but PMT_LAB_REQUIRE_POSTGRES=1")
        pytest.skip(message)
    base = Path(tempfile.mkdtemp(prefix="pmt-pg-"))
    base.chmod(0o755)
    data, sockdir, pwfile, log = base / "data", base / "sock", base / "pw", base / "server.log"
    sockdir.mkdir()
    pwfile.write_text(PASSWORD + "\n")
    prefix: list[str] = []
    if os.geteuid() == 0:
        entry = pwd.getpwnam("postgres")
        for path in (base, sockdir, pwfile):
            os.chown(path, entry.pw_uid, entry.pw_gid)
        prefix = ["runuser", "-u", "postgres", "--"]
    port = _free_port()

    def run(*args: str) -> None:
        subprocess.run([*prefix, *args], check=True, capture_output=True, cwd=base)

    run(
        str(bindir / "initdb"),
        "-D",
        str(data),
        "-U",
        USER,
        "--auth=scram-sha-256",
        f"--pwfile={pwfile}",
        "-E",
        "UTF8",
        "--no-locale",
    )
    run(
        str(bindir / "pg_ctl"),
        "-D",
        str(data),
        "-l",
        str(log),
        "-w",
        "-t",
        "60",
        "-o",
        f"-c listen_addresses=127.0.0.1 -p {port} -k {sockdir} -c max_connections=50",
        "start",
    )
    try:
        yield PostgresServer("127.0.0.1", port, USER, PASSWORD)
    finally:
        subprocess.run(
            [*prefix, str(bindir / "pg_ctl"), "-D", str(data), "-m", "fast", "-w", "stop"],
            capture_output=True,
            cwd=base,
        )
        shutil.rmtree(base, ignore_errors=True)


@pytest.fixture(autouse=True)
def isolated_station(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Iterator[Path]:
    """Point the platform config/data folders at a temporary home and drop PMT_LAB_* vars."""
    home = tmp_path / "home"
    (home / "config").mkdir(parents=True)
    (home / "data").mkdir()
    for name in list(os.environ):
        if name.startswith("PMT_LAB_") or name in {"PGPASSWORD", "PGPASSFILE"}:
            monkeypatch.delenv(name)
    monkeypatch.setenv("XDG_CONFIG_HOME", str(home / "config"))
    monkeypatch.setenv("XDG_DATA_HOME", str(home / "data"))
    monkeypatch.setenv("PMT_LAB_STATION__NAME", "test-station")
    monkeypatch.setenv("PMT_LAB_STATION__OPERATOR", "tester")
    yield home


@pytest.fixture(scope="session")
def postgres_server() -> Iterator[PostgresServer]:
    """A PostgreSQL cluster shared by the session's tests (each gets its own database)."""
    yield from start_server()


@pytest.fixture(params=["sqlite", "postgresql"])
def db_url(
    request: pytest.FixtureRequest, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> Iterator[str]:
    """An empty database on each engine; its password (PostgreSQL) is in the environment."""
    if request.param == "sqlite":
        yield f"sqlite:///{tmp_path / 'station.sqlite'}"
        return
    server: PostgresServer = request.getfixturevalue("postgres_server")
    name = "t_" + uuid.uuid4().hex[:12]
    admin = create_engine(
        server.url_with_password("postgres"), isolation_level="AUTOCOMMIT", poolclass=NullPool
    )
    with admin.connect() as conn:
        conn.exec_driver_sql(f"CREATE DATABASE {name}")
    monkeypatch.setenv("PMT_LAB_DATABASE__PASSWORD", server.password)
    try:
        yield server.url(name)
    finally:
        with admin.connect() as conn:
            conn.exec_driver_sql(f"DROP DATABASE IF EXISTS {name} WITH (FORCE)")
        admin.dispose()
