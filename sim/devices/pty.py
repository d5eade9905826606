"""Pseudo-terminals for the serial emulators, behind stable symlinks that survive a hang-up.

The emulator holds the master side; the driver opens the slave by name with
``serial.serial_for_url`` - through a symlink (like a udev ``/dev/serial/by-id`` link), so a
simulated unplug can close the pseudo-terminal and a replug create a new one under the same
name, exactly as a USB serial adapter that drops out and comes back.
"""

from __future__ import annotations

import fcntl
import os
import struct
import termios
import threading
import tty
from pathlib import Path

__all__ = ["PtyPort"]


class PtyPort:
    """One pseudo-terminal; the driver side is reached at ``path`` (a symlink)."""

    def __init__(self, path: Path) -> None:
        self.path = Path(path)
        self.master_fd = -1
        self.slave_fd = -1
        self.tty_name = ""
        self.generation = 0
        self._open()

    @property
    def up(self) -> bool:
        """Whether the pseudo-terminal exists (not hung up)."""
        return self.master_fd >= 0

    def _open(self) -> None:
        master, slave = os.openpty()
        try:
            tty.setraw(slave)  # no echo, no line editing, before anyone opens it
            os.set_blocking(master, False)
            name = os.ttyname(slave)
            tmp = self.path.with_name(self.path.name + ".new")
            if tmp.is_symlink() or tmp.exists():
                tmp.unlink()
            os.symlink(name, tmp)
            os.replace(tmp, self.path)
        except BaseException:
            os.close(master)
            os.close(slave)
            raise
        self.master_fd, self.slave_fd, self.tty_name = master, slave, name
        self.generation += 1

    def hangup(self) -> None:
        """Unplug: close the pseudo-terminal and remove the symlink (opening it now fails)."""
        if self.path.is_symlink():
            self.path.unlink()
        for fd in (self.master_fd, self.slave_fd):
            if fd >= 0:
                os.close(fd)
        self.master_fd = self.slave_fd = -1

    def restore(self) -> None:
        """Replug: a new pseudo-terminal under the same symlink."""
        if not self.up:
            self._open()

    def unread(self) -> int:
        """Bytes waiting in the driver side's input queue (capped by the line discipline)."""
        if not self.up:
            return 0
        buf = fcntl.ioctl(self.slave_fd, termios.FIONREAD, b"\0\0\0\0")
        return int(struct.unpack("i", buf)[0])

    def close(self) -> None:
        """Hang up for good."""
        self.hangup()


class EmulatorLoop:
    """The thread of a serial device emulator: it calls ``_step`` until :meth:`close`.

    An exception in the thread ends it and is kept in ``error`` (tests and ``rig sim serve``
    report it); it is never raised inside the thread.
    """

    port: PtyPort

    def _init_loop(self, name: str) -> None:
        self._stop = threading.Event()
        self.error: BaseException | None = None
        self._thread = threading.Thread(target=self._main, name=name, daemon=True)

    def start(self) -> None:
        """Start the emulator thread."""
        self._thread.start()

    def close(self) -> None:
        """Stop the thread and hang up the pseudo-terminal."""
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(5.0)
        self.port.close()

    def _main(self) -> None:
        try:
            while not self._stop.is_set():
                self._step()
        except BaseException as err:  # reported to tests/serve, never raised in the thread
            self.error = err

    def _step(self) -> None:
        raise NotImplementedError
