"""Driver for the iRobot Create 1 / Create 2 Open Interface (OI) over a serial-like port.

:class:`CreateOI` is a thin I/O layer over :mod:`hwbridge.create_oi.protocol`. It talks to
*any* pyserial-like port object the caller supplies (``serial.serial_for_url(...)`` on a
device path, a pty, or ``socket://host:port``), or opens one from a URL or a port factory
it is given (and then owns, and closes, that port; :meth:`CreateOI.open` is the same).

What it does (facts: ``firmware_notes/oi_wire_facts.md``):

* **Connect.** Optional wake pulse on BRC through RTS/DTR (a *single* low pulse; three
  pulses would force 19200 baud); ports without modem lines (a pty raises ``OSError``
  errno 25, ``socket://`` has none) are logged and skipped. Then Start, the mode command
  (Safe by default, Full or Passive on request), and Stream with the model's packet list,
  repeated every ``retry_interval_s`` until a valid frame arrives (as libcreate does) or
  ``connect_timeout_s`` runs out, which raises :class:`~hwbridge.errors.DeviceInitError`
  naming the port, model, baud and the likely causes. A packet list that does not fit the
  15 ms stream budget at the baud is refused with :class:`~hwbridge.errors.ConfigError`
  (by :class:`~hwbridge.create_oi.config.CreateOIConfig`) before any byte is sent.
  Robots that cannot stream are polled with Query List instead (``stream=False``).
* **Reading.** A daemon thread reads the port with
  :class:`~hwbridge.create_oi.frame_reader.FrameReader`, asking for the bytes the next
  frame still needs (one wake-up per frame however the line delivers them, none later
  than the frame's last byte), decodes frames with
  :class:`~hwbridge.create_oi.protocol.StreamDecoder` (checksum, resync one byte past a
  false header), and publishes one immutable :class:`CreateSample` per good frame. Reader
  failures (read error, EOF, disconnect) are stored and re-raised as
  :class:`~hwbridge.errors.DeviceIOError` by every later call.
* **Odometry** (REP-103, SI, stamped with the driver's clock) is computed by
  :class:`~hwbridge.create_oi.odometry.OIOdometry` from each decoded frame: from the wheel
  encoders (packets 43/44, 16-bit wrap handled) on Create 2, whose distance and angle
  packets are wrong on older firmware; from Distance/Angle (19/20) on Create 1, whose
  whole-mm / whole-degree readings are refined with the requested wheel speeds
  (``c1_odometry="fused"``) and whose frames lost on the line are filled in (the robot
  reset its accumulators for them; the driver estimates the lost frames from the bytes the
  decoder skipped). Frames whose travel is impossible for the robot (damage that got past
  the 8-bit checksum: ~1 in 256 frames damaged in two or more bytes) are not integrated.
* **Modes.** The OI mode is tracked from packet 35 by the pure
  :class:`~hwbridge.create_oi.modes.ModeTracker`, which the driver feeds under its lock
  and which decides the policy below; the driver does the I/O. A fall-back from Safe (or
  Full) to Passive that the driver did not ask for (cliff, wheel drop, charger; reported
  by two frames in a row) is logged, counted and kept in :attr:`CreateOI.last_fallback`.
  Policy (the robot has already stopped its motors): a non-zero
  :meth:`CreateOI.set_velocity` then raises :class:`SafetyStop` until
  :meth:`CreateOI.resume` re-sends the configured mode; with ``auto_resume_safe=True`` the
  driver re-enters the mode by itself, but only when the latest sample shows the cause
  gone (or, for a cliff, when the command backs away on a large radius, which Safe mode
  allows). Zero commands and :meth:`CreateOI.stop` are always accepted.
* **Driving.** ``(v, w)`` is clamped with :func:`hwbridge.limits.clamp_twist` (the turn
  radius is kept when a wheel limit binds) and sent as Drive Direct (145) on both models,
  so straight lines and spins in place are exact (no special radius to lose, see §4 of
  the protocol note). A command watchdog thread sends a zero Drive Direct when no velocity
  command arrives for ``cmd_timeout_s``; it runs even when the caller's program stalls.
  Each Drive Direct and its record (:attr:`CreateOI.commanded`, the watchdog's idle time)
  are one step under the write lock, and the watchdog decides under it too.
* **Command check.** The requested wheel speeds the robot streams (packets 41/42) are
  compared with the last Drive Direct; on a mismatch (a command lost or damaged on the
  host-to-robot line, which shifts the OI's parser) it is re-sent, and after
  ``max_command_resends`` the driver faults with
  :class:`~hwbridge.errors.DeviceIOError`.
* **LEDs and songs** via the protocol encoders (validated before anything is sent). The
  LED state is re-sent after every mode command the driver sends, because Safe turns the
  LEDs off.
* **Close** (idempotent, also after errors): marks the driver closed under the write lock
  (no other write goes out after that), zero drive, pause the stream, Start (leaves the
  OI in Passive), stop and join the threads, close the port only if the driver opened it.
* **Reconnect.** A lost device (unplugged, emulator restarted) is a stored
  :class:`~hwbridge.errors.DeviceIOError`; :meth:`CreateOI.reconnect` opens the port again
  and restores the stream and the mode with the wheels stopped, by itself with
  ``auto_reconnect=True`` (exponential back-off).

The reader thread's loops and the sample it publishes live in
:mod:`~hwbridge.create_oi.driver_reader`, the Drive Direct writes, the watchdog and the
command check in :mod:`~hwbridge.create_oi.driver_commands` (methods of :class:`CreateOI`
defined there; the public API and its import paths are this module's).

Every write goes through one (re-entrant) lock. The driver uses real time
(``time.monotonic``) for its own I/O deadlines; samples are stamped with the injected
:class:`~hwbridge.clock.Clock`.
"""

from __future__ import annotations

import contextlib
import logging
import math
import threading
import time
from collections.abc import Iterable, Sequence
from types import TracebackType
from typing import Any

from hwbridge.clock import Clock, WallClock
from hwbridge.create_oi import driver_commands, driver_reader
from hwbridge.create_oi import protocol as oi
from hwbridge.create_oi.c1_poll import (
    DistanceAnglePoll,
)
from hwbridge.create_oi.config import (
    DEFAULT_STREAM_PACKETS,
    SAFETY_PACKETS,
    CreateOIConfig,
    check_safety_packets,
)
from hwbridge.create_oi.driver_reader import CreateSample
from hwbridge.create_oi.modes import FallbackEvent, ModeTracker
from hwbridge.create_oi.odometry import OIOdometry
from hwbridge.create_oi.port import (
    READ_TIMEOUT_S,
    WRITE_TIMEOUT_S,
    PortFactory,
    SerialLike,
    port_name,
    reopen_in_place,
    url_opener,
    write_all,
)
from hwbridge.errors import (
    ConfigError,
    DeviceInitError,
    DeviceIOError,
    DeviceTimeout,
    HwBridgeError,
    LifecycleError,
    SafetyStop,
)
from hwbridge.limits import clamp_twist
from hwbridge.thread_cpu import ThreadCpuClock
from hwbridge.types import DriveLimits, Health, HealthStatus, Odometry, Twist

__all__ = [
    "DEFAULT_STREAM_PACKETS",
    "SAFETY_PACKETS",
    "CreateOI",
    "CreateOIConfig",
    "CreateSample",
    "FallbackEvent",
    "PortFactory",
    "SafetyStop",
    "SerialLike",
    "check_safety_packets",
]

_log = logging.getLogger(__name__)

_DEFAULT_CONFIG = CreateOIConfig()

_WAKE_PULSE_S = 0.1  # one BRC low pulse (50..500 ms is a valid pulse)
_WAKE_SETTLE_S = 0.2
_PLAY_GRACE_S = 0.1  # after Play, trust packet 37 only after this long
_JOIN_TIMEOUT_S = 2.0


class CreateOI:
    """An iRobot Create 1 or Create 2 on a serial-like port (see the module docstring).

    The constructor runs the whole connect sequence; on failure it releases what it
    started and raises.

    Args:
        port: an open pyserial-like port (``serial.serial_for_url(url, baudrate=...,
            timeout=...)``), a URL or device path the driver opens (and owns), or a
            :data:`PortFactory` the driver calls to open the port (and owns what it
            returns). The driver sets the port's read timeout to at most 0.05 s (the
            reader must wake to notice ``close()``), a 0.5 s write timeout when it has
            none, and its baud rate to ``baud``. :meth:`reconnect` opens a URL or calls a
            factory again; a ready port object is re-opened in place (pyserial's
            ``close()``/``open()``) unless ``reopen`` is given.
        model: ``"create1"``/``"create2"`` or an :class:`~hwbridge.create_oi.protocol.OIModel`.
        baud: the robot's baud rate, bit/s; default: the model's (57600 / 115200).
        mode: ``"safe"`` (default), ``"full"`` (no cliff/wheel-drop/charger protection)
            or ``"passive"`` (sensors only, no actuators).
        packet_ids: packets to stream or poll; default :data:`DEFAULT_STREAM_PACKETS`.
            Create 2 odometry needs 43 and 44, Create 1 odometry 19 and 20; fall-back
            detection needs 35.
        stream: ``True`` to use the OI stream (every 15 ms); ``False`` to poll with Query
            List at ``query_rate_hz`` (robots or links that cannot stream).
        query_rate_hz: poll rate in query mode, Hz (at most 66.7: the robot refreshes its
            sensors every 15 ms).
        cmd_timeout_s: the watchdog sends a zero drive when no velocity command arrived
            for this long, seconds; ``None`` disables it.
        auto_resume_safe: re-enter the configured mode by itself after a safety fall-back
            (see the module docstring for when it does).
        wake: send a BRC wake pulse on RTS/DTR first.
        connect_timeout_s: give up connecting after this long, seconds.
        retry_interval_s: re-send Start, mode and Stream this often while waiting for
            the first valid frame, seconds.
        stale_after_s: :meth:`health` reports stale when the newest frame is older,
            seconds (default: 0.25 s streaming, 3 poll periods polling).
        mode_report_workaround: subtract one from the reported OI mode (some Roomba
            6xx firmware reports it one too high; libcreate's ``setModeReportWorkaround``).
        checksum_includes_header: the stream checksum covers the 19 header, as real
            drivers (libcreate) find on both models; ``False`` follows the Create 1 spec's
            example instead.
        c1_odometry: Create 1 only. ``"reported"`` integrates the Distance/Angle packets
            as they are; ``"fused"`` (default) refines each whole-mm / whole-degree reading
            with the robot's requested wheel speeds (packets 41/42), see
            :meth:`OIOdometry._fuse_c1 <hwbridge.create_oi.odometry.OIOdometry._fuse_c1>`,
            and, streaming, reads 19/20 by Query at a speed-dependent interval instead of
            in every 15 ms frame (:mod:`hwbridge.create_oi.c1_poll`), so that slow motion
            registers on firmware that drops the remainder at every read and a stalled
            robot does not drift. Needs packets 19, 20, 41 and 42 in ``packet_ids``.
        clock: the clock samples are stamped with (default: a new
            :class:`~hwbridge.clock.WallClock`).
        owns_port: close ``port`` in :meth:`close` (set by :meth:`open`).
        reopen: how :meth:`reconnect` opens the port again (default: see ``port``).
        auto_reconnect: after the link fails, call :meth:`reconnect` by itself, first
            after ``reconnect_backoff_s[0]`` and then at doubling intervals up to
            ``reconnect_backoff_s[1]`` seconds, until it succeeds or :meth:`close`.
        reconnect_backoff_s: (first, longest) wait between automatic reconnect attempts,
            seconds.
        verify_commands: compare the wheel speeds the robot reports it was asked for
            (packets 41/42) with the last Drive Direct sent and re-send it when they
            differ (a command damaged or lost on the host-to-robot line); needs 41 and 42
            in ``packet_ids`` (in the defaults).
        max_command_resends: re-sends of one command before the driver gives up and
            faults with :class:`~hwbridge.errors.DeviceIOError`.
        allow_missing_safety_packets: accept a ``packet_ids`` without the safety packets
            (:data:`SAFETY_PACKETS`: bumps and wheel drops, the four cliffs, charging
            sources, OI mode). Off by default: without them the driver cannot see a cliff
            or a fall-back. With it, the missing switches read ``None`` (unknown) and an
            auto-resume is never allowed.

        config: all the settings above as one :class:`~hwbridge.create_oi.config.CreateOIConfig`
            (then leave the setting keywords, ``model`` included, at their defaults);
            the keywords build one otherwise. Either way it is :attr:`config`.

    Raises:
        ConfigError: bad model, mode, packet list (one without the safety packets,
            unless allowed), a list over the stream budget, or any other setting out of
            range (checked by :class:`~hwbridge.create_oi.config.CreateOIConfig`, before
            the port is touched); also both ``config`` and setting keywords.
        DeviceInitError: the robot never sent a valid frame (message says why it may be).
    """

    def __init__(
        self,
        port: SerialLike | str | PortFactory,
        model: str | oi.OIModel = "create2",
        *,
        baud: int | None = None,
        mode: str | oi.OIMode = "safe",
        packet_ids: Sequence[int] | None = None,
        stream: bool = True,
        query_rate_hz: float = 20.0,
        cmd_timeout_s: float | None = 0.5,
        auto_resume_safe: bool = False,
        wake: bool = True,
        connect_timeout_s: float = 5.0,
        retry_interval_s: float = 0.5,
        stale_after_s: float | None = None,
        mode_report_workaround: bool = False,
        checksum_includes_header: bool = True,
        c1_odometry: str = "fused",
        clock: Clock | None = None,
        owns_port: bool = False,
        reopen: PortFactory | None = None,
        auto_reconnect: bool = False,
        reconnect_backoff_s: tuple[float, float] = (0.2, 5.0),
        verify_commands: bool = True,
        max_command_resends: int = 3,
        allow_missing_safety_packets: bool = False,
        config: CreateOIConfig | None = None,
    ) -> None:
        settings = CreateOIConfig(
            model=model,
            baud=baud,
            mode=mode,
            packet_ids=packet_ids,
            stream=stream,
            query_rate_hz=query_rate_hz,
            cmd_timeout_s=cmd_timeout_s,
            auto_resume_safe=auto_resume_safe,
            wake=wake,
            connect_timeout_s=connect_timeout_s,
            retry_interval_s=retry_interval_s,
            stale_after_s=stale_after_s,
            mode_report_workaround=mode_report_workaround,
            checksum_includes_header=checksum_includes_header,
            c1_odometry=c1_odometry,
            auto_reconnect=auto_reconnect,
            reconnect_backoff_s=reconnect_backoff_s,
            verify_commands=verify_commands,
            max_command_resends=max_command_resends,
            allow_missing_safety_packets=allow_missing_safety_packets,
        )
        if config is None:
            config = settings
        elif settings != _DEFAULT_CONFIG:
            raise ConfigError(
                "pass the settings either as config=CreateOIConfig(...) or as keywords, "
                "not both (use dataclasses.replace(config, ...) to change one)"
            )
        #: The settings in use (frozen, validated).
        self.config: CreateOIConfig = config
        self._closed = False
        self._close_lock = threading.Lock()
        self._stop = threading.Event()
        self._reader: threading.Thread | None = None
        self._watchdog: threading.Thread | None = None
        self._supervisor: threading.Thread | None = None
        self._owns_port = owns_port
        self._reopen = reopen
        self._configure_link(config)
        self._port: SerialLike = self._resolve_port(port, config.oi_model, config.baud_bit_s)
        self._wake_on_connect = config.wake
        try:
            self._configure(config, clock)
        except BaseException:
            self._release_port()
            raise
        try:
            self._connect(config.wake)
        except BaseException:
            self._abort_connect()
            raise
        self._start_supervisor()

    # ------------------------------------------------------------------ construction --
    @classmethod
    def open(cls, url: str, model: str | oi.OIModel = "create2", **kwargs: Any) -> CreateOI:
        """Open ``url`` with ``serial.serial_for_url`` and connect; the driver owns the port
        (the same as ``CreateOI(url, ...)``); :meth:`reconnect` opens ``url`` again.

        Args:
            url: a device path (``/dev/ttyUSB0``), a pty, or ``socket://127.0.0.1:PORT``.
            model: see :class:`CreateOI`.
            **kwargs: passed to :class:`CreateOI` (``baud``, ``mode``, ...).

        Raises:
            DeviceInitError: the port cannot be opened, or the robot does not answer.
        """
        return cls(url, model, **kwargs)

    def _resolve_port(
        self, port: SerialLike | str | PortFactory, model: str | oi.OIModel, baud: int | None
    ) -> SerialLike:
        """The port to use: ``port`` itself, or opened from a URL or a factory (owned)."""
        if isinstance(port, str):
            self._reopen = self._reopen or url_opener(port, model, baud)
            self._owns_port = True
            return self._open_port(port)
        if callable(port) and not hasattr(port, "write"):
            self._reopen = self._reopen or port
            self._owns_port = True
            return self._open_port(port_name(port))
        ready: SerialLike = port  # type: ignore[assignment]
        return ready

    def _open_port(self, where: str) -> SerialLike:
        """Open a port with the factory (:attr:`_reopen`, or the old port in place)."""
        try:
            if self._reopen is not None:
                return self._reopen()
            return reopen_in_place(self._port)
        except DeviceInitError:
            raise
        except Exception as err:  # pyserial raises SerialException (an OSError), ValueError
            raise DeviceInitError(
                f"cannot open {where!r}: {err}. Check the device path (ls /dev/ttyUSB* "
                "/dev/serial/by-id/), that no other program holds it, that you may access it "
                "(the 'dialout' group), and that the robot (or emulator) is there."
            ) from err

    def _configure_link(self, config: CreateOIConfig) -> None:
        """Settings and state of the command check and the connection lifecycle."""
        self.verify_commands = config.verify_commands
        self.max_command_resends = config.max_command_resends
        self.auto_reconnect = config.auto_reconnect
        self.reconnect_backoff_s = config.reconnect_backoff_s
        # Every write, and the command state it changes, under this lock (see _write).
        self._write_lock = threading.RLock()
        self._closing = threading.Event()  # close() has begun: stop reconnecting
        self._reconnecting = False
        self._cmd_sent_mono = -math.inf  # last write of the current command (resends too)
        self._mismatches = 0
        self.command_resends = 0
        self.reconnects = 0

    def _configure(self, config: CreateOIConfig, clock: Clock | None) -> None:
        self.model = config.oi_model
        self.spec = config.spec
        self.baud = config.baud_bit_s
        self._target_mode = config.target_mode
        ids = config.packets
        self.packet_ids = ids
        self.streaming = config.stream
        #: The packets in the stream (Create 1: without 19/20, read by polling).
        self.stream_ids = config.stream_packets
        self._stream_cmd = oi.encode_stream(self.model, self.stream_ids) if self.streaming else b""
        self._query_cmd = oi.encode_query_list(self.model, ids)
        self._query_len = oi.query_list_length(self.model, ids)
        self.query_rate_hz = float(config.query_rate_hz)
        self.cmd_timeout_s = config.cmd_timeout_s
        self._connect_timeout_s = float(config.connect_timeout_s)
        self._retry_interval_s = float(config.retry_interval_s)
        self.stale_after_s = config.stale_after_resolved_s
        checksum_includes_header = config.checksum_includes_header
        self.clock: Clock = clock if clock is not None else WallClock()
        self.limits: DriveLimits = self.spec.geometry.limits
        self.port_name = port_name(self._port)

        # shared state (guarded by _state_lock unless noted)
        self._state_lock = threading.Lock()
        self._first_frame = threading.Event()
        self._sample: CreateSample | None = None
        self._error: BaseException | None = None
        self._decoder = (
            oi.StreamDecoder(
                self.model, self.stream_ids, checksum_includes_header=checksum_includes_header
            )
            if self.streaming
            else None
        )
        self._da_poll = (
            DistanceAnglePoll(
                self.model,
                self.stream_ids,
                checksum_includes_header=checksum_includes_header,
                start_s=time.monotonic(),
            )
            if self.stream_ids != ids
            else None
        )
        self._da_wheels = (0, 0)  # the wheel command when the last query was sent
        # the command integrated over host time since the last query (mm/s * s), and when
        # and what the reader last saw
        self._da_integral = (0.0, 0.0)
        # the same over the periods of queries sent whose reply is not folded in yet
        self._da_pending = (0.0, 0.0)
        self._da_seen: tuple[float | None, tuple[int, int]] = (None, (0, 0))
        # (host time, good frames) at the first and the newest read that decoded frames
        self._da_rate_first: tuple[float, int] | None = None
        self._da_rate_last: tuple[float, int] | None = None
        # stream frame periods seen: good frames plus the frames estimated lost before
        # them (from skipped bytes), for the robot's clock rate
        self._frame_slots = 0
        # host time (monotonic) the stream last showed damage, for the Create 1
        # Distance/Angle replies (no checksum): see OIOdometry.update(line_damaged=)
        self._line_damage_s: float | None = None
        self._good = 0
        self._corrupt = 0
        self._skipped = 0
        self._bytes_in = 0
        # the reader thread's CPU time, read on demand (not a clock read per frame)
        self._reader_cpu = ThreadCpuClock()
        # odometry (pure; updated by the reader, every access under _state_lock)
        self._has_encoders = self.spec.has_encoders
        self._odom = OIOdometry(
            self.model,
            c1_odometry=config.c1_odometry,
            wheelbase_m=self.spec.wheelbase_m,
            max_wheel_m_s=self.limits.max_wheel_m_s,
            label=self.port_name,
        )
        # command state
        self._cmd = Twist()
        self._cmd_wheels = (0, 0)
        self._last_cmd_mono = time.monotonic()
        self._clamp_logged = False
        self.watchdog_stops = 0
        # modes (pure; every access under _state_lock; its pending window on time.monotonic)
        self._modes = ModeTracker(
            self._target_mode,
            wheelbase_m=self.spec.wheelbase_m,
            robot_radius_m=self.spec.geometry.robot_radius_m,
            model=self.model,
            auto_resume=config.auto_resume_safe,
            mode_report_workaround=config.mode_report_workaround,
            frame_period_s=0.015 if self.streaming else 1.0 / self.query_rate_hz,
        )
        # LEDs and songs
        self._led_on: frozenset[str] = frozenset()
        self._led_color = 0
        self._led_intensity = 0
        self._led_sent = False
        self._play_pending: int | None = None
        self._play_sent_mono = -math.inf
        self._play_until_mono = -math.inf

    # ---------------------------------------------------------------------- connect --
    def _connect(self, wake: bool) -> None:
        port = self._port
        self._prepare_port()
        if wake:
            self._wake()
        with contextlib.suppress(OSError, AttributeError):
            port.reset_input_buffer()  # stale bytes, e.g. a reset banner
        loop = self._reader_loop_stream if self.streaming else self._reader_loop_query
        self._reader = threading.Thread(
            target=loop, name=f"CreateOI-reader[{self.port_name}]", daemon=True
        )
        self._reader.start()
        t_start = time.monotonic()
        deadline = t_start + self._connect_timeout_s
        attempts = 0
        while True:
            attempts += 1
            try:
                self._send_startup()
            except DeviceIOError as err:
                raise self._init_error(
                    attempts, t_start, f"writing to the port failed: {err}"
                ) from err
            wait = min(self._retry_interval_s, max(0.0, deadline - time.monotonic()))
            if self._first_frame.wait(wait):
                break
            if self._closing.is_set():
                raise LifecycleError(f"close() was called while connecting to {self.port_name}")
            if self._error is not None:
                raise self._init_error(attempts, t_start, f"reading failed: {self._error}")
            if time.monotonic() >= deadline:
                raise self._init_error(attempts, t_start, None)
            _log.info(
                "%s: no valid frame yet from the %s on %s (attempt %d); re-sending Start",
                self.port_name,
                self.model.value,
                self.port_name,
                attempts,
            )
        self._confirm_mode(deadline=time.monotonic() + max(0.5, self._retry_interval_s))
        if self.cmd_timeout_s is not None:
            self._watchdog = threading.Thread(
                target=self._watchdog_loop, name=f"CreateOI-watchdog[{self.port_name}]", daemon=True
            )
            self._watchdog.start()
        _log.info(
            "connected to the %s on %s at %d baud (mode %s, %s)",
            self.model.value,
            self.port_name,
            self.baud,
            self.mode,
            "streaming" if self.streaming else f"polling at {self.query_rate_hz:g} Hz",
        )

    def _prepare_port(self) -> None:
        port: Any = self._port
        timeout = getattr(port, "timeout", None)
        if timeout is None or timeout > READ_TIMEOUT_S:
            port.timeout = READ_TIMEOUT_S
        if hasattr(port, "write_timeout") and port.write_timeout is None:
            port.write_timeout = WRITE_TIMEOUT_S
        if hasattr(port, "baudrate") and port.baudrate != self.baud:
            _log.info("%s: setting the port to %d baud", self.port_name, self.baud)
            try:
                port.baudrate = self.baud
            except (OSError, ValueError) as err:
                raise DeviceInitError(
                    f"cannot set {self.port_name} to {self.baud} baud: {err}"
                ) from err

    def _wake(self) -> None:
        """One BRC low pulse via RTS (and DTR): wakes a sleeping robot (C2 p.4)."""
        port: Any = self._port
        if self.port_name.startswith(("socket://", "loop://")):
            _log.debug("%s: no modem lines on this transport; wake pulse skipped", self.port_name)
            return
        try:
            # RTS#/DTR# on a USB-serial adapter are active low: asserting pulls BRC low.
            port.rts = True
            port.dtr = True
            time.sleep(_WAKE_PULSE_S)
            port.rts = False
            port.dtr = False
        except (OSError, AttributeError, ValueError) as err:
            _log.info(
                "%s: cannot pulse BRC through RTS/DTR (%s); continuing without a wake pulse",
                self.port_name,
                err,
            )
            return
        time.sleep(_WAKE_SETTLE_S)

    def _send_startup(self) -> None:
        """Start, the mode command, LEDs, and Stream (or nothing for polling)."""
        out = bytearray(oi.encode_start())
        out += self._mode_command(self._target_mode)
        if self._stream_cmd:
            out += self._stream_cmd
        self._write(bytes(out))
        self._mark_mode_pending()

    def _mode_command(self, mode: oi.OIMode) -> bytes:
        if mode is oi.OIMode.SAFE:
            return oi.encode_safe()
        if mode is oi.OIMode.FULL:
            return oi.encode_full()
        return b""  # Passive: Start already put it there

    def _confirm_mode(self, deadline: float) -> None:
        """Wait until packet 35 shows the configured mode; warn (not fail) if it never does."""
        if 35 not in self.packet_ids:
            return  # no mode reports: nothing to confirm (the tracker sees none either)
        resent = False
        while time.monotonic() < deadline:
            with self._state_lock:
                pending = self._modes.pending
                fallback = self._modes.in_fallback
            if not pending and not fallback:
                return
            if fallback and not resent:
                resent = True
                self._write(self._mode_command(self._target_mode))
                self._resend_leds()
                self._mark_mode_pending()
            time.sleep(0.01)
        sample = self._sample
        _log.warning(
            "%s: the %s reports mode %s, not %s, after connecting (%s); sensors work, "
            "driving raises SafetyStop until resume()",
            self.port_name,
            self.model.value,
            None if sample is None else sample.mode,
            self._target_mode.name,
            self.last_fallback.reason if self.last_fallback else "no reason visible",
        )

    def _init_error(self, attempts: int, t_start: float, detail: str | None) -> DeviceInitError:
        elapsed = time.monotonic() - t_start
        with self._state_lock:
            nbytes, corrupt = self._bytes_in, self._corrupt
        if detail is None:
            default = self.spec.default_baud
            baud_hint = (
                f"the wrong baud rate (a {self.model.value} talks at {default} after power-on "
                "and ignores what it cannot decode; one forced to 19200 by BRC pulses or the "
                "buttons stays there until it loses power)"
                if self.baud == default
                else f"the wrong baud rate ({self.baud} asked for; a {self.model.value} talks "
                f"at {default} after power-on)"
            )
            if nbytes == 0:
                detail = "nothing at all was received"
                causes = (
                    "the robot is off or asleep (press Power/Clean; a BRC pulse wakes a "
                    "Create 2 only through a cable that wires BRC to RTS), the cable is not "
                    f"plugged into the robot, the port is not the robot's, or {baud_hint}"
                )
            else:
                detail = (
                    f"{nbytes} bytes were received but no valid frame ({corrupt} corrupt frames)"
                )
                causes = (
                    "the wrong model (create1 and create2 have different packets, so the "
                    f"stream does not match the request), {baud_hint}, or line noise"
                )
            text = f"{detail}. Likely causes: {causes}"
        else:
            text = detail
        return DeviceInitError(
            f"the {self.model.value} on {self.port_name} at {self.baud} baud did not answer "
            f"with a valid OI {'stream frame' if self.streaming else 'query reply'} within "
            f"{elapsed:.1f} s ({attempts} attempts of Start+{self._target_mode.name.title()}"
            f"{'+Stream' if self.streaming else ''}): {text}."
        )

    def _abort_connect(self) -> None:
        self._stop.set()
        for thread in (self._watchdog, self._reader):
            if thread is not None and thread.is_alive():
                thread.join(timeout=2.0)
        with contextlib.suppress(HwBridgeError, OSError):
            if self._bytes_in:
                self._write(oi.encode_pause_resume(False) + oi.encode_start())
        self._closed = True
        self._release_port()

    def _on_link_lost(self) -> None:
        """Reader thread, after a read failure: try to stop the wheels anyway (a link
        whose receive side failed may still carry this); failures are ignored."""
        if self._closed:
            return
        with contextlib.suppress(HwBridgeError):
            self._send_zero()

    def _release_port(self) -> None:
        if self._owns_port:
            with contextlib.suppress(Exception):
                self._port.close()

    # ----------------------------------------------------------------------- writing --
    def _write(self, data: bytes, *, closing: bool = False) -> None:
        """Write ``data`` under the write lock; failures become a stored DeviceIOError.

        The write lock is re-entrant: a caller that holds it across a write and the state
        update the write stands for (:meth:`_send_drive`) makes the two one step. After
        :meth:`close` has begun, only its own writes (``closing=True``) go out; every
        other write raises :class:`LifecycleError` (decided under the lock, so a command
        that passed :meth:`_check` before ``close()`` is refused, not sent after it).
        """
        if not data:
            return
        with self._write_lock:
            if self._closed and not closing:
                raise LifecycleError(
                    f"the CreateOI driver on {self.port_name} is closed; nothing is sent"
                )
            self._write_port(data)

    def _write_port(self, data: bytes) -> None:
        try:
            write_all(self._port, data)
        except Exception as err:
            timeout = "timeout" in type(err).__name__.lower() or isinstance(err, TimeoutError)
            cls = DeviceTimeout if timeout else DeviceIOError
            wrapped = cls(
                f"writing to the {self.model.value} on {self.port_name} failed: {err!r}"
                + (" (the robot side stopped reading)" if timeout else " (disconnected?)")
            )
            wrapped.__cause__ = err
            self._store_error(wrapped)
            raise wrapped from err

    def _store_error(self, err: BaseException) -> None:
        if self._closed and isinstance(err, LifecycleError):
            return  # a thread's write refused during close(): not a link failure
        with self._state_lock:
            if self._error is None:
                self._error = err
                _log.error("%s: %s", self.port_name, err)

    def _check(self) -> None:
        """Raise for a closed driver, a reconnect under way or a stored link error."""
        if self._closed:
            raise LifecycleError(f"the CreateOI driver on {self.port_name} is closed")
        if self._reconnecting:
            raise DeviceIOError(f"reconnecting to the {self.model.value} on {self.port_name}")
        err = self._error
        if err is not None:
            raise DeviceIOError(f"the {self.model.value} link failed earlier: {err}") from err

    # ----------------------------------------------------------------------- reading --
    # the reader thread: its loops, the Create 1 Distance/Angle reads beside the stream,
    # folding frames into the published state (defined in :mod:`.driver_reader`)
    _stream_reader = driver_reader.stream_reader
    _reader_loop_stream = driver_reader.reader_loop_stream
    _reader_loop_query = driver_reader.reader_loop_query
    _take_da_replies = driver_reader.take_da_replies
    _send_da_query = driver_reader.send_da_query
    _pose_ahead = driver_reader.pose_ahead
    _robot_rate = driver_reader.robot_rate
    _on_da_reply = driver_reader.on_da_reply
    _decode_query = driver_reader.decode_query
    _on_frame = driver_reader.on_frame
    _frame_sensors = driver_reader.frame_sensors

    # ------------------------------------------------------------------------ modes --
    def _mark_mode_pending(self) -> None:
        """The target mode was just sent: start the tracker's pending window."""
        with self._state_lock:
            self._modes.requested(self._target_mode, time.monotonic())

    def _log_fallback(self, event: FallbackEvent) -> None:
        reported = event.reported
        _log.warning(
            "%s: the %s left %s mode for %s (reason: %s); it has stopped its motors. %s",
            self.port_name,
            self.model.value,
            event.expected.name,
            reported.name if isinstance(reported, oi.OIMode) else reported,
            event.reason,
            "It will re-enter the mode when the cause is gone (auto_resume_safe)."
            if self.auto_resume_safe
            else "Driving raises SafetyStop until resume() is called.",
        )

    @property
    def mode(self) -> oi.OIMode | int | None:
        """The OI mode the robot last reported (packet 35), ``None`` before any report."""
        sample = self._sample
        return None if sample is None else sample.mode

    @property
    def target_mode(self) -> oi.OIMode:
        """The mode the driver puts the robot in (``mode`` argument)."""
        return self._target_mode

    @property
    def in_fallback(self) -> bool:
        """True between an unrequested drop to Passive and the next :meth:`resume`."""
        return self._modes.in_fallback

    @property
    def fallbacks(self) -> int:
        """Safety fall-backs detected since connect."""
        return self._modes.fallbacks

    @property
    def last_fallback(self) -> FallbackEvent | None:
        """The newest safety fall-back, ``None`` before the first (kept after resume)."""
        return self._modes.last_fallback

    @property
    def auto_resume_safe(self) -> bool:
        """Re-enter the configured mode by itself after a fall-back once it is safe to
        (the constructor argument; may be changed at any time)."""
        return self._modes.auto_resume

    @auto_resume_safe.setter
    def auto_resume_safe(self, value: bool) -> None:
        with self._state_lock:
            self._modes.auto_resume = bool(value)

    def resume(self) -> None:
        """Re-send the configured mode (and the LED state) after a safety fall-back.

        If the cause is still there (e.g. a wheel still dropped) the robot falls back
        again; that shows as a new :class:`FallbackEvent`. Does not wait for the robot.
        """
        self._check()
        self._write(self._mode_command(self._target_mode))
        self._resend_leds()
        with self._state_lock:
            self._modes.resume(time.monotonic())
        _log.info("%s: re-entering %s mode", self.port_name, self._target_mode.name)

    # ---------------------------------------------------------------------- driving --
    def set_velocity(self, v_m_s: float, w_rad_s: float) -> Twist:
        """Drive at forward speed ``v_m_s`` (m/s) and yaw rate ``w_rad_s`` (rad/s, CCW +).

        The command is clamped to :attr:`limits` keeping the turn radius (the first clamp
        is logged), rounded to whole mm/s per wheel, and sent as Drive Direct. It holds
        until the next command, :meth:`stop`, or the watchdog (``cmd_timeout_s``).

        Returns:
            The twist actually commanded (after clamping and rounding).

        Raises:
            InvalidCommand: a non-finite value.
            SafetyStop: a non-zero command after a safety fall-back (see module docstring).
            LifecycleError: the driver is closed, or configured for Passive mode.
            DeviceIOError: the link failed (now or earlier).
        """
        self._check()
        v, w = clamp_twist(float(v_m_s), float(w_rad_s), self.limits)
        if (v, w) != (v_m_s, w_rad_s) and not self._clamp_logged:
            self._clamp_logged = True
            _log.warning(
                "%s: clamped (v=%.3f m/s, w=%.3f rad/s) to (%.3f, %.3f) (limits: %s); logged once",
                self.port_name,
                v_m_s,
                w_rad_s,
                v,
                w,
                self.limits,
            )
        half = 0.5 * self.spec.wheelbase_m
        lim = self.spec.max_wheel_mm_s
        left = max(-lim, min(lim, round((v - w * half) * 1000.0)))
        right = max(-lim, min(lim, round((v + w * half) * 1000.0)))
        moving = (left, right) != (0, 0)
        if moving and self._target_mode is oi.OIMode.PASSIVE:
            raise LifecycleError(
                "the driver runs the OI in Passive mode (mode='passive'), where the robot "
                "ignores drive commands; open it with mode='safe' or 'full' to drive"
            )
        with self._state_lock:
            decision = self._modes.command_allowed(left, right)
            event = self._modes.last_fallback
            auto = self._modes.auto_resume
        if decision == "resume_first":
            self.resume()
        elif decision == "refuse":
            assert event is not None
            raise SafetyStop(
                f"the {self.model.value} fell back from {event.expected.name} to Passive "
                f"at t={event.stamp_s:.2f} s (reason: {event.reason}) and stopped; call "
                "resume() once it is safe"
                + (" (auto_resume_safe waits for the cause to clear)" if auto else ""),
                event,
            )
        return self._send_drive(left, right)

    def stop(self) -> None:
        """Stop the wheels now (a zero Drive Direct). Accepted in every mode."""
        self._check()
        self._send_zero()

    # Drive Direct writes, the watchdog and the command check (defined in
    # :mod:`.driver_commands`)
    _send_zero = driver_commands.send_zero
    _send_drive = driver_commands.send_drive
    _watchdog_loop = driver_commands.watchdog_loop
    _watchdog_check = driver_commands.watchdog_check
    _verify_command = driver_commands.verify_command
    _command_fault = driver_commands.command_fault

    @property
    def commanded(self) -> Twist:
        """The twist last sent (zero after stop, the watchdog or a fall-back)."""
        return self._cmd

    @property
    def commanded_wheels_mm_s(self) -> tuple[int, int]:
        """(left, right) wheel speeds of the Drive Direct last sent, mm/s (zero after
        stop, the watchdog, a fall-back or a lost link)."""
        with self._state_lock:
            return self._cmd_wheels

    # ---------------------------------------------------------------------- sensors --
    def latest(self) -> CreateSample | None:
        """The newest sample, ``None`` before the first frame (never after connect).

        Raises:
            DeviceIOError: the reader failed (disconnect, read error); LifecycleError: closed.
        """
        self._check()
        return self._sample

    def sample(self) -> CreateSample:
        """Like :meth:`latest` but never ``None`` (connect waits for a first frame)."""
        sample = self.latest()
        if sample is None:  # pragma: no cover - connect guarantees a frame
            raise DeviceTimeout(f"no frame from the {self.model.value} on {self.port_name} yet")
        return sample

    def odometry(self) -> Odometry:
        """Dead-reckoned pose and measured twist, stamped with the frame's receive time."""
        sample = self.sample()
        return Odometry(sample.stamp_s, sample.pose, sample.twist)

    def reset_odometry(self) -> None:
        """Restart odometry at the origin from the next frame on."""
        self._check()
        with self._state_lock:
            self._odom.reset()

    @property
    def c1_odometry(self) -> str:
        """Create 1 odometry mode: ``"fused"`` or ``"reported"`` (the constructor argument)."""
        return self._odom.c1_odometry

    @property
    def filled_frames(self) -> int:
        """Create 1 frames lost on the line whose motion odometry filled in."""
        with self._state_lock:
            return self._odom.filled_frames

    @property
    def implausible_frames(self) -> int:
        """Frames whose odometry was impossible for the robot and was not integrated."""
        with self._state_lock:
            return self._odom.implausible_frames

    @property
    def counters(self) -> dict[str, int]:
        """Good and corrupt frames, skipped bytes, bytes received, fall-backs, watchdog
        stops, Create 1 frames filled in by odometry, frames whose odometry was
        implausible (damage that passed the checksum; see
        :meth:`OIOdometry.update <hwbridge.create_oi.odometry.OIOdometry.update>`),
        Create 1 readings kept at zero as a stall, and Create 1 Distance/Angle reads
        beside the stream (``c1_reads``) and those lost (``c1_reads_lost``)."""
        poll = self._da_poll
        with self._state_lock:
            odom = self._odom.counters
            return {
                "good_frames": self._good,
                "corrupt_frames": self._corrupt,
                "skipped_bytes": self._skipped,
                "bytes_in": self._bytes_in,
                "fallbacks": self._modes.fallbacks,
                "watchdog_stops": self.watchdog_stops,
                "filled_frames": odom["filled_frames"],
                "implausible_frames": odom["implausible_frames"],
                "command_resends": self.command_resends,
                "reconnects": self.reconnects,
                "stalled_readings": odom["stalled_readings"],
                "c1_reads": 0 if poll is None else poll.replies,
                "c1_reads_lost": 0 if poll is None else poll.lost_replies,
            }

    @property
    def reader_cpu_s(self) -> float:
        """CPU time used by the current reader thread so far, seconds (its thread CPU
        clock, as ``time.thread_time`` reads it, asked for now)."""
        return self._reader_cpu.seconds

    @property
    def error(self) -> BaseException | None:
        """The stored reader/writer error, if any."""
        return self._error

    def health(self) -> Health:
        """``faulted`` after a link error, ``stale`` when the newest frame is older than
        ``stale_after_s``, else ``ok``; never raises."""
        counters = self.counters
        err = self._error
        if err is None and self._reconnecting:
            err = DeviceIOError(f"reconnecting to the {self.model.value} on {self.port_name}")
        if err is not None:
            return Health(HealthStatus.FAULTED, error=err, counters=counters)
        if self._closed:
            return Health.closed(counters)
        sample = self._sample
        return Health.by_age(
            None if sample is None else sample.stamp_s,
            self.clock.now(),
            self.stale_after_s,
            counters,
        )

    # ------------------------------------------------------------------------- LEDs --
    def set_leds(
        self, on: Iterable[str] = (), power_color: int = 0, power_intensity: int = 0
    ) -> None:
        """Set the model's bit LEDs (names in ``protocol.LED_BITS[model]``) and the power LED.

        Args:
            on: the bit LEDs to light; the others go off.
            power_color: 0 green .. 255 red.
            power_intensity: 0 off .. 255 full.

        Raises:
            InvalidCommand: unknown LED name, colour/intensity outside 0..255 (nothing sent).
        """
        self._check()
        names = frozenset(on)
        cmd = oi.encode_leds(self.model, names, power_color, power_intensity)
        with self._state_lock:
            self._led_on, self._led_color, self._led_intensity = (
                names,
                power_color,
                power_intensity,
            )
            self._led_sent = True
        self._write(cmd)

    @property
    def leds(self) -> tuple[frozenset[str], int, int]:
        """The LED state last set: (bit LEDs on, power colour, power intensity)."""
        with self._state_lock:
            return self._led_on, self._led_color, self._led_intensity

    def _resend_leds(self) -> None:
        with self._state_lock:
            if not self._led_sent:
                return
            state = (self._led_on, self._led_color, self._led_intensity)
        self._write(oi.encode_leds(self.model, state[0], state[1], state[2]))

    # ------------------------------------------------------------------------ songs --
    def define_song(self, slot: int, notes: Sequence[tuple[int, int]]) -> None:
        """Store ``notes`` ((MIDI 31..127 or 0 for a rest, duration in 1/64 s)) in ``slot``.

        Raises:
            InvalidCommand: bad slot, too many notes, notes/durations out of range
                (validated by the protocol encoder; nothing is sent then).
        """
        self._check()
        self._write(oi.encode_song(self.model, slot, notes))

    def play_song(self, slot: int, duration_s: float = 0.0) -> None:
        """Play the song in ``slot``.

        Create 1 ignores Play while a song is playing, and Create 2 needs a gap between
        songs; a Play asked for while one plays is therefore held and sent by the reader as
        soon as packet 37 shows the robot silent (the latest request wins).

        Args:
            slot: the song slot.
            duration_s: the song's length, seconds, if known; :meth:`song_playing` reports
                True for at least this long (packet 37 lags by a frame or two).

        Raises:
            InvalidCommand: bad slot (nothing sent).
        """
        self._check()
        cmd = oi.encode_play(self.model, slot)
        with self._state_lock:
            busy = self._song_busy_locked()
            if busy:
                self._play_pending = slot
                self._play_until_mono = max(self._play_until_mono, time.monotonic()) + duration_s
        if not busy:
            self._send_play(cmd, duration_s)

    @property
    def pending_play(self) -> int | None:
        """The slot of a Play held until the current song ends, if any."""
        return self._play_pending

    def _send_play(self, cmd: bytes, duration_s: float) -> None:
        self._write(cmd)
        now = time.monotonic()
        with self._state_lock:
            self._play_sent_mono = now
            self._play_until_mono = now + duration_s

    def _song_busy_locked(self) -> bool:
        now = time.monotonic()
        if self._play_pending is not None or now - self._play_sent_mono < _PLAY_GRACE_S:
            return True
        sample = self._sample
        return bool(sample is not None and sample.sensors.song_playing)

    def song_playing(self) -> bool:
        """True while a song plays or waits to be played (packet 37, plus the Play
        request's grace period and the known duration)."""
        self._check()
        with self._state_lock:
            if self._song_busy_locked():
                return True
            return time.monotonic() < self._play_until_mono

    def _service_song(self, sample: CreateSample) -> None:
        """Reader thread: send a held Play once the robot is silent."""
        with self._state_lock:
            slot = self._play_pending
            if slot is None or time.monotonic() - self._play_sent_mono < _PLAY_GRACE_S:
                return
            if sample.sensors.song_playing:
                return
            self._play_pending = None
            remaining = max(0.0, self._play_until_mono - time.monotonic())
        self._send_play(oi.encode_play(self.model, slot), remaining)

    # -------------------------------------------------------------------- reconnect --
    def reconnect(self) -> None:
        """Open the port again and run the connect sequence: after the device went away
        (USB unplugged, emulator restarted, a command fault) or at any time.

        Stops the driver's threads, closes the old port, opens it again (a URL or device
        path is opened again, a :data:`PortFactory` is called again, a ready pyserial
        port object is re-opened in place), then Start, the configured mode, the LED
        state and the stream, exactly as at construction, and a zero Drive Direct. The
        stored link error is cleared only when this succeeds; calls made meanwhile raise
        :class:`~hwbridge.errors.DeviceIOError`. A safety fall-back in effect ends (the
        mode is re-sent, as :meth:`resume` does; a cause still there shows again).
        Odometry keeps its pose and re-baselines on the first new frame: motion while
        the link was down is not in it.

        Raises:
            LifecycleError: the driver is closed (or is closed meanwhile).
            DeviceInitError: the port cannot be opened or the robot does not answer; the
                driver stays disconnected and may be reconnected again.
        """
        with self._close_lock:
            if self._closed:
                raise LifecycleError(f"the CreateOI driver on {self.port_name} is closed")
            self._reconnecting = True
            try:
                self._reconnect_locked()
            except BaseException as err:
                self._stop.set()
                self._join_threads(supervisor=False)
                if not isinstance(err, LifecycleError):
                    with self._state_lock:
                        self._error = None  # the new cause replaces the old one
                    self._store_error(err)
                raise
            finally:
                self._reconnecting = False
            self.reconnects += 1
        _log.info("%s: reconnected to the %s", self.port_name, self.model.value)

    def _reconnect_locked(self) -> None:
        self._stop.set()
        if not self._join_threads(supervisor=False):
            raise DeviceIOError(
                f"cannot reconnect {self.port_name}: a driver thread did not stop (the port "
                "ignores its read timeout)"
            )
        old = self._port
        if self._reopen is not None or self._owns_port:
            with contextlib.suppress(Exception):
                old.close()
        self._port = self._open_port(self.port_name)
        if self._reopen is not None:
            self._owns_port = True  # a port the driver opened is the driver's to close
        self.port_name = port_name(self._port)  # a factory may find it elsewhere
        self._reset_link_state()
        self._connect(self._wake_on_connect)  # starts the reader and the watchdog
        self._send_zero()
        self._resend_leds()

    def _reset_link_state(self) -> None:
        """What a new connection starts from (threads stopped, new port open)."""
        self._stop = threading.Event()
        self._first_frame.clear()
        with self._state_lock:
            self._error = None
            self._cmd = Twist()
            self._cmd_wheels = (0, 0)
            self._mismatches = 0
            self._play_pending = None
            self._odom.rebaseline()
            if self._modes.in_fallback:
                self._modes.resume(time.monotonic())

    def _start_supervisor(self) -> None:
        if self.auto_reconnect and self._supervisor is None:
            self._supervisor = threading.Thread(
                target=self._supervise, name=f"CreateOI-reconnect[{self.port_name}]", daemon=True
            )
            self._supervisor.start()

    def _supervise(self) -> None:
        """Automatic reconnect: after a link error, retry with exponential back-off."""
        first, longest = self.reconnect_backoff_s
        delay = first
        while not self._closing.wait(min(0.05, first)):
            err = self._error
            if err is None or self._reconnecting:
                delay = first
                continue
            _log.warning("%s: link lost (%s); reconnecting in %.1f s", self.port_name, err, delay)
            if self._closing.wait(delay):
                return
            try:
                self.reconnect()
            except LifecycleError:
                return  # closed
            except HwBridgeError as again:
                _log.info("%s: reconnect failed: %s", self.port_name, again)
                delay = min(longest, 2.0 * delay)
                continue
            delay = first

    # ---------------------------------------------------------------------- closing --
    def close(self) -> None:
        """Stop the motors, stop the stream, leave the OI in Passive, release everything.

        Idempotent; works after link errors (failing writes are logged, not raised).
        """
        self._closing.set()  # an automatic reconnect in progress gives up
        with self._close_lock:
            if self._closed:
                return
            with self._write_lock:  # no command, watchdog or reader write between these
                self._closed = True
                self._stop.set()
                self._send_final_commands()
        self._join_threads()
        self._release_port()
        _log.info("closed the %s on %s", self.model.value, self.port_name)

    def _send_final_commands(self) -> None:
        """Zero drive, stream pause, Start (Passive); called by close() under the lock."""
        for what, data in (
            ("zero drive", oi.encode_drive_direct(left_mm_s=0, right_mm_s=0)),
            ("stream pause", oi.encode_pause_resume(False) if self.streaming else b""),
            ("Start (Passive)", oi.encode_start()),
        ):
            failed_before = self._error is not None
            try:
                self._write(data, closing=True)
            except HwBridgeError as err:
                log = _log.debug if failed_before else _log.warning
                log("%s: sending %s on close failed: %s", self.port_name, what, err)
        with self._state_lock:
            self._cmd = Twist()
            self._cmd_wheels = (0, 0)

    def _join_threads(self, *, supervisor: bool = True) -> bool:
        """Join the driver's threads (``_stop`` must be set, and ``_closing`` for the
        reconnect supervisor); False if one did not stop."""
        ok = True
        me = threading.current_thread()
        threads = (self._supervisor if supervisor else None, self._watchdog, self._reader)
        for thread in threads:
            if thread is None or thread is me:
                continue
            thread.join(timeout=_JOIN_TIMEOUT_S)
            if thread.is_alive():  # pragma: no cover - a port ignoring its timeout
                _log.warning("%s: the thread %s did not stop", self.port_name, thread.name)
                ok = False
        return ok

    @property
    def closed(self) -> bool:
        """True after :meth:`close`."""
        return self._closed

    def __enter__(self) -> CreateOI:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()

    def __repr__(self) -> str:
        return (
            f"CreateOI({self.port_name!r}, {self.model.value}, baud={self.baud}, "
            f"mode={self.mode}, closed={self._closed})"
        )
