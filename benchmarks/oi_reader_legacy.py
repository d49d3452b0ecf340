"""The Create driver's stream reader as it was before the fast paths, and a read
strategy evaluated and not shipped, for side-by-side measurement in ``oi_stream.py`` (not
used by the library).

* :class:`PyserialReads`: the old reads. Each read asks pyserial for the rest of the frame
  (``port.read(frame_length - buffered)``), which returns once the frame is complete but
  wakes the thread (a ``select`` and an ``os.read`` inside pyserial's loop) for every burst
  the line delivers.
* :class:`PyserialReadsCreateOI`: today's :class:`~hwbridge.create_oi.driver.CreateOI`
  with those reads (its decoding and conversion as shipped).
* :class:`LegacyReaderCreateOI`: the old path whole: the old reads, a frame decoded packet
  by packet with ``decode_packet_raw`` into one dict per packet, and an eager SI view of
  every field of every frame merged field by field into the last sample
  (``SensorData.merged``).
* :class:`WireWaitReads` / :class:`WireWaitCreateOI`: the evaluated alternative to the
  shipped ``VMIN`` wait: after a read that leaves ``k`` bytes of a frame missing, sleep
  (on the stop event) for ``k - 1`` byte-times (10 bit-times each) less a margin, at most
  a frame period, then read the descriptor directly whatever has arrived.
* :class:`TwoFrameReads` / :class:`TwoFrameCreateOI`: the shipped reads asking for one
  frame more than the next frame needs (``VMIN`` of two frames): half the wake-ups, but
  every other frame (a bump, a cliff) published a frame period late. Evaluated, not
  shipped.
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Mapping

from hwbridge.create_oi import protocol as oi
from hwbridge.create_oi.driver import CreateOI, CreateSample
from hwbridge.create_oi.frame_reader import MAX_VMIN, FrameReader
from hwbridge.create_oi.port import SerialLike
from hwbridge.create_oi.protocol import OIModel


class PyserialReads:
    """The old reads: the rest of the frame in one ``port.read`` (pyserial's loop)."""

    def __init__(self, port: SerialLike, decoder: oi.StreamDecoder) -> None:
        self.port = port
        self.decoder = decoder

    def read(self, count: int = 1) -> bytes:
        port = self.port
        return port.read(max(port.in_waiting, self.decoder.frame_length - self.decoder.buffered))

    def close(self) -> None:
        pass


class PyserialReadsCreateOI(CreateOI):
    """:class:`CreateOI` (decoding as shipped) with the old reads."""

    def _stream_reader(self, port: SerialLike) -> PyserialReads:  # type: ignore[override]
        assert self._decoder is not None
        return PyserialReads(port, self._decoder)


#: The wire-time wait ends this long before the frame's last byte can arrive, s: the
#: reader's own wake-up delay (the last ~6 byte-times at 115200 baud are read as they land).
WAIT_MARGIN_S = 5e-4
#: Shorter waits are not made, s.
MIN_WAIT_S = 2e-4


class WireWaitReads:
    """Sleep for the missing bytes' wire time, then read what is there (see module)."""

    def __init__(
        self, port: SerialLike, *, baud: int, frame_length: int, stop: threading.Event
    ) -> None:
        self.inner = FrameReader(port)  # direct reads on a posix serial.Serial
        self.byte_s = 10.0 / baud
        self.frame_length = frame_length
        self.stop = stop
        self.drained_at = time.monotonic()
        self.reads = 0
        self.waits = 0

    def read(self, count: int = 1) -> bytes:
        if count < self.frame_length:  # a frame begun: its rest takes its wire time
            wait = min((count - 1) * self.byte_s, 0.015) - WAIT_MARGIN_S
            left = self.drained_at + wait - time.monotonic()
            if left >= MIN_WAIT_S:
                self.waits += 1
                self.stop.wait(left)
        self.reads += 1
        data = self.inner.read(1)  # anything: a wake-up per burst once the wait is over
        self.drained_at = time.monotonic()
        return data

    def close(self) -> None:
        self.inner.close()


class WireWaitCreateOI(CreateOI):
    """:class:`CreateOI` with :class:`WireWaitReads`."""

    def _stream_reader(self, port: SerialLike) -> WireWaitReads:  # type: ignore[override]
        assert self._decoder is not None
        return WireWaitReads(
            port, baud=self.baud, frame_length=self._decoder.frame_length, stop=self._stop
        )


class TwoFrameReads:
    """The shipped reads asking for the bytes the next frame needs plus one whole frame
    more (at most ``MAX_VMIN``): one wake-up per two frames, the first of each pair
    handed over a frame period (15 ms) late."""

    def __init__(self, port: SerialLike, *, frame_length: int) -> None:
        self.inner = FrameReader(port)
        self.frame_length = frame_length
        self.waits = 0

    @property
    def reads(self) -> int:
        return self.inner.reads

    def read(self, count: int = 1) -> bytes:
        return self.inner.read(min(count + self.frame_length, MAX_VMIN))

    def close(self) -> None:
        self.inner.close()


class TwoFrameCreateOI(CreateOI):
    """:class:`CreateOI` with :class:`TwoFrameReads` (evaluated, not shipped)."""

    def _stream_reader(self, port: SerialLike) -> TwoFrameReads:  # type: ignore[override]
        assert self._decoder is not None
        return TwoFrameReads(port, frame_length=self._decoder.frame_length)


class LegacyStreamDecoder(oi.StreamDecoder):
    """:class:`StreamDecoder` with the old per-packet frame decode."""

    def _decode(self, buf: bytes | bytearray | memoryview, pos: int) -> dict[int, int]:
        frame = bytes(buf[pos : pos + self.frame_length])
        out: dict[int, int] = {}
        for off, pid, size in self._layout:
            out.update(oi.decode_packet_raw(self.model, pid, frame[off + 1 : off + 1 + size]))
        oi.StreamFrame(out)  # the old decoder made one per frame
        return out


class LegacyReaderCreateOI(PyserialReadsCreateOI):
    """:class:`CreateOI` reading, decoding and converting frames the old way."""

    def _reader_loop_stream(self) -> None:
        assert self._decoder is not None
        self._decoder = LegacyStreamDecoder(
            self.model,
            self._decoder.packet_ids,
            checksum_includes_header=self._decoder._include_header,
        )
        super()._reader_loop_stream()

    def _frame_sensors(
        self, raw: Mapping[int, int], prev: CreateSample | None
    ) -> tuple[oi.SensorData, oi.SensorData, Mapping[int, int]]:
        data = legacy_sensor_data(self.model, raw)
        return data, data if prev is None else prev.sensors.merged(data), raw


def legacy_sensor_data(model: OIModel, raw: Mapping[int, int]) -> oi.SensorData:
    """The eager SI conversion of the old path (one pass, every field, every frame)."""
    c1 = model is OIModel.CREATE_1
    f: dict[str, object] = {}

    def get(pid: int) -> int | None:
        if pid not in oi._PACKETS[model] or oi._PACKETS[model][pid].members:
            return None
        v = raw.get(pid)
        return None if v is None else int(v)

    def flag(pid: int, name: str) -> None:
        v = get(pid)
        if v is not None:
            f[name] = bool(v & 0x01)

    def plain(pid: int, name: str, scale: float | None = None) -> None:
        v = get(pid)
        if v is not None:
            f[name] = v if scale is None else v * scale

    bumps = get(7)
    if bumps is not None:
        f["bump_right"] = bool(bumps & 0x01)
        f["bump_left"] = bool(bumps & 0x02)
        f["wheel_drop_right"] = bool(bumps & 0x04)
        f["wheel_drop_left"] = bool(bumps & 0x08)
        if c1:
            f["wheel_drop_caster"] = bool(bumps & 0x10)
    flag(8, "wall")
    flag(9, "cliff_left")
    flag(10, "cliff_front_left")
    flag(11, "cliff_front_right")
    flag(12, "cliff_right")
    flag(13, "virtual_wall")
    plain(14, "overcurrents")
    if not c1:
        plain(15, "dirt_detect")
    for pid, name in ((17, "ir_omni"), (52, "ir_left"), (53, "ir_right")):
        v = get(pid)
        if v is not None:
            f[name] = v
            f[name + "_received"] = v != oi.IR_NONE[model]
    plain(18, "buttons")
    plain(19, "distance_m", 1e-3)
    angle = get(20)
    if angle is not None:
        f["angle_rad"] = math.radians(angle)
    plain(21, "charging_state")
    plain(22, "voltage_v", 1e-3)
    plain(23, "current_a", 1e-3)
    plain(24, "battery_temp_c")
    plain(25, "battery_charge_ah", 1e-3)
    plain(26, "battery_capacity_ah", 1e-3)
    plain(27, "wall_signal")
    plain(28, "cliff_left_signal")
    plain(29, "cliff_front_left_signal")
    plain(30, "cliff_front_right_signal")
    plain(31, "cliff_right_signal")
    if c1:
        plain(32, "cargo_digital_inputs")
        plain(33, "cargo_analog_input")
    plain(34, "charging_sources")
    mode = get(35)
    if mode is not None:
        f["oi_mode"] = oi._mode(mode)
    plain(36, "song_number")
    flag(37, "song_playing")
    plain(38, "stream_packets")
    plain(39, "requested_velocity_m_s", 1e-3)
    radius = get(40)
    if radius is not None:
        f["requested_radius_m"] = math.inf if radius in oi._SPECIAL_RADII else radius * 1e-3
    plain(41, "requested_right_velocity_m_s", 1e-3)
    plain(42, "requested_left_velocity_m_s", 1e-3)
    plain(43, "left_encoder_counts")
    plain(44, "right_encoder_counts")
    plain(45, "light_bumper")
    signals = [get(p) for p in range(46, 52)]
    if all(s is not None for s in signals):
        f["light_bump_signals"] = tuple(s for s in signals if s is not None)
    plain(54, "left_motor_current_a", 1e-3)
    plain(55, "right_motor_current_a", 1e-3)
    plain(56, "main_brush_current_a", 1e-3)
    plain(57, "side_brush_current_a", 1e-3)
    plain(58, "stasis")
    return oi.SensorData(**f)  # type: ignore[arg-type]
