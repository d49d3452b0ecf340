"""Dead reckoning for the iRobot Create 1 / Create 2 from decoded OI frames (pure logic).

:class:`OIOdometry` turns one decoded frame at a time
(:class:`~hwbridge.create_oi.protocol.SensorData`, the frame's receive stamp, the number
of frames lost on the line just before it, and the robot time the frame covers) into a
pose (REP-103: x forward, y left, theta CCW, metres and radians), the cumulative wheel
travel and a measured body twist. It has no threads, no I/O and no lock: one caller owns
an instance (the :class:`~hwbridge.create_oi.driver.CreateOI` reader, under the driver's
state lock), and tests drive it frame by frame.

* **Create 2**: from the wheel encoders (packets 43/44; 16-bit wrap handled by
  :func:`~hwbridge.create_oi.protocol.encoder_delta`). The counts are cumulative, so a
  lost frame loses nothing. The Distance/Angle packets are wrong on older firmware and
  are not used.
* **Create 1**: from Distance/Angle (19/20), which are "since the last read" in whole
  millimetres and whole degrees. ``c1_odometry="reported"`` integrates them as they are;
  ``"fused"`` refines each reading with the requested wheel speeds (41/42, see
  :meth:`OIOdometry._fuse_c1`). The robot reset its accumulators for frames lost on the
  line too; those are filled in with the mean of the increments on either side of the gap.
* **Implausible frames**: the OI's 8-bit checksum lets about 1 in 256 frames damaged in two
  or more bytes through. A frame whose travel is more than twice what the fastest wheel
  could make in the time it covers (plus slack) is not integrated.
"""

from __future__ import annotations

import logging
import math
from collections import deque

from hwbridge.create_oi import protocol as oi
from hwbridge.errors import ConfigError, InvalidCommand
from hwbridge.types import Pose2D, Twist, arc_step

__all__ = ["C1_ODOMETRY_MODES", "POLL_PERIOD_TOLERANCE", "OIOdometry"]

_log = logging.getLogger(__name__)

#: Accepted values of ``c1_odometry``.
C1_ODOMETRY_MODES: tuple[str, ...] = ("fused", "reported")

_TWIST_WINDOW_S = 0.09  # measured twist: displacement over about six stream frames
_MAX_FILLED_FRAMES = 10  # fill at most 150 ms of lost Create 1 frames
# Plausibility: a frame may not show more than this many times the travel the fastest
# wheel could make (plus slack); more is a damaged frame that passed the checksum.
_PLAUSIBLE_FACTOR = 2.0
_PLAUSIBLE_SLACK_S = 0.05
_C1_PLAUSIBLE_SLACK_M = 0.002  # one whole-mm reading of rounding, plus margin
_C1_PLAUSIBLE_SLACK_DEG = 2.0
# Stall: once the command predicts this many whole units (mm or degrees) of motion over
# readings that are all 0, the robot is not following it (blocked, stalled, lifted): the
# readings are trusted from then on, until one is not 0. Two units: with either firmware
# behaviour a robot that moved two units cannot read 0 throughout (the remainder a
# remainder-keeping firmware carries is under one unit).
_C1_STALL_UNITS = 2.0
_ZERO_TWIST = Twist()
_new = object.__new__
#: Relative uncertainty of the period of a Create 1 reading polled beside the stream: it is
#: measured between the host's queries, and the robot reads when it processes them.
POLL_PERIOD_TOLERANCE = 0.25


def _check_frame_args(lost: int, period_s: float) -> None:
    """Raise :class:`ConfigError` for a negative ``lost`` or a bad ``period_s``."""
    if lost < 0:
        raise ConfigError(f"lost must be >= 0, got {lost!r}")
    if not (period_s >= 0.0 and math.isfinite(period_s)):
        raise ConfigError(f"period_s must be >= 0 and finite, got {period_s!r}")


def _sure(before: float, after: float) -> float:
    """The motion (whole units) a command surely caused over a period in which it went
    from ``before`` to ``after``: the smaller, none when it changed direction."""
    return min(abs(before), abs(after)) if before * after > 0.0 else 0.0


def _fuse_unit(
    reading: int,
    before: float,
    after: float,
    tolerance: float = 0.0,
    lagging_from: float | None = None,
    line_damaged: bool = False,
) -> float:
    """A whole-unit "since the last read" ``reading`` refined by the motion predicted from
    the command in force at the start (``before``) and end (``after``) of the period.

    If the robot follows its commands, the truth lies between the two predictions (the
    mean of the two when the command changed at an unknown moment of the period), and,
    with either firmware behaviour, within one unit of the reading. The estimate is that
    mean clipped to the reading's band; when the prediction range lies a unit or more
    from the reading, the robot is not following its command and the reading is kept.
    ``tolerance`` widens the range by that fraction of its size for that decision (the
    period of a polled reading is known only to the host's timing).

    ``lagging_from``: the motion the previous reading's command predicts over this
    period, given for the first steady reading after a command change. A robot does not
    take a new speed at once (it accelerates over tens of milliseconds; the PyBullet
    Create over about one 45 ms read), and a polled reading's period is offset from the
    host's by up to one 15 ms sensor refresh, so the first reading after a speed-up may
    show a unit or two less than the new command: 0 or 1 where 3 degrees were
    commanded, the rest showing in the reads that follow, which the command's motion
    clips. Such a reading (between the old and the new command's motion, the robot
    speeding up) is a robot following its command late, not one that is blocked: the
    estimate is the new command's motion clipped to a band half a unit wider (halfway
    between no lag and a refresh of lag: measured on the HIL square, one unit wider
    over-reported 2.4 degrees over four turns, none under-reported 4-9).
    Kept raw, it lost over a degree at the start of every turn of a HIL square. A robot
    slowing down is judged as before (the old command's motion is no estimate), and one
    blocked from the start reads 0 twice and is stalled before it gets here.

    ``line_damaged``: the line has shown damage just now (see :meth:`OIOdometry.update`).
    A Distance/Angle reply has no checksum, so a damaged byte passes whenever the value
    stays under the plausibility limit; a non-zero reading that disagrees with the
    command is then taken as damaged and the command's motion is the estimate (a zero
    reading keeps the stall rule: a blocked robot must not drift while the line is bad).
    """
    lo, hi = min(before, after), max(before, after)
    slack = tolerance * max(abs(lo), abs(hi))
    band = 1.0 - 1e-9
    if lo - slack >= reading + 1.0 or hi + slack <= reading - 1.0:
        mean = 0.5 * (lo + hi)
        if (
            lagging_from is None
            or abs(lagging_from) >= abs(mean)
            or min(lo, lagging_from) >= reading + 1.0
            or max(hi, lagging_from) <= reading - 1.0
        ):
            if line_damaged and reading != 0:
                return mean
            return float(reading)
        band += 0.5  # following late: the rest of its motion shows in the next reads
    return min(max(0.5 * (lo + hi), reading - band), reading + band)


class OIOdometry:
    """Dead reckoning of one Create from its decoded frames (see the module docstring).

    Not thread-safe: one caller owns it (the driver calls it under its state lock).

    Args:
        model: ``"create1"``/``"create2"`` or an :class:`~hwbridge.create_oi.protocol.OIModel`.
        c1_odometry: Create 1 only: ``"fused"`` (default) or ``"reported"``.
        wheelbase_m: distance between the wheel contact points, m (default: the model's).
        max_wheel_m_s: the fastest wheel speed, m/s, for the plausibility check (default:
            the model's largest accepted wheel speed).
        label: prefix of log messages (the driver passes its port name).

    Raises:
        InvalidCommand: an unknown model or ``c1_odometry``, or a wheelbase / wheel speed
            that is not positive and finite.
    """

    def __init__(
        self,
        model: str | oi.OIModel,
        *,
        c1_odometry: str = "fused",
        wheelbase_m: float | None = None,
        max_wheel_m_s: float | None = None,
        label: str = "odometry",
    ) -> None:
        self.model = oi.OIModel.parse(model)
        spec = oi.model_spec(self.model)
        if c1_odometry not in C1_ODOMETRY_MODES:
            raise InvalidCommand(f"c1_odometry must be 'fused' or 'reported', got {c1_odometry!r}")
        base = spec.wheelbase_m if wheelbase_m is None else float(wheelbase_m)
        max_wheel = spec.max_wheel_mm_s / 1000.0 if max_wheel_m_s is None else float(max_wheel_m_s)
        for name, value in (("wheelbase_m", base), ("max_wheel_m_s", max_wheel)):
            if not (value > 0.0 and math.isfinite(value)):
                raise InvalidCommand(f"{name} must be positive and finite, got {value!r}")
        self.c1_odometry = c1_odometry
        self.wheelbase_m = base
        self.max_wheel_m_s = max_wheel
        self.label = label
        self._has_encoders = spec.has_encoders
        # counts -> m as :func:`~hwbridge.create_oi.protocol.counts_to_m` computes it
        # (``counts * pi * diameter / counts_per_rev``, in that order), without its
        # per-call model look-up
        self._wheel_diameter_m = spec.wheel_diameter_m
        self._counts_per_rev = spec.counts_per_rev
        #: Create 1 frames lost on the line and filled in.
        self.filled_frames = 0
        #: Frames whose travel was impossible for the robot and was not integrated.
        self.implausible_frames = 0
        self._enc_prev: tuple[int, int] | None = None  # C2 (left, right) counts
        self._prev_inc: tuple[float, float] | None = None  # C1 (m, rad) of the last frame
        self._prev_req: tuple[float, float] | None = None  # C1 requested (left, right) m/s
        self._steady = False  # the update in progress: its command held all period
        # C1 "fused": units of motion surely commanded since a reading was last non-zero
        self._zero_run = 0.0
        self._zero_reads = 0  # readings in a row with both values 0
        #: Create 1 ``"fused"`` readings kept at 0 because the command's motion did not show.
        self.stalled_readings = 0
        self._last_stamp: float | None = None
        self._travel = (0.0, 0.0)
        self._pose = Pose2D()
        self._hist: deque[tuple[float, float, float]] = deque()  # (t, cum ds, cum dtheta)
        self._cum_ds = 0.0
        self._cum_dth = 0.0

    # -------------------------------------------------------------------- results --
    @property
    def pose(self) -> Pose2D:
        """Dead-reckoned pose since construction or the last :meth:`reset`."""
        return self._pose

    def published(self) -> tuple[Pose2D, Twist, tuple[float, float]]:
        """:attr:`pose`, :attr:`twist` and :attr:`wheel_travel_m` at once, in one call (the
        driver's per-frame path; :attr:`twist` is computed here)."""
        hist = self._hist
        if len(hist) < 2:
            return self._pose, _ZERO_TWIST, self._travel
        t0, s0, a0 = hist[0]
        t1, s1, a1 = hist[-1]
        dt = t1 - t0
        if dt <= 1e-3:
            return self._pose, _ZERO_TWIST, self._travel
        ds, dth = s1 - s0, a1 - a0
        if ds == 0.0 and dth == 0.0:
            # a robot at rest: 0.0 / dt is 0.0 (the sums start at +0.0 and never become
            # -0.0, so a zero difference is +0.0), the same value without a new Twist
            return self._pose, _ZERO_TWIST, self._travel
        # Twist(ds / dt, dth / dt) without the frozen dataclass's __init__ (one
        # object.__setattr__ per field): the same instance state
        # (tests/drivers/test_oi_frame_reader.py checks it against Twist's fields)
        twist = _new(Twist)
        state = twist.__dict__
        state["linear_x_m_s"] = ds / dt
        state["angular_z_rad_s"] = dth / dt
        return self._pose, twist, self._travel

    @property
    def wheel_travel_m(self) -> tuple[float, float]:
        """Cumulative (left, right) wheel travel since construction, metres (Create 1:
        derived from distance and angle). Not cleared by :meth:`reset`."""
        return self._travel

    @property
    def stalled(self) -> bool:
        """Create 1 ``"fused"``: the readings are being kept at 0 because the command's
        motion did not show (see :meth:`_stalled`)."""
        return self._zero_reads >= 2 and self._zero_run >= _C1_STALL_UNITS

    def pose_ahead(self, left_m: float, right_m: float) -> Pose2D:
        """The pose advanced by (left, right) wheel travel, metres, not integrated.

        For a Create 1 read beside the stream: between two Distance/Angle reads (up to
        250 ms apart) the integrated pose is as old as the last read, and a behaviour
        closing a loop on it overshoots (a turn ending at 8.6 °/s moves 2 ° between reads,
        past a 0.5 ° tolerance both ways, and hunts). The driver publishes the pose
        advanced by the wheel command since the last read's period ended; the next read
        replaces that prediction with its own (fused) estimate. While :attr:`stalled`
        the command is not followed and the pose is not advanced.
        """
        if self.stalled:
            return self._pose
        return self._pose.arc(0.5 * (left_m + right_m), (right_m - left_m) / self.wheelbase_m)

    @property
    def twist(self) -> Twist:
        """Measured body twist (m/s, rad/s): the displacement between the oldest and the
        newest integrated frame of a window of about 90 ms, over their stamp difference.

        Zero before two frames were integrated, and when they are less than 1 ms apart.
        Frames that integrated nothing (a Create 2 baseline, an implausible encoder jump)
        do not enter the window.
        """
        return self.published()[1]

    @property
    def counters(self) -> dict[str, int]:
        """``filled_frames``, ``implausible_frames`` and ``stalled_readings`` so far."""
        return {
            "filled_frames": self.filled_frames,
            "implausible_frames": self.implausible_frames,
            "stalled_readings": self.stalled_readings,
        }

    def reset(self) -> None:
        """Put the pose back at the origin and clear the twist window.

        The wheel travel, the counters and the per-frame baselines (encoder counts,
        previous Create 1 increment and command) are kept, so the next frame integrates
        its own motion, from the origin.
        """
        self._pose = Pose2D()
        self._hist.clear()

    def rebaseline(self) -> None:
        """Forget the per-frame baselines (encoder counts, the previous Create 1
        increment, command and stamp) and the twist window, keeping the pose, the
        travel and the counters: the next frame is a new baseline. For a link that
        was re-opened, after which the robot's counters may have restarted; motion while
        it was gone is not integrated.
        """
        self._enc_prev = None
        self._prev_inc = None
        self._prev_req = None
        self._last_stamp = None
        self._hist.clear()

    # --------------------------------------------------------------------- update --
    def update(
        self,
        data: oi.SensorData,
        stamp_s: float,
        lost: int = 0,
        period_s: float = 0.015,
        *,
        period_tolerance: float = 0.0,
        steady_command: bool = False,
        line_damaged: bool = False,
    ) -> None:
        """Dead-reckon one frame.

        Args:
            data: the frame's decoded sensors (only this frame's packets, not merged).
            stamp_s: the frame's receive time, seconds (monotonic across calls).
            lost: frames (or query replies) estimated lost on the line just before this
                one, >= 0.
            period_s: robot time this frame's "since the last read" values cover,
                seconds (0.015 when streaming).
            period_tolerance: relative uncertainty of ``period_s`` (0 for stream frames;
                the driver passes :data:`POLL_PERIOD_TOLERANCE` for Create 1 reads polled
                beside the stream, whose period is measured on the host).
            steady_command: the requested wheel speeds in ``data`` held throughout the
                period (the driver knows when it polls at every command change), so the
                Create 1 fused estimate does not take the mean with the previous period's.
            line_damaged: Create 1 ``"fused"``, readings polled beside the stream: the
                line showed damage (bad frames, skipped bytes) just before, so a reading
                that disagrees with the command is more likely a damaged reply (no
                checksum) than a robot not following it; such a non-zero reading is
                replaced by the command's motion and counted in ``implausible_frames``.
                Measured: with 1 % of bytes damaged and the host under load, the old
                rule kept damaged replies and over-reported a 0.45 m drive by 5-7 %.

        Create 2 uses the encoder deltas; a frame whose jump exceeds twice what the
        fastest wheel can do over its span (the time since the previous frame, at least
        ``period_s * (lost + 1)``, plus 50 ms) re-baselines the encoders on its counts
        (losing at most two frames of motion). Create 1 fills in ``lost`` frames (at most
        10) with the mean of the increments on either side of the gap; an implausible
        reading is replaced by the commanded motion (``"fused"``) or by none
        (``"reported"``).

        Raises:
            ConfigError: ``lost`` negative, or ``period_s`` negative or not finite.
        """
        if self._has_encoders:
            self.update_encoders(
                data.left_encoder_counts, data.right_encoder_counts, stamp_s, lost, period_s
            )
            return
        _check_frame_args(lost, period_s)
        base = self.wheelbase_m
        steps: list[tuple[float, float]] = []
        max_wheel = self.max_wheel_m_s
        if data.distance_m is not None and data.angle_rad is not None:
            inc = (data.distance_m, data.angle_rad)
            limit_m = _PLAUSIBLE_FACTOR * max_wheel * period_s + _C1_PLAUSIBLE_SLACK_M
            limit_rad = 2.0 * limit_m / base + math.radians(_C1_PLAUSIBLE_SLACK_DEG)
            if abs(inc[0]) > limit_m or abs(inc[1]) > limit_rad:
                self.implausible_frames += 1
                _log.debug("%s: distance/angle %s ignored", self.label, inc)
                inc = (
                    (0.0, 0.0)
                    if self.c1_odometry == "reported"
                    else self._predict_c1(data, period_s)
                )
            elif self.c1_odometry == "fused":
                self._steady = steady_command
                inc = self._fuse_c1(data, inc, period_s, period_tolerance, line_damaged)
            prev = self._prev_inc
            if lost and prev is not None:
                n = min(lost, _MAX_FILLED_FRAMES)
                self.filled_frames += n
                steps.append((n * 0.5 * (prev[0] + inc[0]), n * 0.5 * (prev[1] + inc[1])))
            self._prev_inc = inc
            steps.append(inc)
        self._integrate(steps, stamp_s)

    def update_encoders(
        self,
        left_counts: int | None,
        right_counts: int | None,
        stamp_s: float,
        lost: int = 0,
        period_s: float = 0.015,
    ) -> None:
        """Dead-reckon one Create 2 frame from its encoder counts (packets 43/44, raw wire
        values; ``None`` when the frame lacks one): :meth:`update` with those values,
        without a :class:`~hwbridge.create_oi.protocol.SensorData` (the driver's
        per-frame path; the results are the same to the bit).

        Raises:
            ConfigError: ``lost`` negative, or ``period_s`` negative or not finite.
        """
        if lost < 0 or not 0.0 <= period_s < math.inf:  # (also false for NaN)
            _check_frame_args(lost, period_s)
        if left_counts is None or right_counts is None:
            self._last_stamp = stamp_s  # integrates nothing
            return
        left, right = int(left_counts), int(right_counts)
        prev = self._enc_prev
        self._enc_prev = (left, right)
        if prev is None:
            self._last_stamp = stamp_s  # the baseline
            return
        # encoder_delta and counts_to_m, inline (the same operations, in the same order)
        k_pi = math.pi
        diameter = self._wheel_diameter_m
        cpr = self._counts_per_rev
        assert cpr is not None
        dl = ((((left - prev[0] + 32768) & 0xFFFF) - 32768) * k_pi) * diameter / cpr
        dr = ((((right - prev[1] + 32768) & 0xFFFF) - 32768) * k_pi) * diameter / cpr
        last = self._last_stamp
        self._last_stamp = stamp_s
        gap = stamp_s - last if last is not None else 0.0
        covered = period_s * (lost + 1)
        limit = (
            _PLAUSIBLE_FACTOR
            * self.max_wheel_m_s
            * ((gap if gap >= covered else covered) + _PLAUSIBLE_SLACK_S)
        )
        if dl > limit or -dl > limit or dr > limit or -dr > limit:  # abs(), without calls
            self.implausible_frames += 1  # re-baseline on these counts
            _log.debug("%s: encoder jump (%.3f, %.3f) m ignored", self.label, dl, dr)
            return
        # one step of _integrate (the same operations)
        base = self.wheelbase_m
        ds, dth = 0.5 * (dl + dr), (dr - dl) / base
        half = 0.5 * dth * base
        travel = self._travel
        self._travel = (travel[0] + ds - half, travel[1] + ds + half)
        pose = self._pose
        x, y, theta = arc_step(pose.x_m, pose.y_m, pose.theta_rad, ds, dth)
        # Pose2D(x, y, theta) without the frozen dataclass's __init__ (one
        # object.__setattr__ per field): the same instance state
        # (tests/drivers/test_oi_frame_reader.py checks it against Pose2D's fields)
        pose = _new(Pose2D)
        state = pose.__dict__
        state["x_m"] = x
        state["y_m"] = y
        state["theta_rad"] = theta
        self._pose = pose
        cum_ds = self._cum_ds = self._cum_ds + ds
        cum_dth = self._cum_dth = self._cum_dth + dth
        hist = self._hist
        hist.append((stamp_s, cum_ds, cum_dth))
        while len(hist) > 2 and stamp_s - hist[1][0] >= _TWIST_WINDOW_S:
            hist.popleft()

    def integrate_command(
        self, left_m_s: float, right_m_s: float, duration_s: float, stamp_s: float
    ) -> None:
        """Dead-reckon ``duration_s`` of robot time from wheel speeds alone, for a span with
        no reading (a Create 1 Distance/Angle read lost on the line: the robot reset its
        accumulators for it). Counted in :attr:`filled_frames`.

        Raises:
            ConfigError: ``duration_s`` negative or not finite.
        """
        if not (duration_s >= 0.0 and math.isfinite(duration_s)):
            raise ConfigError(f"duration_s must be >= 0 and finite, got {duration_s!r}")
        self.filled_frames += 1
        v = 0.5 * (left_m_s + right_m_s)
        w = (right_m_s - left_m_s) / self.wheelbase_m
        self._integrate([(v * duration_s, w * duration_s)], stamp_s)

    def _integrate(self, steps: list[tuple[float, float]], stamp_s: float) -> None:
        base = self.wheelbase_m
        for ds, dth in steps:
            half = 0.5 * dth * base
            self._travel = (self._travel[0] + ds - half, self._travel[1] + ds + half)
            self._pose = self._pose.arc(ds, dth)
            self._cum_ds += ds
            self._cum_dth += dth
        self._last_stamp = stamp_s
        if not steps:
            return
        hist = self._hist
        hist.append((stamp_s, self._cum_ds, self._cum_dth))
        while len(hist) > 2 and stamp_s - hist[1][0] >= _TWIST_WINDOW_S:
            hist.popleft()

    # ------------------------------------------------------------------- Create 1 --
    def _fuse_c1(
        self,
        data: oi.SensorData,
        reported: tuple[float, float],
        period_s: float,
        tolerance: float = 0.0,
        line_damaged: bool = False,
    ) -> tuple[float, float]:
        """One Create 1 frame's (distance m, angle rad) from the reading and the command.

        The robot reports whole mm and whole degrees since the last read. Firmware that
        discards the remainder on every read (create_robot#28; the emulator's default)
        loses up to 1 mm and 1 degree per 15 ms frame, so a turn slower than 67 deg/s or
        a drive slower than 67 mm/s reads as no motion at all; firmware that keeps the
        remainder reports the right sum with +-1 unit of jitter. Under both, the true
        motion lies within one unit of the reading. The requested wheel speeds (packets
        41/42) of this frame and the previous one bound the motion the command caused
        over ``period_s``; the estimate is their mean clipped to the reading's +-1 band
        (exactly the prediction while the command is steady). When the range is a unit
        or more from the reading the robot is not following its command (stalled,
        blocked, pushed) and the reading is kept. A command slower than one unit per
        reading cannot be judged by one reading, so while both readings are 0 the motion
        the command surely caused on its larger axis is summed: from two units on the
        robot is taken to be stalled and the zeros are kept (until a reading is not 0),
        so a blocked robot does not drift more than two units. With firmware that drops
        the remainder at each read, slow real motion also reads 0 at the 15 ms period;
        the driver therefore reads Distance/Angle at a speed-dependent interval
        (:mod:`hwbridge.create_oi.c1_poll`) where the command makes three units per read.
        The first steady read after a speed-up is judged against both commands (a robot
        still speeding up, see :func:`_fuse_unit`) and is never a stall.
        Without packets 41/42 the reading is used as is.
        """
        vr = data.requested_right_velocity_m_s
        vl = data.requested_left_velocity_m_s
        if vr is None or vl is None:
            return reported
        prev = self._prev_req if self._prev_req is not None else (vl, vr)
        lag_from: tuple[float, float] | None = None
        if self._steady:
            if prev != (vl, vr):
                lag_from = prev  # the robot may still be taking the new speed
            prev = (vl, vr)  # the caller knows this command held throughout the period
        self._prev_req = (vl, vr)
        m_mm = round(reported[0] * 1000.0)
        m_deg = round(math.degrees(reported[1]))
        base = self.wheelbase_m

        def mm(left: float, right: float) -> float:  # mean wheel speed, m/s -> mm/period
            return 500.0 * (left + right) * period_s

        def deg(left: float, right: float) -> float:
            return math.degrees((right - left) / base * period_s)

        d0, d1, a0, a1 = mm(*prev), mm(vl, vr), deg(*prev), deg(vl, vr)
        lag_mm = lag_deg = None
        speeding_up = False
        if lag_from is not None:
            lag_mm, lag_deg = mm(*lag_from), deg(*lag_from)
            speeding_up = max(abs(d1), abs(a1)) > max(abs(lag_mm), abs(lag_deg))
        # the first steady read after a speed-up may read 0 from a robot still speeding
        # up: it does not count towards a stall (a blocked robot is found one read later)
        if self._stalled(m_mm, m_deg, max(_sure(d0, d1), _sure(a0, a1)), not speeding_up):
            return (0.0, 0.0)
        dist = _fuse_unit(m_mm, d0, d1, tolerance, lag_mm)
        ang = _fuse_unit(m_deg, a0, a1, tolerance, lag_deg)
        if line_damaged:
            damaged_dist = _fuse_unit(m_mm, d0, d1, tolerance, lag_mm, True)
            damaged_ang = _fuse_unit(m_deg, a0, a1, tolerance, lag_deg, True)
            if (damaged_dist, damaged_ang) != (dist, ang):
                self.implausible_frames += 1
                _log.debug("%s: distance/angle (%d, %d) taken as damaged", self.label, m_mm, m_deg)
                dist, ang = damaged_dist, damaged_ang
        return (dist / 1000.0, math.radians(ang))

    def _stalled(self, m_mm: int, m_deg: int, sure_units: float, counts: bool = True) -> bool:
        """Whether the robot is stalled: both values have been 0, in two readings or more,
        while the command surely caused :data:`_C1_STALL_UNITS` units of motion on its
        larger axis (summed over the readings; one reading may fall in a sensor refresh
        that had not counted the motion yet). Any non-zero reading ends it. A reading
        that does not ``count`` (the first after a speed-up) is never a stall."""
        if m_mm != 0 or m_deg != 0:
            self._zero_run = 0.0
            self._zero_reads = 0
            return False
        if not counts:
            return False
        self._zero_run += sure_units
        self._zero_reads += 1
        if self._zero_run < _C1_STALL_UNITS or self._zero_reads < 2:
            return False
        if sure_units > 0.0:
            self.stalled_readings += 1
        return True

    def _predict_c1(self, data: oi.SensorData, period_s: float) -> tuple[float, float]:
        """The motion the requested wheel speeds (41/42) give over ``period_s``."""
        vr = data.requested_right_velocity_m_s
        vl = data.requested_left_velocity_m_s
        if vr is None or vl is None:
            return (0.0, 0.0)
        self._prev_req = (vl, vr)
        return (0.5 * (vl + vr) * period_s, (vr - vl) / self.wheelbase_m * period_s)

    def __repr__(self) -> str:
        p = self._pose
        return (
            f"OIOdometry({self.model.value}, c1_odometry={self.c1_odometry!r}, "
            f"pose=({p.x_m:.3f} m, {p.y_m:.3f} m, {p.theta_rad:.3f} rad))"
        )
