"""How the Create driver's reader thread reads the stream: one wake-up per frame.

A stream frame cannot be decoded before its last byte is in. The reader therefore asks
for the bytes the next frame still needs at least (the frame length less what is held of
a frame begun; a whole frame when none is), not for whatever has arrived: a frame that
comes in bursts (8 bytes at a time through a pty or a USB adapter, 10 bursts for a 79-byte
frame) then costs one wake-up, not one per burst, and is handed over as soon as its last
byte is in. The count is a lower bound on what completes a frame (a frame held in part
needs at least its rest; one not begun needs a whole frame), so the read is never later
than the frame.

How the wait is made, by port:

* **A posix ``serial.Serial``** (exactly that class, open, non-blocking, as pyserial opens
  it): the descriptor is read directly. The terminal's ``VMIN`` is set to the count
  (``VTIME`` stays 0), so the kernel's ``poll`` reports the port readable only once that
  many bytes are in (the tty line discipline counts them; no thread wakes per burst), or
  the port's timeout passes; then one non-blocking ``os.read`` takes everything there
  (also a partial frame after a timeout). ``VMIN`` is written only when the count changes
  (a frame held in part, a Distance/Angle reply between frames) and again after every
  timeout when it is not what the reader set (pyserial writes its own ``VMIN = 0``
  whenever a setting changes); the port's own value is put back by
  :meth:`FrameReader.close`. ``VMIN`` is at most 255, so longer
  frames take two reads.
* **Any other pyserial-like port** (``socket://``, ``loop://``, a subclass, a test
  double): ``port.read(max(port.in_waiting, count))``, which returns once the count is in
  (pyserial's loop still wakes per burst inside).

A wait timed by the wire (sleeping for the missing bytes' 10 bit-times each before
reading) was measured against this (``benchmarks/oi_stream.py``, path "wire-time wait"):
it cut the wake-ups to about four per frame (the first burst, the sleep, the bursts
within its margin, which must cover the reader's own wake-up delay) and used 1.4 times
the CPU of this reader, which wakes once. A blocking ``os.read`` with ``VMIN`` set (one
system call per wake-up, no ``poll``; path "floor blocking read", bare) is no cheaper for
frames over 64 bytes: Linux (5.11 on) returns it as soon as 64 bytes are in, as a 64-byte
piece, so a 79-byte frame takes two blocking reads and two ``VMIN`` writes, and measured
above the bare ``poll`` and reads of this reader (path "floor"), which cost about half a
percent of a core per frame stream by themselves.

Errors: the port's own exceptions pass through (``OSError`` from ``os.read``,
``serial.SerialException``); a failing ``termios`` call, an end of file after ``poll``
reported data (pyserial's message) and a port closed under the reader raise
:class:`~hwbridge.errors.DeviceIOError`. The driver reports either as a
:class:`~hwbridge.errors.DeviceIOError` naming the port.
"""

from __future__ import annotations

import contextlib
import errno
import os
import select
import termios
from typing import Any

from hwbridge.create_oi.port import READ_TIMEOUT_S, SerialLike
from hwbridge.create_oi.port import posix_fd as _posix_fd
from hwbridge.errors import DeviceIOError

__all__ = ["MAX_VMIN", "FrameReader"]

#: The largest count the terminal's ``VMIN`` holds (one byte in ``c_cc``).
MAX_VMIN = 255

#: The piece a Linux terminal read returns at most with ``VMIN > 0`` (its kernel buffer).
_TTY_READ_CHUNK = 64
#: Bytes asked for per ``os.read``: more than a piece, and small enough that Python
#: allocates the result from its small-object pool (the rest of a backlog is read on).
_READ_SIZE = 256
_RETRY = frozenset({errno.EAGAIN, errno.EWOULDBLOCK, errno.EINTR})
_POLL_FLAGS = select.POLLIN | select.POLLPRI | select.POLLERR | select.POLLHUP


class FrameReader:
    """Reads a stream of frames from a port, waking once the next frame can be complete.

    Args:
        port: the pyserial-like port (its ``timeout`` is the longest wait, seconds).
        direct: False to read through ``port.read`` even when the descriptor could be
            read directly (for comparison).

    Attributes:
        reads: reads made (each one wake-up of the calling thread at most).
        timeouts: direct reads that ran out the port's timeout before the count was in.
    """

    def __init__(self, port: SerialLike, *, direct: bool = True) -> None:
        self.port = port
        timeout = port.timeout
        self.timeout_s = READ_TIMEOUT_S if timeout is None else min(float(timeout), 1.0)
        self._timeout_ms = self.timeout_s * 1000.0
        self._fd = _posix_fd(port) if direct else None
        self._serial: Any = port  # a posix serial.Serial when _fd is set
        self._poll: Any = None
        self._vmin = -1  # what this reader last wrote (-1: unknown, write it)
        self._vmin_port = 0  # the port's own VMIN, put back by close()
        if self._fd is not None:
            self._vmin_port = int(termios.tcgetattr(self._fd)[6][termios.VMIN])
            self._poll = select.poll()
            self._poll.register(self._fd, _POLL_FLAGS)
        self.reads = 0
        self.timeouts = 0

    @property
    def direct(self) -> bool:
        """True when the descriptor is read directly (a posix ``serial.Serial``)."""
        return self._fd is not None

    def read(self, count: int = 1) -> bytes:
        """The bytes that have arrived, once ``count`` are in or the timeout passed.

        Args:
            count: bytes the caller needs at least before it can use any (a lower bound;
                1: anything).

        Returns:
            Everything received (direct reads: all that is there, possibly more than
            ``count``; fewer, or ``b""``, after the timeout).
        """
        self.reads += 1
        fd = self._fd
        if fd is None:
            port = self.port
            return port.read(max(port.in_waiting, int(count), 1))
        if count > MAX_VMIN:
            count = MAX_VMIN
        elif count < 1:
            count = 1
        if self._serial.fd != fd:  # (pyserial's posix Serial; None once closed)
            raise DeviceIOError("the port was closed while the driver was reading it")
        if count != self._vmin:
            self._set_vmin(fd, count)
        if not self._poll.poll(self._timeout_ms):
            self.timeouts += 1
            self._vmin = -1  # pyserial may have rewritten it meanwhile: check it again
            return self._take(fd, eof_ok=True)  # a partial frame, if any
        # the common cases inline, without a call per read (the same reads as _take):
        # a frame in one read, or in a 64-byte piece and its rest
        data = b""
        try:
            data = os.read(fd, _READ_SIZE)
            if len(data) == _TTY_READ_CHUNK:
                rest = os.read(fd, _READ_SIZE)
                if len(rest) < _TTY_READ_CHUNK:
                    return data + rest
                data += rest  # more pieces: _take reads on
        except OSError as err:
            if err.errno not in _RETRY:
                raise
            if data:
                return data  # a 64-byte piece and nothing after it
        if 0 < len(data) < _TTY_READ_CHUNK:
            return data
        return self._take(fd, eof_ok=False, first=data)

    def _set_vmin(self, fd: int, vmin: int) -> None:
        try:
            attrs = termios.tcgetattr(fd)
            if attrs[6][termios.VMIN] != vmin:  # the driver below sees every tcsetattr
                attrs[6][termios.VMIN] = int(vmin)
                termios.tcsetattr(fd, termios.TCSANOW, attrs)
        except termios.error as err:  # a hung-up or closed terminal
            raise DeviceIOError(f"setting the port's VMIN failed: {err}") from err
        self._vmin = vmin

    def _take(self, fd: int, *, eof_ok: bool, first: bytes | None = None) -> bytes:
        """Everything there is (``first``: what a read already took)."""
        data = self._read_some(fd) if first is None else first
        if 0 < len(data) < _TTY_READ_CHUNK:
            return data  # all there was, in one read
        if not data:
            if eof_ok:
                return data
            # what pyserial reports for a pty whose other side closed, or an unplugged
            # USB adapter
            raise DeviceIOError(
                "device reports readiness to read but returned no data "
                "(device disconnected or multiple access on port?)",
            )
        if len(data) >= _TTY_READ_CHUNK:
            # Linux (5.11 on) hands a non-canonical read with VMIN > 64 over in pieces of
            # 64 bytes: take the rest now (no wait; the bytes are there)
            parts = [data]
            while len(part := self._read_some(fd)) > 0:
                parts.append(part)
                if len(part) < _TTY_READ_CHUNK:
                    break
            data = b"".join(parts)
        return data

    @staticmethod
    def _read_some(fd: int) -> bytes:
        try:
            return os.read(fd, _READ_SIZE)
        except OSError as err:
            if err.errno in _RETRY:
                return b""
            raise

    def close(self) -> None:
        """Put the port's own ``VMIN`` back (when the port is still open on the same
        descriptor). Never raises."""
        fd = self._fd
        if fd is None or self._vmin == self._vmin_port:
            return
        if getattr(self.port, "fd", None) != fd:
            return
        with contextlib.suppress(OSError, DeviceIOError):
            self._set_vmin(fd, self._vmin_port)
