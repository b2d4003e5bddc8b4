"""Serve a simulated device's side of a line protocol on a pty, a loopback socket, or
in-process.

A :class:`LineDevice` answers lines; :func:`serve_socket`, :func:`serve_pty` and
:class:`InProcessTransport` carry its bytes. The pty and the socket are real OS objects, so a
driver reaches the simulator through exactly the transport code it uses on hardware
(``SerialTransport("/dev/pts/N")`` or ``SerialTransport("socket://127.0.0.1:PORT")``).
:class:`InProcessTransport` skips the OS for dry runs in one process.
"""

from __future__ import annotations

import asyncio
import contextlib
import errno
import logging
import os
import tty
from abc import ABC, abstractmethod
from collections.abc import Callable

from pmt_lab.drivers.errors import TransportDisconnectedError, TransportTimeoutError
from pmt_lab.drivers.transport import MAX_MESSAGE, Transport

logger = logging.getLogger(__name__)


class Connection(ABC):
    """The device's end of one connection."""

    @abstractmethod
    async def read_line(self, terminator: bytes) -> bytes | None:
        """Return the next line including ``terminator``; ``None`` when the peer is gone."""

    @abstractmethod
    async def write(self, data: bytes) -> None:
        """Send ``data`` to the driver (silently dropped once closed)."""

    @abstractmethod
    def close(self) -> None:
        """Drop the connection (the driver sees a disconnect)."""

    @property
    @abstractmethod
    def closed(self) -> bool:
        """True once closed by either side."""


class LineDevice(ABC):
    """A simulated instrument speaking a line protocol.

    Subclasses set :attr:`terminator` and implement :meth:`handle`; :meth:`session` runs one
    connection. ``handle`` may write any number of lines, nothing (a timeout fault), or
    close the connection (a disconnect fault).
    """

    terminator: bytes = b"\r\n"

    async def session(self, conn: Connection) -> None:
        """Answer lines until the connection closes."""
        try:
            while not conn.closed:
                line = await conn.read_line(self.terminator)
                if line is None:
                    break
                await self.handle(line[: -len(self.terminator)], conn)
        finally:
            await self.end_session(conn)

    async def end_session(self, conn: Connection) -> None:  # noqa: B027 (optional hook)
        """Hook called when a connection ends (stop streams, …)."""

    @abstractmethod
    async def handle(self, line: bytes, conn: Connection) -> None:
        """Answer one received line (terminator removed)."""


class _StreamConnection(Connection):
    def __init__(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        self._reader = reader
        self._writer = writer
        self._closed = False

    @property
    def closed(self) -> bool:
        return self._closed

    async def read_line(self, terminator: bytes) -> bytes | None:
        try:
            return await self._reader.readuntil(terminator)
        except (asyncio.IncompleteReadError, asyncio.LimitOverrunError, ConnectionError):
            self._closed = True
            return None

    async def write(self, data: bytes) -> None:
        if self._closed:
            return
        try:
            self._writer.write(data)
            await self._writer.drain()
        except ConnectionError:
            self._closed = True

    def close(self) -> None:
        self._closed = True
        self._writer.close()


class SocketServer:
    """A device served on ``127.0.0.1``; one session per accepted connection."""

    def __init__(self, server: asyncio.Server, tasks: set[asyncio.Task[None]]) -> None:
        self._server = server
        self._tasks = tasks

    @property
    def port(self) -> int:
        """The TCP port actually bound."""
        port: int = self._server.sockets[0].getsockname()[1]
        return port

    @property
    def url(self) -> str:
        """The pyserial URL a driver opens: ``socket://127.0.0.1:PORT``."""
        return f"socket://127.0.0.1:{self.port}"

    async def close(self) -> None:
        """Stop listening and end every session."""
        self._server.close()
        for task in list(self._tasks):
            task.cancel()
        for task in list(self._tasks):
            with contextlib.suppress(asyncio.CancelledError):
                await task
        await self._server.wait_closed()


async def serve_socket(device: LineDevice, port: int = 0, host: str = "127.0.0.1") -> SocketServer:
    """Serve ``device`` on a loopback TCP port (0: any free port)."""
    if host not in ("127.0.0.1", "localhost", "::1"):
        raise ValueError(f"host = {host!r}: simulators only listen on loopback")
    tasks: set[asyncio.Task[None]] = set()

    async def on_client(reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        task = asyncio.current_task()
        assert task is not None
        tasks.add(task)
        conn = _StreamConnection(reader, writer)
        try:
            await device.session(conn)
        finally:
            tasks.discard(task)
            writer.close()

    server = await asyncio.start_server(on_client, host, port, limit=MAX_MESSAGE)
    return SocketServer(server, tasks)


class _PtyConnection(Connection):
    """The master side of a pty, read through the event loop."""

    def __init__(self, master: int, slave: int) -> None:
        self._master = master
        self._slave = slave
        self._buffer = bytearray()
        self._data = asyncio.Event()
        self._closed = False
        os.set_blocking(master, False)
        asyncio.get_running_loop().add_reader(master, self._on_readable)

    @property
    def closed(self) -> bool:
        return self._closed

    def _on_readable(self) -> None:
        try:
            chunk = os.read(self._master, 4096)
        except BlockingIOError:
            return
        except OSError:
            chunk = b""
        if not chunk:
            self.close()
        self._buffer += chunk
        self._data.set()

    async def read_line(self, terminator: bytes) -> bytes | None:
        while True:
            index = self._buffer.find(terminator)
            if index >= 0:
                end = index + len(terminator)
                line = bytes(self._buffer[:end])
                del self._buffer[:end]
                return line
            if self._closed:
                return None
            if len(self._buffer) > MAX_MESSAGE:
                self._buffer.clear()
            self._data.clear()
            await self._data.wait()

    async def write(self, data: bytes) -> None:
        view = memoryview(data)
        while view and not self._closed:
            try:
                written = os.write(self._master, view)
            except BlockingIOError:
                await asyncio.sleep(0.001)
                continue
            except OSError as exc:
                if exc.errno in (errno.EIO, errno.EBADF):
                    self.close()
                    return
                raise
            view = view[written:]

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        self._data.set()
        with contextlib.suppress(Exception):
            asyncio.get_running_loop().remove_reader(self._master)
        for fd in (self._master, self._slave):
            with contextlib.suppress(OSError):
                os.close(fd)


class PtyServer:
    """A device served on a pseudo-terminal; the driver opens :attr:`path` like a COM port."""

    def __init__(self, path: str, conn: _PtyConnection, task: asyncio.Task[None]) -> None:
        self.path = path
        self._conn = conn
        self._task = task

    @property
    def url(self) -> str:
        """The device path, e.g. ``/dev/pts/7``."""
        return self.path

    async def close(self) -> None:
        """End the session and close the pty."""
        self._task.cancel()
        with contextlib.suppress(asyncio.CancelledError):
            await self._task
        self._conn.close()


async def serve_pty(device: LineDevice) -> PtyServer:
    """Serve ``device`` on a new pty (raw mode: no echo, no CR/LF translation)."""
    master, slave = os.openpty()
    tty.setraw(slave)
    path = os.ttyname(slave)
    conn = _PtyConnection(master, slave)
    task = asyncio.create_task(device.session(conn), name=f"pty-{path}")
    return PtyServer(path, conn, task)


class _QueueConnection(Connection):
    def __init__(self, to_driver: Callable[[bytes], None]) -> None:
        self._to_driver = to_driver
        self._buffer = bytearray()
        self._data = asyncio.Event()
        self._closed = False

    @property
    def closed(self) -> bool:
        return self._closed

    def feed(self, data: bytes) -> None:
        self._buffer += data
        self._data.set()

    async def read_line(self, terminator: bytes) -> bytes | None:
        while True:
            index = self._buffer.find(terminator)
            if index >= 0:
                end = index + len(terminator)
                line = bytes(self._buffer[:end])
                del self._buffer[:end]
                return line
            if self._closed:
                return None
            self._data.clear()
            await self._data.wait()

    async def write(self, data: bytes) -> None:
        if not self._closed:
            self._to_driver(data)
        await asyncio.sleep(0)

    def close(self) -> None:
        self._closed = True
        self._data.set()


class InProcessTransport(Transport):
    """A driver-side :class:`~pmt_lab.drivers.transport.Transport` wired straight to a
    simulated device in the same event loop (no pty, no socket, no thread).

    Reads still honour their timeout on wall time, so a timeout fault costs the driver its
    full timeout, as on hardware; keep timeouts short in dry runs.
    """

    def __init__(self, device: LineDevice, name: str = "sim") -> None:
        super().__init__(name)
        self.device = device
        self._conn: _QueueConnection | None = None
        self._task: asyncio.Task[None] | None = None
        self._buffer = bytearray()
        self._data = asyncio.Event()

    @property
    def is_open(self) -> bool:
        """True while the simulated connection is up."""
        return self._conn is not None and not self._conn.closed

    def _to_driver(self, data: bytes) -> None:
        self._buffer += data
        self._data.set()

    async def open(self) -> None:
        """Start a session with the device (idempotent)."""
        if self.is_open:
            return
        self._buffer.clear()
        self._conn = _QueueConnection(self._to_driver)
        self._task = asyncio.create_task(self.device.session(self._conn), name=f"sim-{self.name}")

    async def close(self) -> None:
        """End the session."""
        if self._conn is not None:
            self._conn.close()
        if self._task is not None:
            self._task.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await self._task
        self._conn = None
        self._task = None

    def _require(self) -> _QueueConnection:
        if self._conn is None or self._conn.closed:
            raise TransportDisconnectedError("simulated device disconnected", self.name)
        return self._conn

    async def write(self, data: bytes) -> None:
        """Hand ``data`` to the device."""
        self._require().feed(data)
        await asyncio.sleep(0)

    async def read_until(self, terminator: bytes, timeout: float) -> bytes:
        """Wait (wall time) for a terminated message from the device."""
        loop = asyncio.get_running_loop()
        deadline = loop.time() + timeout
        while True:
            index = self._buffer.find(terminator)
            if index >= 0:
                end = index + len(terminator)
                out = bytes(self._buffer[:end])
                del self._buffer[:end]
                return out
            self._require()
            remaining = deadline - loop.time()
            if remaining <= 0:
                raise TransportTimeoutError(f"no reply within {timeout:g} s", self.name)
            self._data.clear()
            with contextlib.suppress(TimeoutError):
                await asyncio.wait_for(self._data.wait(), min(remaining, 0.05))

    async def discard_input(self) -> bytes:
        """Drop unread bytes."""
        dropped = bytes(self._buffer)
        self._buffer.clear()
        return dropped
