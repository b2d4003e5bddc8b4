"""Byte transports and line framing: the only code that touches pyserial or pyvisa.

A driver talks to a :class:`LineChannel` (text messages, one in flight at a time) over a
:class:`Transport` (bytes). Real ports, ptys and ``socket://127.0.0.1:PORT`` all go through
:class:`SerialTransport` (pyserial's ``serial_for_url``), USBTMC instruments through
:class:`VisaTransport` (pyvisa with the pure-Python ``@py`` backend). Each transport runs its
blocking calls on its own single worker thread, so calls to one port never overlap and the
event loop never blocks; every read has a timeout on wall time. Framing (CR LF for MT-SICS,
newline for SCPI, CR for the caliper) lives in :class:`Framing` and nowhere else.

A lost device is detected (pyserial/pyvisa errors, a closed socket, EOF on a pty), reported
as :class:`~pmt_lab.drivers.errors.TransportDisconnectedError`, and recovered by
:meth:`Transport.reconnect`. This module never imports a simulator.
"""

from __future__ import annotations

import asyncio
import logging
import time
from abc import ABC, abstractmethod
from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from types import TracebackType
from typing import Any, Literal, Self, TypeVar

import serial

from pmt_lab.drivers.errors import (
    GARBLED,
    TransportDisconnectedError,
    TransportError,
    TransportTimeoutError,
)

logger = logging.getLogger(__name__)

try:  # a pty whose other end is gone fails in tcdrain with termios.error, not OSError
    import termios

    PORT_ERRORS: tuple[type[BaseException], ...] = (serial.SerialException, OSError, termios.error)
except ImportError:  # Windows
    PORT_ERRORS = (serial.SerialException, OSError)
"""What a lost serial port (or pty) raises from pyserial."""


T = TypeVar("T")

MAX_MESSAGE = 64 * 1024
"""Bytes a transport buffers while waiting for a terminator before it calls the input
garbage (a device that streams noise must not grow memory without bound)."""


class Transport(ABC):
    """A byte channel to one device.

    Parameters
    ----------
    name
        Label used in log lines and error messages (e.g. ``balance``).
    """

    def __init__(self, name: str) -> None:
        self.name = name

    @property
    @abstractmethod
    def is_open(self) -> bool:
        """True while the channel is usable."""

    @abstractmethod
    async def open(self) -> None:
        """Open the channel (idempotent)."""

    @abstractmethod
    async def close(self) -> None:
        """Close the channel (idempotent, never raises for an already lost device)."""

    @abstractmethod
    async def write(self, data: bytes) -> None:
        """Send ``data`` completely."""

    @abstractmethod
    async def read_until(self, terminator: bytes, timeout: float) -> bytes:
        """Return bytes up to and including ``terminator``.

        Raises
        ------
        TransportTimeoutError
            No terminator within ``timeout`` s (the partial input stays buffered).
        TransportDisconnectedError
            The device went away.
        """

    @abstractmethod
    async def discard_input(self) -> bytes:
        """Drop and return everything received but not yet read (e.g. a late reply)."""

    async def reconnect(self) -> None:
        """Close and reopen the channel after a loss."""
        await self.close()
        await self.open()

    async def __aenter__(self) -> Self:
        await self.open()
        return self

    async def __aexit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        await self.close()


class WorkerTransport(Transport):
    """Base of transports whose blocking calls all run on one dedicated thread (so calls to
    one port never overlap and never block the event loop).

    Subclasses supply the blocking hooks: open, close, write, read one chunk of what has
    arrived (waiting at most the time left), and drain what is pending; the framing loop,
    the deadline, logging and the worker thread live here, once.
    """

    target: str
    """What is connected to (URL or VISA resource), for logs and errors."""

    def __init__(self, name: str) -> None:
        super().__init__(name)
        self._executor: ThreadPoolExecutor | None = None
        self._buffer = bytearray()

    @abstractmethod
    def _open_blocking(self) -> None:
        """Open the device; raise TransportDisconnectedError when it cannot be opened."""

    @abstractmethod
    def _close_blocking(self) -> None:
        """Close the device, swallowing errors of a device that is already gone."""

    @abstractmethod
    def _write_blocking(self, data: bytes) -> None:
        """Write ``data`` and wait until it has left the host."""

    @abstractmethod
    def _read_chunk_blocking(self, remaining: float, terminator: bytes) -> bytes:
        """Bytes that arrive within ``remaining`` s (possibly none)."""

    def _pending_blocking(self) -> bytes:
        """Bytes that have arrived but not been read (none for message-based devices)."""
        return b""

    def _ensure_executor(self) -> ThreadPoolExecutor:
        if self._executor is None:
            self._executor = ThreadPoolExecutor(max_workers=1, thread_name_prefix=f"io-{self.name}")
        return self._executor

    async def _run(self, fn: Callable[..., T], *args: Any) -> T:
        loop = asyncio.get_running_loop()
        return await loop.run_in_executor(self._ensure_executor(), fn, *args)

    def _shutdown_executor(self) -> None:
        if self._executor is not None:
            self._executor.shutdown(wait=False)
            self._executor = None

    def _take(self, terminator: bytes) -> bytes | None:
        index = self._buffer.find(terminator)
        if index < 0:
            if len(self._buffer) > MAX_MESSAGE:
                self._buffer.clear()
                raise TransportError(
                    f"more than {MAX_MESSAGE} bytes without a {terminator!r} terminator",
                    GARBLED,
                    self.name,
                )
            return None
        end = index + len(terminator)
        out = bytes(self._buffer[:end])
        del self._buffer[:end]
        return out

    async def open(self) -> None:
        """Open on the worker thread (idempotent)."""
        if self.is_open:
            return
        await self._run(self._open_blocking)
        self._buffer.clear()
        logger.info("[%s] opened %s", self.name, self.target)

    async def close(self) -> None:
        """Close and stop the worker thread."""
        if self._executor is not None:
            await self._run(self._close_blocking)
        self._shutdown_executor()

    async def write(self, data: bytes) -> None:
        """Write ``data`` and wait until it has left the host."""
        logger.debug("[%s] > %r", self.name, data)
        await self._run(self._write_blocking, data)

    def _read_until_blocking(self, terminator: bytes, timeout: float) -> bytes:
        deadline = time.monotonic() + timeout
        while True:
            found = self._take(terminator)
            if found is not None:
                return found
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                raise TransportTimeoutError(
                    f"no reply within {timeout:g} s from {self.target}", self.name
                )
            self._buffer += self._read_chunk_blocking(remaining, terminator)

    async def read_until(self, terminator: bytes, timeout: float) -> bytes:
        """Read up to and including ``terminator``, waiting at most ``timeout`` s."""
        data = await self._run(self._read_until_blocking, terminator, timeout)
        logger.debug("[%s] < %r", self.name, data)
        return data

    def _discard_blocking(self) -> bytes:
        dropped = bytes(self._buffer)
        self._buffer.clear()
        return dropped + self._pending_blocking()

    async def discard_input(self) -> bytes:
        """Drop buffered and pending input (on the worker thread, like every other access to
        the buffer)."""
        dropped = await self._run(self._discard_blocking)
        if dropped:
            logger.info("[%s] discarded %d stale bytes: %r", self.name, len(dropped), dropped[:80])
        return dropped


Parity = Literal["N", "E", "O", "M", "S"]


class SerialTransport(WorkerTransport):
    """A serial port, pty or ``socket://HOST:PORT`` through pyserial's ``serial_for_url``.

    Parameters
    ----------
    url
        ``/dev/ttyUSB0``, ``/dev/pts/7``, ``socket://127.0.0.1:5000``, ``loop://`` …
    name
        Label for logs and errors.
    baudrate, bytesize, parity, stopbits
        Line settings (ignored by sockets); MT-SICS balances default to 9600 8N1.
    rtscts, xonxoff
        Hardware / software handshake.
    write_timeout
        Seconds a write may block before the device counts as lost.
    """

    def __init__(
        self,
        url: str,
        name: str = "serial",
        *,
        baudrate: int = 9600,
        bytesize: int = 8,
        parity: Parity = "N",
        stopbits: float = 1,
        rtscts: bool = False,
        xonxoff: bool = False,
        write_timeout: float = 2.0,
    ) -> None:
        super().__init__(name)
        self.url = url
        self.target = url
        self._settings = {
            "baudrate": baudrate,
            "bytesize": bytesize,
            "parity": parity,
            "stopbits": stopbits,
            "rtscts": rtscts,
            "xonxoff": xonxoff,
            "write_timeout": write_timeout,
        }
        self._port: Any = None

    @property
    def is_open(self) -> bool:
        """True while the port is open and not known to be lost."""
        return self._port is not None

    def _open_blocking(self) -> None:
        try:
            port = serial.serial_for_url(self.url, do_not_open=True, timeout=0, **self._settings)
            port.open()
        except (serial.SerialException, OSError, ValueError) as exc:
            raise TransportDisconnectedError(f"cannot open {self.url}: {exc}", self.name) from None
        self._port = port

    def _close_blocking(self) -> None:
        port, self._port = self._port, None
        if port is not None:
            try:
                port.close()
            except Exception:  # a lost device may fail to close; it is closed either way
                logger.debug("[%s] error while closing %s", self.name, self.url, exc_info=True)

    def _lost(self, exc: BaseException) -> TransportDisconnectedError:
        logger.warning("[%s] lost %s: %s", self.name, self.url, exc)
        self._close_blocking()
        return TransportDisconnectedError(f"lost {self.url}: {exc}", self.name)

    def _require_port(self) -> Any:
        if self._port is None:
            raise TransportDisconnectedError(f"{self.url} is not open", self.name)
        return self._port

    def _write_blocking(self, data: bytes) -> None:
        port = self._require_port()
        try:
            port.write(data)
            port.flush()
        except PORT_ERRORS as exc:  # a write timeout, too, means the device is gone
            raise self._lost(exc) from None

    def _read_chunk_blocking(self, remaining: float, terminator: bytes) -> bytes:
        port = self._require_port()
        try:
            port.timeout = remaining
            chunk: bytes = port.read(max(1, port.in_waiting))
        except PORT_ERRORS as exc:
            raise self._lost(exc) from None
        return chunk

    def _pending_blocking(self) -> bytes:
        port = self._port
        if port is None:
            return b""
        try:
            port.timeout = 0
            waiting = port.in_waiting
            return bytes(port.read(waiting)) if waiting else b""
        except PORT_ERRORS as exc:
            raise self._lost(exc) from None


class VisaTransport(WorkerTransport):
    """A VISA resource (USBTMC ``USB0::0x1313::0x80C8::SERIAL::INSTR``, or
    ``TCPIP::HOST::PORT::SOCKET``) through pyvisa, by default with pyvisa-py (``@py``).

    USBTMC delimits messages itself; :meth:`read_until` reads whole messages with
    ``read_raw`` until the terminator is among them.

    Parameters
    ----------
    resource
        VISA resource string.
    name
        Label for logs and errors.
    backend
        pyvisa backend; ``@py`` needs no vendor VISA library.
    """

    def __init__(self, resource: str, name: str = "visa", *, backend: str = "@py") -> None:
        super().__init__(name)
        self.resource = resource
        self.target = resource
        self.backend = backend
        self._manager: Any = None
        self._inst: Any = None

    @property
    def is_open(self) -> bool:
        """True while the resource is open."""
        return self._inst is not None

    def _open_blocking(self) -> None:
        import pyvisa

        try:
            self._manager = pyvisa.ResourceManager(self.backend)
            inst = self._manager.open_resource(self.resource)
            if self.resource.upper().endswith("::SOCKET"):
                # Raw sockets have no end-of-message: stop each read at the newline.
                inst.read_termination = "\n"
            self._inst = inst
        except (pyvisa.Error, OSError, ValueError) as exc:
            raise TransportDisconnectedError(
                f"cannot open {self.resource}: {exc}", self.name
            ) from None

    def _close_blocking(self) -> None:
        inst, self._inst = self._inst, None
        manager, self._manager = self._manager, None
        for thing in (inst, manager):
            if thing is not None:
                try:
                    thing.close()
                except Exception:
                    logger.debug("[%s] error while closing", self.name, exc_info=True)

    def _error(self, exc: Exception) -> TransportError:
        import pyvisa

        if isinstance(exc, pyvisa.errors.VisaIOError) and exc.error_code == (
            pyvisa.constants.StatusCode.error_timeout
        ):
            return TransportTimeoutError(f"no reply from {self.resource}", self.name)
        logger.warning("[%s] lost %s: %s", self.name, self.resource, exc)
        self._close_blocking()
        return TransportDisconnectedError(f"lost {self.resource}: {exc}", self.name)

    def _require(self) -> Any:
        if self._inst is None:
            raise TransportDisconnectedError(f"{self.resource} is not open", self.name)
        return self._inst

    def _write_blocking(self, data: bytes) -> None:
        inst = self._require()
        try:
            inst.write_raw(data)
        except Exception as exc:
            raise self._error(exc) from None

    def _read_chunk_blocking(self, remaining: float, terminator: bytes) -> bytes:
        """One whole message (USBTMC delimits them; a raw socket stops at the newline,
        which pyvisa strips, so it is put back)."""
        inst = self._require()
        try:
            inst.timeout = max(1, int(remaining * 1000))
            chunk: bytes = inst.read_raw()
        except Exception as exc:
            raise self._error(exc) from None
        if inst.read_termination and not chunk.endswith(terminator):
            chunk += terminator
        return chunk


class ScriptMismatch(AssertionError):
    """A driver sent bytes a :class:`ScriptedTransport` did not expect."""


Step = tuple[bytes, "bytes | TransportError"]


class ScriptedTransport(Transport):
    """A transport that plays a transcript: each write must match the next ``sent`` bytes
    exactly, and only then does the scripted reply become readable.

    A reply may be an exception (e.g. :class:`TransportDisconnectedError`) raised at the next
    read. Reading with no reply pending times out at once — nothing else will ever come — so
    tests never wait. :meth:`assert_consumed` fails if a step is left or a reply is unread.

    Parameters
    ----------
    script
        ``(sent, reply)`` pairs in order; terminators included, since framing is part of
        what is tested.
    """

    def __init__(self, script: Sequence[Step], name: str = "scripted") -> None:
        super().__init__(name)
        self._script = list(script)
        self._written = bytearray()
        self._readable = bytearray()
        self._pending_error: TransportError | None = None
        self._open = False
        self.timeouts = 0
        """Number of reads that found nothing to read (each a simulated timeout)."""

    @property
    def is_open(self) -> bool:
        """True between :meth:`open` and :meth:`close`."""
        return self._open

    async def open(self) -> None:
        """Mark the transport open."""
        self._open = True

    async def close(self) -> None:
        """Mark the transport closed."""
        self._open = False

    async def write(self, data: bytes) -> None:
        """Match ``data`` against the script and release the replies of completed steps."""
        if not self._open:
            raise TransportDisconnectedError("not open", self.name)
        self._written += data
        while self._script:
            sent, reply = self._script[0]
            if len(self._written) < len(sent):
                if not sent.startswith(bytes(self._written)):
                    raise ScriptMismatch(f"sent {bytes(self._written)!r}, expected {sent!r}")
                return
            if not bytes(self._written).startswith(sent):
                raise ScriptMismatch(f"sent {bytes(self._written)!r}, expected {sent!r}")
            del self._written[: len(sent)]
            self._script.pop(0)
            if isinstance(reply, TransportError):
                self._pending_error = reply
            else:
                self._readable += reply
        if self._written:
            raise ScriptMismatch(f"sent {bytes(self._written)!r} after the script ended")

    async def read_until(self, terminator: bytes, timeout: float) -> bytes:
        """Return the next scripted reply line, or time out at once."""
        await asyncio.sleep(0)
        if self._pending_error is not None and terminator not in self._readable:
            error, self._pending_error = self._pending_error, None
            raise error
        index = self._readable.find(terminator)
        if index < 0:
            self.timeouts += 1
            raise TransportTimeoutError(f"no reply within {timeout:g} s (scripted)", self.name)
        end = index + len(terminator)
        out = bytes(self._readable[:end])
        del self._readable[:end]
        return out

    async def discard_input(self) -> bytes:
        """Drop unread reply bytes."""
        dropped = bytes(self._readable)
        self._readable.clear()
        return dropped

    def assert_consumed(self) -> None:
        """Fail unless every step was sent and every reply byte read."""
        if self._script:
            raise ScriptMismatch(f"{len(self._script)} steps never sent, next {self._script[0]!r}")
        if self._readable:
            raise ScriptMismatch(f"reply bytes never read: {bytes(self._readable)!r}")
        if self._written:
            raise ScriptMismatch(f"partial message sent: {bytes(self._written)!r}")


@dataclass(frozen=True)
class Framing:
    """How one protocol delimits its text messages.

    Attributes
    ----------
    terminator
        Bytes after every command and every reply.
    encoding
        Text encoding of the messages (undecodable bytes are a garbled reply).
    """

    terminator: bytes
    encoding: str = "ascii"

    def encode(self, message: str) -> bytes:
        """Return the wire bytes of ``message`` with the terminator."""
        return message.encode(self.encoding) + self.terminator

    def decode(self, raw: bytes, device: str = "device") -> str:
        """Return the text of one received message without its terminator.

        Raises
        ------
        TransportError
            The bytes are not valid in the encoding (code ``GARBLED``).
        """
        body = raw[: -len(self.terminator)] if raw.endswith(self.terminator) else raw
        try:
            return body.decode(self.encoding)
        except UnicodeDecodeError:
            raise TransportError(f"undecodable reply {raw[:80]!r}", GARBLED, device) from None


CRLF = Framing(b"\r\n")
"""MT-SICS (and Sartorius SBI): CR LF after every command and reply."""

NEWLINE = Framing(b"\n")
"""SCPI instruments: a newline ends every message."""

CR = Framing(b"\r")
"""Mitutoyo USB-ITN virtual COM: a carriage return ends the request and the reply."""


class LineChannel:
    """Text messages over a transport, one exchange in flight at a time.

    Parameters
    ----------
    transport
        The byte channel.
    framing
        Terminator and encoding of the protocol.
    timeout
        Default read timeout in s.
    """

    def __init__(self, transport: Transport, framing: Framing, timeout: float = 2.0) -> None:
        self.transport = transport
        self.framing = framing
        self.timeout = timeout
        self.lock = asyncio.Lock()
        """Held for a whole exchange; a driver holds it across multi-line replies."""
        self._stale = False

    def mark_stale(self) -> None:
        """Drop pending input before the next command (after a timeout or garbled reply)."""
        self._stale = True

    async def send(self, message: str) -> None:
        """Send one message (caller holds :attr:`lock` for a following read)."""
        if self._stale:
            # A reply that arrived after its timeout must not be taken as the next one's.
            await self.transport.discard_input()
            self._stale = False
        await self.transport.write(self.framing.encode(message))

    async def receive(self, timeout: float | None = None) -> str:
        """Read one message, waiting at most ``timeout`` s (default :attr:`timeout`)."""
        try:
            wait = self.timeout if timeout is None else timeout
            raw = await self.transport.read_until(self.framing.terminator, wait)
        except TransportTimeoutError:
            self._stale = True
            raise
        return self.framing.decode(raw, self.transport.name)

    async def query(self, message: str, timeout: float | None = None) -> str:
        """Send ``message`` and return the one-line reply."""
        async with self.lock:
            await self.send(message)
            return await self.receive(timeout)

    async def write(self, message: str) -> None:
        """Send ``message`` when no reply is expected."""
        async with self.lock:
            await self.send(message)
