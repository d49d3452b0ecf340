"""The driver's side of the link: what :class:`~hwbridge.create_oi.driver.CreateOI` needs
from a port (:class:`SerialLike`, a subset of pyserial's ``SerialBase``), how it opens one
from a URL (``serial.serial_for_url``) and re-opens one for a reconnect.

pyserial is imported only when a URL is opened.
"""

from __future__ import annotations

import contextlib
import os
import select
import sys
import termios
import time
from collections.abc import Callable
from typing import Any, Protocol

from hwbridge.create_oi import protocol as oi
from hwbridge.errors import DeviceInitError, DeviceTimeout

__all__ = [
    "READ_TIMEOUT_S",
    "WRITE_TIMEOUT_S",
    "PortFactory",
    "SerialLike",
    "port_name",
    "posix_fd",
    "reopen_in_place",
    "url_opener",
    "write_all",
]

#: The reader wakes at least this often to check for ``close()``, seconds.
READ_TIMEOUT_S = 0.05
#: A write that blocks longer than this is a dead link, seconds.
WRITE_TIMEOUT_S = 0.5


class SerialLike(Protocol):
    """What the driver needs from a port (a subset of ``serial.SerialBase``).

    Optional attributes used when present: ``baudrate``, ``write_timeout``, ``rts``,
    ``dtr``, ``port`` (the name shown in errors).
    """

    timeout: float | None

    def read(self, size: int = 1) -> bytes: ...

    def write(self, data: bytes, /) -> int | None: ...

    @property
    def in_waiting(self) -> int: ...

    def reset_input_buffer(self) -> None: ...

    def close(self) -> None: ...


#: Opens (or re-opens) the robot's port; what
#: :meth:`~hwbridge.create_oi.driver.CreateOI.reconnect` calls.
PortFactory = Callable[[], SerialLike]


def port_name(port: Any) -> str:
    """The name a port is shown by in messages (``port.port``, ``port.name`` or its repr)."""
    name = getattr(port, "port", None) or getattr(port, "name", None)
    return str(name) if name else repr(port)


def posix_fd(port: Any) -> int | None:
    """The descriptor to use directly: only for an open, non-blocking terminal port whose
    class is exactly pyserial's posix ``Serial`` (its ``read``/``write`` are known; a
    subclass may not be); ``None`` for any other port."""
    posix = sys.modules.get("serial.serialposix")
    if posix is None or type(port) is not getattr(posix, "Serial", None):
        return None
    fd = getattr(port, "fd", None)
    if not isinstance(fd, int) or not getattr(port, "is_open", False):
        return None
    try:
        if os.get_blocking(fd) or not os.isatty(fd):
            return None
        termios.tcgetattr(fd)
    except (OSError, termios.error):
        return None
    return fd


def write_all(port: Any, data: bytes) -> None:
    """Write all of ``data`` to ``port``; a device that accepts no byte for the port's
    ``write_timeout`` (default :data:`WRITE_TIMEOUT_S`) seconds is a dead link.

    For pyserial's posix ``Serial`` (:func:`posix_fd`) the descriptor is written directly
    and the timeout runs only while the device refuses bytes. pyserial's own ``write``
    starts its clock when it is called and checks it after each ``os.write``, so a thread
    that the scheduler (or the GIL) holds back for longer than the timeout gets
    ``SerialTimeoutException`` for bytes that were all written: a false dead link on a
    loaded host. Other ports go through ``port.write``.

    Raises:
        DeviceTimeout: the device accepted no byte for the timeout.
        OSError: the descriptor failed (e.g. ``EIO``: the device went away).
    """
    fd = posix_fd(port)
    if fd is None:
        port.write(data)
        return
    timeout = getattr(port, "write_timeout", None)
    timeout_s = WRITE_TIMEOUT_S if timeout is None or timeout <= 0 else float(timeout)
    view = memoryview(data)
    deadline: float | None = None
    while view:
        try:
            n = os.write(fd, view)
        except (BlockingIOError, InterruptedError):
            n = 0
        if n:
            view = view[n:]
            deadline = None  # progress: the device is reading
            continue
        now = time.monotonic()
        if deadline is None:
            deadline = now + timeout_s
        elif now >= deadline:
            raise DeviceTimeout(
                f"{port_name(port)} accepted no byte for {timeout_s:g} s "
                f"({len(view)} of {len(data)} bytes unwritten)"
            )
        select.select([], [fd], [], max(deadline - now, 0.0))


def url_opener(url: str, model: str | oi.OIModel, baud: int | None) -> PortFactory:
    """A :data:`PortFactory` that opens ``url`` with ``serial.serial_for_url``.

    Raises:
        InvalidCommand: an unknown model (before anything is opened).
    """
    oi_model = oi.OIModel.parse(model)
    rate = baud or oi.model_spec(oi_model).default_baud

    def open_url() -> SerialLike:
        import serial  # pyserial; imported here so the module imports without it

        port: SerialLike = serial.serial_for_url(
            url, baudrate=rate, timeout=READ_TIMEOUT_S, write_timeout=WRITE_TIMEOUT_S
        )
        return port

    return open_url


def reopen_in_place(port: Any) -> SerialLike:
    """Close and re-open a pyserial port object (``port.close(); port.open()``)."""
    if not callable(getattr(port, "open", None)):
        raise DeviceInitError(
            f"cannot re-open {port_name(port)}: the port object has no open(); pass a URL, "
            "a port factory, or reopen=... to reconnect"
        )
    with contextlib.suppress(Exception):
        port.close()
    port.open()
    opened: SerialLike = port
    return opened
