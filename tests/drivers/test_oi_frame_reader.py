"""FrameReader: the Create driver's stream reads (one wake-up per frame).

On a real pty opened with pyserial (the direct path: ``VMIN`` = the bytes asked for,
``poll``, ``os.read``) and on other pyserial-like ports (``port.read``). No timing is
asserted: the delayed writes only make a frame arrive in bursts, with a read timeout
far longer than the delay.
"""

from __future__ import annotations

import contextlib
import dataclasses
import os
import pty
import random
import termios
import threading
import time
import tty
from collections.abc import Iterator

import pytest
import serial  # a core dependency: not a skip

from hwbridge.create_oi import protocol as oi
from hwbridge.create_oi.driver import DEFAULT_STREAM_PACKETS, CreateOI, CreateSample
from hwbridge.create_oi.faults import FaultPlan
from hwbridge.create_oi.frame_reader import FrameReader
from hwbridge.create_oi.links import serve_create
from hwbridge.errors import DeviceIOError
from hwbridge.types import Pose2D, Twist


@pytest.fixture
def pty_port() -> Iterator[tuple[int, object]]:
    master, slave = pty.openpty()
    tty.setraw(master)
    tty.setraw(slave)
    port = serial.Serial(os.ttyname(slave), 115200, timeout=2.0)
    try:
        yield master, port
    finally:
        port.close()
        os.close(slave)
        with contextlib.suppress(OSError):
            os.close(master)  # a test may have closed it


def _vmin(port: object) -> int:
    return int(termios.tcgetattr(port.fd)[6][termios.VMIN])  # type: ignore[attr-defined]


def test_a_posix_serial_is_read_directly_and_other_ports_through_read(
    pty_port: tuple[int, object],
) -> None:
    _, port = pty_port
    assert FrameReader(port).direct  # type: ignore[arg-type]
    assert not FrameReader(port, direct=False).direct  # type: ignore[arg-type]

    class Sub(serial.Serial):  # type: ignore[misc, name-defined]
        pass  # a subclass may override read(): not bypassed

    sub = Sub()
    assert not FrameReader(sub).direct


def test_a_frame_in_bursts_comes_back_in_one_read(pty_port: tuple[int, object]) -> None:
    master, port = pty_port
    frame = bytes(range(79))
    reader = FrameReader(port)  # type: ignore[arg-type]

    def bursts() -> None:
        for i in range(0, len(frame), 8):
            time.sleep(0.002)
            os.write(master, frame[i : i + 8])

    writer = threading.Thread(target=bursts)
    writer.start()
    try:
        data = reader.read(len(frame))
    finally:
        writer.join()
    assert data == frame  # not the first burst: the count was waited for
    assert reader.reads == 1


def test_more_than_vmin_and_the_64_byte_pieces_are_all_taken(
    pty_port: tuple[int, object],
) -> None:
    master, port = pty_port
    reader = FrameReader(port)  # type: ignore[arg-type]
    for size in (64, 135, 300):
        block = bytes((i * 7 + size) & 0xFF for i in range(size))
        os.write(master, block)
        got = b""
        while len(got) < size:  # over 255 (VMIN's limit) takes two reads
            part = reader.read(size - len(got))
            assert part
            got += part
        assert got == block
        assert reader.reads <= 2  # the bytes are there: one read, two if poll woke early
        reader.reads = 0


@pytest.mark.parametrize("size", [1, 8, 63, 64, 65, 79, 127, 128, 129, 135, 192, 255, 300])
def test_every_byte_there_comes_back_around_the_64_byte_pieces(
    pty_port: tuple[int, object], size: int
) -> None:
    """The bytes are in before the read: one read returns them all, whatever the count
    (a lower bound), including exactly 64 bytes there (a piece and nothing after it)."""
    master, port = pty_port
    reader = FrameReader(port)  # type: ignore[arg-type]
    block = bytes((i * 13 + size) & 0xFF for i in range(size))
    for count in sorted({1, min(size, 64), size}):
        os.write(master, block)
        got = reader.read(count)
        while len(got) < size:  # over 255 bytes: VMIN (at most 255) may wake first
            got += reader.read(size - len(got))
        assert got == block
        assert _vmin(port) == min(count, 255)
    assert reader.timeouts == 0


def test_a_frame_split_at_every_offset_comes_back_in_its_two_reads(
    pty_port: tuple[int, object],
) -> None:
    """A frame held in part: the reader asks for the rest (VMIN = the bytes missing) and
    the decoder joins the two reads into the one frame, at every split."""
    master, port = pty_port
    model = oi.OIModel.CREATE_2
    ids = tuple(DEFAULT_STREAM_PACKETS[model])
    raw = {p: 0 for p in ids}
    raw.update({7: 3, 22: 15000, 23: -321, 35: 2, 43: -12345, 44: 32767})
    frame = oi.encode_stream_frame(model, ids, raw)
    length = len(frame)
    reader = FrameReader(port)  # type: ignore[arg-type]
    decoder = oi.StreamDecoder(model, ids)
    (want,) = oi.StreamDecoder(model, ids).feed_raw(frame)
    for k in range(1, length):
        os.write(master, frame[:k])
        first = reader.read(k)
        assert first == frame[:k] and _vmin(port) == k
        assert decoder.feed_raw(first) == [] and decoder.buffered == k
        os.write(master, frame[k:])
        rest = reader.read(length - decoder.buffered)
        assert rest == frame[k:] and _vmin(port) == length - k
        assert decoder.feed_raw(rest) == [want] and decoder.buffered == 0
    assert decoder.good_frames == length - 1 and decoder.corrupt_frames == 0
    assert decoder.skipped_bytes == 0 and reader.timeouts == 0


def test_a_partial_frame_is_returned_after_the_timeout(pty_port: tuple[int, object]) -> None:
    master, port = pty_port
    port.timeout = 0.05  # type: ignore[attr-defined]
    reader = FrameReader(port)  # type: ignore[arg-type]
    assert reader.read(79) == b""  # nothing came
    os.write(master, b"\x13\x05ab")
    assert reader.read(79) == b"\x13\x05ab"  # what came, once the timeout passed
    assert reader.timeouts == 2


def test_close_puts_the_ports_vmin_back_and_pyserial_reads_as_before(
    pty_port: tuple[int, object],
) -> None:
    master, port = pty_port
    assert _vmin(port) == 0
    reader = FrameReader(port)  # type: ignore[arg-type]
    os.write(master, b"x" * 10)
    assert reader.read(10) == b"x" * 10
    assert _vmin(port) == 10
    reader.close()
    assert _vmin(port) == 0
    os.write(master, b"hello")
    port.timeout = 0.5  # type: ignore[attr-defined]
    assert port.read(5) == b"hello"  # type: ignore[attr-defined]


def test_the_other_side_closing_is_an_error_not_an_empty_read(
    pty_port: tuple[int, object],
) -> None:
    master, port = pty_port
    reader = FrameReader(port)  # type: ignore[arg-type]
    os.close(master)
    with pytest.raises((OSError, DeviceIOError)):
        for _ in range(3):  # a hang-up reads as no data after poll said readable
            reader.read(79)


def test_a_port_closed_under_the_reader_is_an_error(pty_port: tuple[int, object]) -> None:
    _, port = pty_port
    reader = FrameReader(port)  # type: ignore[arg-type]
    port.close()  # type: ignore[attr-defined]
    with pytest.raises(DeviceIOError, match="closed"):
        reader.read(79)
    reader.close()  # no VMIN written to a descriptor the port no longer owns


def test_other_ports_are_asked_for_the_count_or_what_is_waiting() -> None:
    class Port:
        timeout: float | None = 0.05
        waiting = 0

        def __init__(self) -> None:
            self.asked: list[int] = []

        @property
        def in_waiting(self) -> int:
            return self.waiting

        def read(self, size: int = 1) -> bytes:
            self.asked.append(size)
            return b"\x00" * size

        def write(self, data: bytes, /) -> int:
            return len(data)

        def reset_input_buffer(self) -> None: ...

        def close(self) -> None: ...

    port = Port()
    reader = FrameReader(port)
    assert not reader.direct
    reader.read(79)
    port.waiting = 100
    reader.read(79)
    reader.read(0)  # at least one byte
    port.waiting = 0
    reader.read(0)
    assert port.asked == [79, 100, 100, 1]
    reader.close()


def test_the_driver_reads_directly_and_leaves_a_callers_port_as_it_was() -> None:
    link = serve_create("create2", "pty", faults=FaultPlan.none())
    port = serial.Serial(link.url, 115200, timeout=0.05)
    try:
        assert _vmin(port) == 0
        readers: list[FrameReader] = []

        class Watched(CreateOI):
            def _stream_reader(self, port: object) -> FrameReader:
                reader = super()._stream_reader(port)  # type: ignore[arg-type]
                readers.append(reader)
                return reader

        drv = Watched(port, "create2", connect_timeout_s=5.0)
        try:
            drv.sample()
            deadline = time.monotonic() + 5.0
            while drv.counters["good_frames"] < 5 and time.monotonic() < deadline:
                time.sleep(0.02)
            assert drv.counters["good_frames"] >= 5
            assert readers and readers[-1].direct
        finally:
            drv.close()
        assert port.is_open  # the caller's port: not closed by the driver
        assert _vmin(port) == 0  # and its VMIN put back
    finally:
        port.close()
        link.close()


def test_the_published_sample_pose_and_twist_are_the_dataclasses_own() -> None:
    """The reader builds each sample (and the odometry each pose and twist) without the frozen
    dataclasses' ``__init__``: the instances hold every field and nothing else, and equal
    the ones the constructors make from the same values."""
    link = serve_create("create2", "pty", faults=FaultPlan.none())
    port = serial.Serial(link.url, 115200, timeout=0.05)
    drv = CreateOI(port, "create2", connect_timeout_s=5.0, cmd_timeout_s=None)
    try:
        drv.set_velocity(0.1, 0.2)  # a moving pose and twist
        deadline = time.monotonic() + 10.0
        sample = drv.latest()
        while time.monotonic() < deadline and (
            sample is None or sample.pose.x_m == 0.0 or sample.twist.angular_z_rad_s == 0.0
        ):
            time.sleep(0.02)
            sample = drv.latest()
        assert sample is not None and sample.pose.x_m != 0.0
        drv.stop()
    finally:
        drv.close()
        port.close()
        link.close()
    assert vars(sample).keys() == {f.name for f in dataclasses.fields(CreateSample)}
    rebuilt = CreateSample(**vars(sample))
    assert rebuilt == sample and vars(rebuilt) == vars(sample)
    pose = sample.pose
    assert type(pose) is Pose2D and vars(pose) == vars(Pose2D(*vars(pose).values()))
    assert vars(pose).keys() == {f.name for f in dataclasses.fields(Pose2D)}
    twist = sample.twist  # moving: made by the odometry, not the shared zero
    assert type(twist) is Twist and twist.angular_z_rad_s != 0.0
    assert vars(twist) == vars(Twist(*vars(twist).values()))
    assert vars(twist).keys() == {f.name for f in dataclasses.fields(Twist)}
    with pytest.raises(dataclasses.FrozenInstanceError):
        sample.stamp_s = 0.0  # type: ignore[misc]


def test_the_driver_takes_every_frame_of_a_stream_in_odd_bursts(
    pty_port: tuple[int, object],
) -> None:
    """Frames split at any byte, with stray bytes between some: the count the reader asks
    for is never more than a frame needs, so the newest frame is always taken (a count too
    high would hold it until the next frame, and the last one for good)."""
    master, port = pty_port
    model = oi.OIModel.CREATE_2
    ids = tuple(DEFAULT_STREAM_PACKETS[model])
    rng = random.Random(5)
    stop = threading.Event()
    sent: list[int] = []
    sent_lock = threading.Lock()

    def robot() -> None:
        os.set_blocking(master, False)
        k = 0
        while not stop.is_set():
            k += 1
            raw = {p: 0 for p in ids}
            raw.update({35: 2, 43: k % 30000, 44: 7})
            data = oi.encode_stream_frame(model, ids, raw)
            if k % 7 == 0:
                data = bytes([19, 1, 2]) + data  # a false header and noise before it
            i = 0
            while i < len(data):
                n = rng.choice((1, 3, 8, 8, 8, 16, 64, 200))
                with contextlib.suppress(BlockingIOError):
                    os.write(master, data[i : i + n])
                i += n
                time.sleep(0.0005)
            with sent_lock:
                sent.append(k % 30000)
            with contextlib.suppress(BlockingIOError, OSError):
                os.read(master, 4096)  # the driver's commands
            time.sleep(0.01)

    # (whether the read came back on its timeout, the bytes it returned), per read
    reads: list[tuple[bool, bytes]] = []

    class Recording(FrameReader):
        def read(self, count: int = 1) -> bytes:
            timeouts = self.timeouts
            data = super().read(count)
            reads.append((self.timeouts != timeouts, data))
            return data

    class Driver(CreateOI):
        def _stream_reader(self, port: object) -> FrameReader:
            return Recording(port)  # type: ignore[arg-type]

    writer = threading.Thread(target=robot, daemon=True)
    writer.start()
    drv = Driver(port, "create2", connect_timeout_s=5.0, cmd_timeout_s=None)  # type: ignore[arg-type]
    try:
        deadline = time.monotonic() + 10.0
        while drv.counters["good_frames"] < 60 and time.monotonic() < deadline:
            time.sleep(0.02)
        stop.set()
        writer.join()
        last = sent[-1]
        deadline = time.monotonic() + 5.0
        while time.monotonic() < deadline:
            sample = drv.latest()
            if sample is not None and sample.raw.get(43) == last:
                break
            time.sleep(0.01)
        sample = drv.latest()
        assert sample is not None and sample.raw.get(43) == last  # the last frame is in
        assert drv.counters["good_frames"] >= 60
        # its last byte came with a read that the kernel woke (the count was reached),
        # not one that ran out its timeout holding a frame back
        timed_out = [r for r in reads if r[1]][-1][0]
        assert not timed_out
    finally:
        stop.set()
        drv.close()
