"""The :class:`~hwbridge.create_oi.driver.CreateOI` reader thread, and the sample it
publishes.

The reader reads the port (:mod:`.frame_reader`: one wake-up per stream frame), decodes
stream frames (:class:`~hwbridge.create_oi.protocol.StreamDecoder`) or polls with Query
List, reads a Create 1's Distance/Angle beside the stream (:mod:`.c1_poll`), and folds each
good frame into odometry, the mode tracker and one immutable :class:`CreateSample`. The
functions here are methods of ``CreateOI`` (assigned in its class body, where their
names start with ``_``); they run on the reader thread and use the driver's state under
its locks as described in :mod:`hwbridge.create_oi.driver`.
"""

from __future__ import annotations

import dataclasses
import logging
import time
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

from hwbridge.create_oi import protocol as oi
from hwbridge.create_oi.c1_poll import MIN_INTERVAL_S, DistanceAngleReply, poll_interval_s
from hwbridge.create_oi.frame_reader import FrameReader
from hwbridge.create_oi.odometry import POLL_PERIOD_TOLERANCE
from hwbridge.create_oi.port import SerialLike
from hwbridge.errors import DeviceIOError, HwBridgeError
from hwbridge.types import Pose2D, Twist

if TYPE_CHECKING:
    from hwbridge.create_oi.driver import CreateOI

__all__ = ["CreateSample"]

_new = object.__new__

# the driver's logger: these are its methods
_log = logging.getLogger("hwbridge.create_oi.driver")

# A frame lost on the line shows as about one frame of skipped bytes (fewer when bytes
# were dropped); this slack counts a frame short by up to 8 bytes as lost, while a stray
# text line shorter than a frame minus 8 bytes is not mistaken for one.
_LOST_FRAME_SLACK_BYTES = 8
# A Distance/Angle reply within this long of damage seen on the line (bad frames,
# skipped bytes) is judged as possibly damaged too (it has no checksum), seconds.
_LINE_DAMAGE_WINDOW_S = 0.5


@dataclass(frozen=True)
class CreateSample:
    """Everything the driver knows after one good frame (immutable; replaced per frame)."""

    #: Driver clock time at which the frame was received, seconds.
    stamp_s: float
    #: Sensor values merged over all frames so far (the newest frame's fields win).
    sensors: oi.SensorData
    #: Reported OI mode (after the mode-report workaround), ``None`` before packet 35.
    mode: oi.OIMode | int | None
    #: Dead-reckoned pose since connect (or the last :meth:`CreateOI.reset_odometry`).
    pose: Pose2D
    #: Measured body twist (m/s, rad/s) over the last ~90 ms.
    twist: Twist
    #: Cumulative wheel travel since connect, metres (Create 1: derived from distance
    #: and angle).
    wheel_travel_m: tuple[float, float]
    #: Raw packet values (packet id -> wire integer) merged over all frames like
    #: :attr:`sensors` (the newest frame's packets win); do not modify.
    raw: Mapping[int, int] = field(default_factory=dict, repr=False, compare=False)


def stream_reader(self: CreateOI, port: SerialLike) -> FrameReader:
    """How the reader thread reads the stream (see :mod:`.frame_reader`)."""
    return FrameReader(port)


def reader_loop_stream(self: CreateOI) -> None:
    port = self._port
    decoder = self._decoder
    assert decoder is not None
    poll = self._da_poll
    frame_length = decoder.frame_length
    skip_pending = 0
    # bytes the next frame needs at least: a wake-up per frame, not one per burst
    need = frame_length
    cpu = self._reader_cpu
    cpu.start()
    tick = cpu.needs_ticks
    # looked up once for this thread, not per read (a reconnect starts a new reader
    # thread, and replaces the stop event only after this one has ended)
    stopped = self._stop.is_set
    monotonic = time.monotonic
    feed = decoder.feed_raw
    on_frame = self._on_frame
    state_lock = self._state_lock
    last_frame = monotonic()
    last_restart = last_frame
    reads: FrameReader | None = None
    try:
        reads = self._stream_reader(port)
        read = reads.read
        while not stopped():
            try:
                data = read(need)
            except Exception as err:
                if stopped():
                    break
                raise DeviceIOError(
                    f"reading from the {self.model.value} on {self.port_name} failed: "
                    f"{err!r} (disconnected, or another program opened the port?)"
                ) from err
            now_mono = monotonic()
            if poll is not None:
                data = self._take_da_replies(data, now_mono)
            if data:
                frames = feed(data)
                skipped = decoder.skipped_bytes
                corrupt = decoder.corrupt_frames
                skipped_now = skipped - self._skipped
                if skipped_now or corrupt != self._corrupt:
                    skip_pending += skipped_now
                    self._line_damage_s = now_mono  # bad frames or stray bytes
                lost = 0
                if frames:
                    # frames lost before this batch: about a frame of skipped bytes each
                    lost = (skip_pending + _LOST_FRAME_SLACK_BYTES) // frame_length
                    skip_pending = 0
                    with state_lock:
                        self._bytes_in += len(data)
                        self._corrupt = corrupt
                        self._skipped = skipped
                        self._frame_slots += len(frames) + lost
                    stamp = self.clock.now()
                    for raw in frames:
                        on_frame(raw, stamp, lost, now_mono=now_mono)
                        lost = 0
                    last_frame = now_mono
                else:
                    with state_lock:
                        self._bytes_in += len(data)
                        self._corrupt = corrupt
                        self._skipped = skipped
            elif now_mono - last_frame > max(0.5, 2 * self.stale_after_s) and (
                now_mono - last_restart > 0.5 and self._first_frame.is_set()
            ):
                last_restart = now_mono
                _log.warning(
                    "%s: no stream frame for %.1f s; re-sending the Stream command",
                    self.port_name,
                    now_mono - last_frame,
                )
                self._write(self._stream_cmd)
            if poll is not None:
                self._send_da_query(now_mono)
            # the rest of a frame begun (in the decoder, or held back with a
            # Distance/Angle reply, whose bytes count too: a lower bound)
            held = decoder.buffered
            if poll is not None:
                held += poll.buffered
            need = frame_length - held if held < frame_length else 1
            if tick:
                cpu.tick()
    except BaseException as err:
        self._store_error(err)
        self._on_link_lost()
    finally:
        if reads is not None:
            reads.close()
        cpu.stop()


def reader_loop_query(self: CreateOI) -> None:
    port = self._port
    cpu = self._reader_cpu
    cpu.start()
    tick = cpu.needs_ticks
    period = 1.0 / self.query_rate_hz
    # bytes take 10 bit-times each; allow the robot's 15 ms refresh plus slack
    reply_timeout = self._query_len * 10.0 / self.baud + 0.05
    next_t = time.monotonic()
    lost = 0
    t_last_reply: float | None = None
    try:
        while not self._stop.is_set():
            now = time.monotonic()
            if now < next_t:
                self._stop.wait(next_t - now)
                continue
            next_t = max(next_t + period, now)
            try:
                port.reset_input_buffer()
            except Exception as err:
                raise DeviceIOError(f"{self.port_name}: flushing input failed: {err!r}") from err
            self._write(self._query_cmd)
            reply = bytearray()
            t_end = time.monotonic() + reply_timeout
            while len(reply) < self._query_len and time.monotonic() < t_end:
                try:
                    chunk = port.read(self._query_len - len(reply))
                except Exception as err:
                    if self._stop.is_set():
                        return
                    raise DeviceIOError(
                        f"reading from the {self.model.value} on {self.port_name} failed: "
                        f"{err!r} (disconnected?)"
                    ) from err
                reply += chunk
            with self._state_lock:
                self._bytes_in += len(reply)
            raw = self._decode_query(bytes(reply)) if len(reply) == self._query_len else None
            if raw is None:
                lost += 1  # the robot read (and reset) distance/angle for nothing
                with self._state_lock:
                    if reply:
                        self._corrupt += 1
                continue
            t_reply = time.monotonic()
            dt = period if t_last_reply is None else t_reply - t_last_reply
            t_last_reply = t_reply
            self._on_frame(raw, self.clock.now(), lost, dt / (lost + 1))
            lost = 0
            if tick:
                cpu.tick()
    except BaseException as err:
        self._store_error(err)
        self._on_link_lost()
    finally:
        cpu.stop()


def take_da_replies(self: CreateOI, data: bytes, now_mono: float) -> bytes:
    """Reader thread, Create 1 streaming: take Distance/Angle replies out of ``data``
    into odometry; return the stream's bytes (for the decoder)."""
    poll = self._da_poll
    assert poll is not None
    data, replies = poll.split(data, now_mono)
    rate = self._robot_rate(now_mono)
    for reply in replies:
        self._on_da_reply(reply, rate)
    return data


def send_da_query(self: CreateOI, now_mono: float) -> None:
    """Reader thread, after the decoder has taken this read's bytes: integrate the wheel
    command over host time (for the mean command of each read's period), and send the
    next Distance/Angle query when it is due, or as soon as allowed when the command
    changed (so that a read covers one command, not the mean of two)."""
    poll = self._da_poll
    assert poll is not None
    rate = self._robot_rate(now_mono)
    with self._state_lock:
        wheels = self._cmd_wheels
    t_seen, seen = self._da_seen
    if t_seen is not None:  # trapezoid: the change happened between two looks
        dt = now_mono - t_seen
        self._da_integral = (
            self._da_integral[0] + 0.5 * (seen[0] + wheels[0]) * dt,
            self._da_integral[1] + 0.5 * (seen[1] + wheels[1]) * dt,
        )
    self._da_seen = (now_mono, wheels)
    base = self.spec.wheelbase_m
    interval = poll_interval_s(wheels[0], wheels[1], base) / rate
    if wheels != self._da_wheels:
        interval = MIN_INTERVAL_S / rate
    if self._first_frame.is_set() and poll.due(now_mono, interval):
        self._da_wheels = wheels
        span = now_mono - poll.period_start_s
        mean: tuple[float, float] = (float(wheels[0]), float(wheels[1]))
        if span > 0.0:
            mean = (self._da_integral[0] / span, self._da_integral[1] / span)
        with self._state_lock:  # its motion is predicted until the reply is in
            self._da_pending = (
                self._da_pending[0] + self._da_integral[0],
                self._da_pending[1] + self._da_integral[1],
            )
            self._da_integral = (0.0, 0.0)
        decoder = self._decoder
        assert decoder is not None
        held = decoder.buffered
        poll.sent(now_mono, decoder.frame_length - held if held else 0, mean)
        self._write(poll.query)


def pose_ahead(self: CreateOI, rate: float) -> Pose2D:
    """Reader thread, under the state lock: the pose to publish. Create 1 reading
    Distance/Angle beside the stream (fused): the integrated pose advanced by the
    wheel command over the robot time no read has covered yet (queries sent and not
    answered, and since the last query, to now; ``rate``: robot seconds per host
    second), see :meth:`OIOdometry.pose_ahead`; else the pose."""
    odom = self._odom
    if self._da_poll is None or odom.c1_odometry != "fused":
        return odom.pose
    now = time.monotonic()
    left = self._da_pending[0] + self._da_integral[0]
    right = self._da_pending[1] + self._da_integral[1]
    t_seen, _ = self._da_seen
    if t_seen is not None and now > t_seen:
        wheels = self._cmd_wheels
        left += wheels[0] * (now - t_seen)
        right += wheels[1] * (now - t_seen)
    return odom.pose_ahead(left * rate / 1000.0, right * rate / 1000.0)


def robot_rate(self: CreateOI, now_mono: float) -> float:
    """Robot seconds per host second, from the stream frames, good or damaged (one
    per 15 ms of robot time), between the first and the newest read that brought
    frames: 1 on a real robot, the factor of an emulator that runs faster or slower
    than real time. 1 until four frames have been counted."""
    with self._state_lock:
        # every frame took its 15 ms, good or lost on the line (damaged frames, and
        # frames whose header was hit and that only show as skipped bytes: counting
        # only checksum failures made the clock 3 % slow at 1 % byte corruption,
        # and the fused odometry as much short)
        good = self._frame_slots
    first, last = self._da_rate_first, self._da_rate_last
    if good and (last is None or good != last[1]):
        last = self._da_rate_last = (now_mono, good)
        if first is None:
            first = self._da_rate_first = last
    if first is None or last is None or last[1] - first[1] < 4 or last[0] <= first[0]:
        return 1.0
    return min(10.0, max(0.1, (last[1] - first[1]) * 0.015 / (last[0] - first[0])))


def on_da_reply(self: CreateOI, reply: DistanceAngleReply, rate: float) -> None:
    """Fold one Distance/Angle read into odometry, with the mean wheel command over
    its period (the driver's own, timed on the host) for the fused estimate, or the
    newest frame's requested speeds (41/42) after a lost read; its period in robot
    time (``rate``: robot seconds per host second)."""
    data = oi.sensor_data(self.model, reply.raw)
    cmd = reply.command
    seen = self._line_damage_s
    damaged = seen is not None and time.monotonic() - seen < _LINE_DAMAGE_WINDOW_S
    if cmd is not None and reply.lost == 0:
        # the mean command over the period: a query goes out soon after every change
        data = dataclasses.replace(
            data,
            requested_left_velocity_m_s=cmd[0] / 1000.0,
            requested_right_velocity_m_s=cmd[1] / 1000.0,
        )
    with self._state_lock:
        sample = self._sample
        if sample is not None and data.requested_left_velocity_m_s is None:
            s = sample.sensors
            data = dataclasses.replace(
                data,
                requested_left_velocity_m_s=s.requested_left_velocity_m_s,
                requested_right_velocity_m_s=s.requested_right_velocity_m_s,
            )
        self._da_pending = (0.0, 0.0)
        lost = reply.lost
        lc = reply.lost_command
        if lost and lc is not None:
            # the lost reads' motion: the command over their span
            span = reply.lost_span_s * rate
            self._odom.integrate_command(lc[0] / 1000.0, lc[1] / 1000.0, span, self.clock.now())
            lost = 0
        period = reply.period_s * rate / (lost + 1)
        self._odom.update(
            data,
            self.clock.now(),
            lost,
            period,
            period_tolerance=POLL_PERIOD_TOLERANCE,
            steady_command=cmd is not None and lost == 0,
            line_damaged=damaged,
        )


def decode_query(self: CreateOI, reply: bytes) -> dict[int, int] | None:
    """Split a Query List reply into packets; ``None`` when it does not look valid."""
    try:
        raw = oi.decode_query_list(self.model, self.packet_ids, reply)
    except HwBridgeError:
        return None
    mode = raw.get(35)
    if mode is not None and not (0 <= mode - self._modes.report_offset <= 3):
        return None  # unframed replies cannot be checksummed; reject the obvious
    return raw


def on_frame(
    self: CreateOI,
    raw: Mapping[int, int],
    stamp: float,
    lost: int = 0,
    period_s: float = 0.015,
    *,
    now_mono: float | None = None,
) -> None:
    """Fold one good frame into the published state (reader thread only).

    ``lost``: frames (or query replies) estimated lost just before this one.
    ``period_s``: robot time the frame's "since the last read" values cover.
    ``now_mono``: ``time.monotonic()`` when the frame was read (default: now).

    Per frame, odometry (Create 2) and the mode tracker take the raw wire values
    (encoder counts, packet 35), not fields of the SI view, whose conversion is left
    to those who read it (:meth:`OIOdometry.update_encoders`,
    :meth:`ModeTracker.observe_report`: the same results).
    """
    data, sensors, merged_raw = self._frame_sensors(raw, self._sample)
    if now_mono is None:
        now_mono = time.monotonic()
    rate = self._robot_rate(now_mono) if self._da_poll is not None else 1.0
    with self._state_lock:
        odom = self._odom
        if self._has_encoders:
            odom.update_encoders(raw.get(43), raw.get(44), stamp, lost, period_s)
        else:
            odom.update(data, stamp, lost, period_s)
        # merged sensors: a frame without packet 35 keeps the last reported mode
        modes = self._modes
        event = modes.observe_report(merged_raw.get(35), sensors, stamp, now_s=now_mono)
        if event is not None:
            self._cmd = Twist()  # the robot has stopped its motors
            self._cmd_wheels = (0, 0)
        pose, twist, travel = odom.published()
        if self._da_poll is not None:
            pose = self._pose_ahead(rate)
        # CreateSample(stamp_s=stamp, ...) without the frozen dataclass's __init__ (one
        # object.__setattr__ per field): the same instance state, every field given
        # (tests/protocol/test_oi_frame_path.py checks the names against the fields)
        sample = _new(CreateSample)
        state = sample.__dict__
        state["stamp_s"] = stamp
        state["sensors"] = sensors
        state["mode"] = modes.mode
        state["pose"] = pose
        state["twist"] = twist
        state["wheel_travel_m"] = travel
        state["raw"] = merged_raw
        self._sample = sample
        self._good += 1
    if event is not None:
        self._log_fallback(event)
    if not self._first_frame.is_set():
        self._first_frame.set()
    if self._play_pending is not None:
        self._service_song(sample)
    # the command check's common case, a robot reporting the command (41/42 are the
    # requested right/left speeds, mm/s), without the call (verify_command returns at
    # once then)
    right = merged_raw.get(41)
    left = merged_raw.get(42)
    if (
        self.verify_commands
        and right is not None
        and left is not None
        and (self._mismatches or (left, right) != self._cmd_wheels)
    ):
        self._verify_command(merged_raw)


def frame_sensors(
    self: CreateOI, raw: Mapping[int, int], prev: CreateSample | None
) -> tuple[oi.SensorData, oi.SensorData, Mapping[int, int]]:
    """This frame's sensors, the sensors merged over all frames, and the merged raw
    values (reader thread only).

    Merging is done on the raw packets (the newest win) and converted to SI once: a
    stream or query list carries the same packets in every frame, so the merge is
    this frame and one conversion serves both. The SI views are over the raw dicts
    themselves (:func:`~hwbridge.create_oi.protocol.sensor_data_view`): a frame's dict
    is new (the decoder's, a query reply's) and is published read-only.
    """
    data = oi.sensor_data_view(self.model, raw)
    if prev is None or prev.raw.keys() <= raw.keys():
        return data, data, raw
    merged = {**prev.raw, **raw}
    return data, oi.sensor_data_view(self.model, merged), merged
