"""Transcript test doubles for the *transports* (never for the drivers themselves).

In the spirit of PyMeasure's ``expected_protocol``: a script lists the exact bytes a driver must
write and the exact bytes the device answers; the double fails as soon as the driver writes
anything else, and :meth:`ScriptedTransport.check` fails unless every exchange was used and
every reply byte was read.

* :class:`ScriptedTransport` is a pyserial-like object for the serial drivers (and, set as a
  ``ModbusSerialClient``'s port, for Modbus RTU through real pymodbus framing).
* :class:`ScriptedTcpPeer` is a real localhost TCP server (127.0.0.1, free port) that plays a
  script to one client, for Modbus TCP through a real ``ModbusTcpClient``.

A reply may be an exception instance: the next read raises it (a link that fails mid-exchange).
An exchange whose request is ``None`` delivers its reply unprompted, right after the previous
one (a device that streams).
"""

from __future__ import annotations

import socket
import threading
from collections import deque
from collections.abc import Sequence
from types import TracebackType

__all__ = ["Exchange", "ScriptMismatch", "ScriptedTcpPeer", "ScriptedTransport", "crc_modbus",
           "rtu"]

Exchange = tuple[bytes | None, bytes | BaseException | None]


def crc_modbus(data: bytes) -> bytes:
    """The Modbus RTU CRC-16 of ``data``, low byte first (written out, independent of pymodbus)."""
    crc = 0xFFFF
    for b in data:
        crc ^= b
        for _ in range(8):
            crc = (crc >> 1) ^ 0xA001 if crc & 1 else crc >> 1
    return bytes([crc & 0xFF, crc >> 8])


def rtu(hexstr: str) -> bytes:
    """An RTU frame from its hex body (``"01 03 00 00 00 0A"``), the CRC appended."""
    body = bytes.fromhex(hexstr)
    return body + crc_modbus(body)


class ScriptMismatch(AssertionError):
    """The driver did not follow the script."""


class ScriptedTransport:
    """A pyserial-like transport that plays ``(expected_write, reply)`` exchanges."""

    def __init__(self, exchanges: Sequence[Exchange], *, port: str = "script://") -> None:
        self._script: deque[Exchange] = deque(exchanges)
        self._rx = bytearray()
        self._raise: BaseException | None = None
        self._pending = bytearray()
        self.written = bytearray()
        self.exchanges_used = 0
        self.timeout: float | None = 0.0
        self.write_timeout: float | None = None
        self.inter_byte_timeout: float | None = None
        self.port = port
        self.is_open = True
        self.open_count = 0
        self.fail_open: BaseException | None = None
        self._deliver_unprompted()

    # ------------------------------------------------------------------ pyserial API

    @property
    def in_waiting(self) -> int:
        """Reply bytes queued and not yet read."""
        self._check_open()
        return len(self._rx)

    def write(self, data: bytes) -> int:
        """Match ``data`` against the script; queue the replies of completed exchanges."""
        self._check_open()
        data = bytes(data)
        self.written += data
        self._pending += data
        while self._pending:
            if not self._script or self._script[0][0] is None:
                raise ScriptMismatch(f"unexpected write {bytes(self._pending)!r} "
                                     f"(script {'exhausted' if not self._script else 'waits'})")
            expected = self._script[0][0]
            n = min(len(expected), len(self._pending))
            if bytes(self._pending[:n]) != expected[:n]:
                raise ScriptMismatch(f"wrote {bytes(self._pending)!r}, script expects "
                                     f"{expected!r}")
            if n < len(expected):
                break
            del self._pending[:n]
            _, reply = self._script.popleft()
            self.exchanges_used += 1
            self._queue(reply)
            self._deliver_unprompted()
        return len(data)

    def read(self, size: int = 1) -> bytes:
        """Up to ``size`` queued reply bytes (fewer, possibly none, means a timeout)."""
        self._check_open()
        if not self._rx and self._raise is not None:
            err, self._raise = self._raise, None
            raise err
        out = bytes(self._rx[:size])
        del self._rx[:size]
        return out

    def read_until(self, expected: bytes = b"\n", size: int | None = None) -> bytes:
        """Queued bytes through ``expected`` (all of them, on a timeout)."""
        self._check_open()
        if not self._rx and self._raise is not None:
            err, self._raise = self._raise, None
            raise err
        i = self._rx.find(expected)
        n = len(self._rx) if i < 0 else i + len(expected)
        if size is not None:
            n = min(n, size)
        out = bytes(self._rx[:n])
        del self._rx[:n]
        return out

    def reset_input_buffer(self) -> None:
        """Discard queued reply bytes (as a real port would)."""
        self._check_open()
        self._rx.clear()

    def flush(self) -> None:
        """Nothing to flush."""

    def close(self) -> None:
        """Mark closed."""
        self.is_open = False

    def open(self) -> None:
        """Mark open again (or raise ``fail_open`` once, if set)."""
        if self.fail_open is not None:
            err, self.fail_open = self.fail_open, None
            raise err
        self.is_open = True
        self.open_count += 1

    def fileno(self) -> int:  # pragma: no cover - pymodbus never asks in the sync client
        """No file descriptor behind a script."""
        raise OSError("a scripted transport has no file descriptor")

    # ------------------------------------------------------------------ checking

    def add(self, *exchanges: Exchange) -> None:
        """Append exchanges to the script."""
        self._script.extend(exchanges)
        if len(self._script) == len(exchanges):
            self._deliver_unprompted()

    @property
    def remaining(self) -> int:
        """Exchanges not used yet."""
        return len(self._script)

    def check(self) -> None:
        """Fail unless every exchange was used and every reply byte read."""
        problems = []
        if self._script:
            problems.append(f"{len(self._script)} exchange(s) never used, next expects "
                            f"{self._script[0][0]!r}")
        if self._pending:
            problems.append(f"incomplete write {bytes(self._pending)!r}")
        if self._rx:
            problems.append(f"{len(self._rx)} reply byte(s) never read: {bytes(self._rx[:40])!r}")
        if problems:
            raise ScriptMismatch("; ".join(problems))

    def __enter__(self) -> ScriptedTransport:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        if exc_type is None:
            self.check()

    # ------------------------------------------------------------------ internals

    def _check_open(self) -> None:
        if not self.is_open:
            raise OSError(f"{self.port}: port is closed")

    def _queue(self, reply: bytes | BaseException | None) -> None:
        if reply is None:
            return
        if isinstance(reply, BaseException):
            self._raise = reply
        else:
            self._rx += reply

    def _deliver_unprompted(self) -> None:
        while self._script and self._script[0][0] is None:
            _, reply = self._script.popleft()
            self.exchanges_used += 1
            self._queue(reply)


class ScriptedTcpPeer:
    """A one-connection TCP server on 127.0.0.1 that plays a script to its client.

    For each ``(request, reply)`` it reads exactly ``len(request)`` bytes, compares them, and
    sends ``reply`` (``None``: send nothing; an exception instance: close the connection).
    Use as a context manager; :meth:`check` raises the first mismatch.
    """

    def __init__(self, exchanges: Sequence[Exchange], *, timeout_s: float = 2.0) -> None:
        self._script = list(exchanges)
        self._timeout = timeout_s
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        self._sock.bind(("127.0.0.1", 0))
        self._sock.listen(1)
        self._sock.settimeout(timeout_s)
        self.port: int = self._sock.getsockname()[1]
        self.received = bytearray()
        self.used = 0
        self.error: str | None = None
        self._thread = threading.Thread(target=self._serve, name="scripted-tcp-peer",
                                        daemon=True)
        self._thread.start()

    def _serve(self) -> None:
        try:
            conn, _ = self._sock.accept()
        except OSError as err:
            self.error = f"no client connected: {err}"
            return
        with conn:
            conn.settimeout(self._timeout)
            for request, reply in self._script:
                if request is not None:
                    got = b""
                    try:
                        while len(got) < len(request):
                            chunk = conn.recv(len(request) - len(got))
                            if not chunk:
                                break
                            got += chunk
                    except OSError as err:
                        self.error = f"waiting for {request!r}: {err} (got {got!r})"
                        return
                    self.received += got
                    if got != request:
                        self.error = f"received {got!r}, script expects {request!r}"
                        return
                self.used += 1
                if isinstance(reply, BaseException):
                    return
                if reply:
                    conn.sendall(reply)
            # the script is done: anything more from the client is a mismatch
            conn.settimeout(0.05)
            try:
                extra = conn.recv(4096)
            except OSError:
                extra = b""
            if extra:
                self.error = f"unexpected bytes after the script: {extra!r}"

    def check(self) -> None:
        """Fail unless the whole script was played without a mismatch."""
        self._thread.join(self._timeout + 1.0)
        if self.error:
            raise ScriptMismatch(self.error)
        if self.used != len(self._script):
            raise ScriptMismatch(f"only {self.used} of {len(self._script)} exchanges used")

    def close(self) -> None:
        """Stop listening and wait for the server thread."""
        self._sock.close()
        self._thread.join(self._timeout + 1.0)

    def __enter__(self) -> ScriptedTcpPeer:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        try:
            if exc_type is None:
                self.check()
        finally:
            self.close()
