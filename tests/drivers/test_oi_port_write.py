"""``port.write_all``: the driver's writes to a pyserial posix port.

pyserial's ``Serial.write`` with a ``write_timeout`` starts its clock when called and checks
it after every ``os.write``: a thread held back longer than the timeout (a loaded host, the
GIL) gets ``SerialTimeoutException`` for bytes that were all written. ``write_all`` counts
only the time the device refuses bytes.
"""

from __future__ import annotations

import os
import pty
import time
import tty
from collections.abc import Iterator

import pytest
import serial

from hwbridge.create_oi import port as port_mod
from hwbridge.create_oi.port import posix_fd, write_all
from hwbridge.errors import DeviceTimeout


@pytest.fixture
def pty_pair() -> Iterator[tuple[int, serial.Serial]]:
    master, slave = pty.openpty()
    tty.setraw(master)
    tty.setraw(slave)
    ser = serial.Serial(os.ttyname(slave), 115200, timeout=0.05, write_timeout=0.2)
    try:
        yield master, ser
    finally:
        ser.close()
        os.close(master)
        os.close(slave)


def _read_all(master: int, n: int) -> bytes:
    out = b""
    while len(out) < n:
        out += os.read(master, n - len(out))
    return out


def test_a_held_back_thread_is_not_a_dead_link(
    pty_pair: tuple[int, serial.Serial], monkeypatch: pytest.MonkeyPatch
) -> None:
    """The writing thread is held back 0.3 s (longer than the 0.2 s write timeout) before
    its bytes go out; the device takes them all. pyserial's write reports a timeout for
    that; write_all does not, and the bytes arrive."""
    master, ser = pty_pair
    assert posix_fd(ser) == ser.fd
    real_write = os.write

    def held_back(fd: int, data: bytes | memoryview) -> int:
        if fd == ser.fd:
            time.sleep(0.3)  # the scheduler holds the thread back
        return real_write(fd, data)

    monkeypatch.setattr(os, "write", held_back)
    with pytest.raises(serial.SerialTimeoutException):
        ser.write(b"\x91\x00\x64\x00\x64")  # pyserial: all written, yet "Write timeout"
    assert _read_all(master, 5) == b"\x91\x00\x64\x00\x64"
    write_all(ser, b"\x91\x00\x00\x00\x00")
    assert _read_all(master, 5) == b"\x91\x00\x00\x00\x00"


def test_a_device_that_stops_reading_times_out(pty_pair: tuple[int, serial.Serial]) -> None:
    """Nobody reads the robot side: once the terminal's buffers are full, write_all raises
    DeviceTimeout (a typed error, not a hang)."""
    _master, ser = pty_pair
    with pytest.raises(DeviceTimeout, match="accepted no byte"):
        for _ in range(64):  # far more than a pty buffers
            write_all(ser, bytes(16384))


def test_other_ports_go_through_their_write() -> None:
    class Fake:
        def __init__(self) -> None:
            self.out = b""

        def write(self, data: bytes) -> int:
            self.out += data
            return len(data)

    fake = Fake()
    assert port_mod.posix_fd(fake) is None
    write_all(fake, b"\x80\x83")
    assert fake.out == b"\x80\x83"
