"""Find and approach the person calling the robot (paper 2's attention behaviour).

Pourmehr et al., *Robust sensor fusion for finding HRI partners in a crowd*, section III-C:
the robot servoes toward the highest cell of the fused evidence grid while the grid keeps
updating; within 2 m of the person it stops and plays a happy sound; if the person does not
respond it plays a sad sound and turns away to look for someone else; when no cell passes
the enough-evidence threshold it turns in place to sweep its sensors. The authors' behaviour
code was never published, so every value below is this module's choice, stated in
:class:`FindCallerParams` and ``docs/behaviours.md``.

States (:class:`State`):

``SWEEP``
    no usable target: turn in place at ``sweep_rate_rad_s`` (0.5 rad/s: the 62° camera
    crosses a person in ~2 s, ten HOG frames at 5 Hz).
``APPROACH``
    drive toward the *aim point*: the fused target, snapped to the nearest leg track (of a
    person: at least ``leg_confirm_cycles`` old, not a lone false positive) within
    ``leg_snap_m`` (the laser ranges a person to centimetres, the grid cell only to
    its 0.5 m size); failing that, to the nearer leg track on the target's bearing
    (``leg_snap_bearing_rad``), but not to one already within the stop distance unless it
    is the person being approached. Forward speed ``speed_gain_1_s * (range - stop_distance_m)``
    clamped to [``min_speed_m_s``, ``max_speed_m_s``] and scaled by ``cos(bearing)``; yaw rate
    ``turn_gain_1_s * bearing`` clamped to ``max_turn_rad_s``; beyond ``turn_first_rad`` off
    the heading it turns in place first. **Mirror check**: when the sound under the aim
    point is still ambiguous (the Kinect's linear array cannot tell it from its mirror image
    behind, :mod:`hwbridge.perception.sound`) and the turn-first rule would not turn the
    robot, it first turns in place by ``resolve_mirror_turn_rad`` toward the aim's side (once
    per approach, for at most ``resolve_mirror_timeout_s``): the array's axis turns with it,
    the next call is heard from a new heading, and the perception resolves the mirror (a
    target that was the caller's mirror image is then released and the caller chosen).
``WAIT_RESPONSE``
    within ``stop_distance_m + stop_tolerance_m`` of the aim point and facing it (within
    ``arrive_bearing_rad``; closer but not facing, it turns in place first), with a person
    there (below): stop, play :data:`HAPPY_SONG`, and wait ``response_timeout_s`` for a
    response.
``ENGAGED``
    the person responded: stay stopped for ``engaged_hold_s`` (the one-on-one), then
    resume sweeping.
``TURN_AWAY``
    no response: play :data:`SAD_SONG` and turn in place by ``turn_away_rad``, then sweep.

**A person there** means a person's leg track (``leg_confirm_cycles``) within ``leg_snap_m``
of the aim point, or fused evidence above the threshold in the aim point's cell in the latest
grid cycle. Without
either the robot has arrived where nobody is (the target hold carries a cell for up to its
``hold_s``, 5 s, after the evidence there stopped, and a walker covers 3 m in that time): it
plays nothing, records an ``"empty"`` event, ignores that place for the hold's ``hold_s``
(so the stale held cell is not chosen again) and sweeps.

**Respond** means: after the happy sound has finished, a *fresh* (not latched) sound
direction within ``response_bearing_rad`` of the person's bearing — the person answers or
keeps calling. A bystander who was approached by mistake stays quiet and is given up on.
The robot's own sounds are ignored (sounds heard while its speaker plays do not count).

A person given up on (or whose interaction ended) is *rejected* for ``reject_s``: fused
cells and leg tracks within ``reject_radius_m`` of where they stood (held in the odometry
frame) and, while the laser keeps tracking them, of the leg track the robot arrived at, are
ignored, so the robot does not drive straight back to the same bystander, nor follow a served
person who walks off (paper Exp C: she "moves away and chooses a new interactor").

**Obstacle safety**: forward speed is zero while any laser point lies in the corridor
``front_m .. front_m + safety_distance_m`` ahead of the robot centre and within
``half_width_m`` of its centre line (the Husky's half-width plus a margin); turning in place
stays allowed. The person being approached is 2 m away when the robot stops, outside it.

Everything comes through the :class:`~hwbridge.robot.Robot` interface (``drive``,
``ranges``, ``speaker`` and whatever the :class:`~hwbridge.perception.cues.CueSource`
reads) and the time the runner passes in, so the behaviour runs unchanged on the sim Husky,
over HIL and on the real one.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from hwbridge.errors import InvalidCommand
from hwbridge.perception.cues import Cues, CueSource
from hwbridge.perception.cues_rendered import SIM_HUSKY_MOUNTS, Mounts
from hwbridge.perception.legs import LegDetection
from hwbridge.perception.pipeline import FusionPipeline, FusionResult, PipelineParams
from hwbridge.perception.sound import SoundBearing
from hwbridge.perception.torso import TorsoDetection
from hwbridge.perception.tracks import Track
from hwbridge.robot import Robot
from hwbridge.types import Pose2D, Song, wrap_angle

__all__ = [
    "HAPPY_SONG",
    "SAD_SONG",
    "CallerEvent",
    "CycleRecord",
    "EventKind",
    "FindCaller",
    "FindCallerParams",
    "State",
]

#: Rising major arpeggio, 0.6 s: "ready to interact".
HAPPY_SONG = Song.from_pairs([(72, 0.125), (76, 0.125), (79, 0.125), (84, 0.25)], "happy")
#: Falling minor third, 0.9 s: "giving up".
SAD_SONG = Song.from_pairs([(67, 0.25), (63, 0.25), (60, 0.4)], "sad")


class State(enum.Enum):
    """What the behaviour is doing (module docstring)."""

    SWEEP = "sweep"
    APPROACH = "approach"
    WAIT_RESPONSE = "wait_response"
    ENGAGED = "engaged"
    TURN_AWAY = "turn_away"


@dataclass(frozen=True)
class FindCallerParams:
    """The behaviour's values (the paper gives only the 2 m stop; the rest are chosen).

    Speeds are inside the sim Husky's calibrated envelope (``firmware_notes/sim_fidelity.md``:
    commanded yaw rates 0.05-2 rad/s come true within 2 %; limits 1 m/s, 2 rad/s) and the
    clamps of the seed lab's own Husky safety filter (0.1-0.95 m/s, 0.1-0.95 rad/s).

    Attributes:
        cycle_hz: grid update rate (the seed's 5 Hz).
        stop_distance_m: stop this far from the person (paper: 2 m), robot centre to person.
        stop_tolerance_m: arrive when the aim point is within stop + this.
        max_speed_m_s, min_speed_m_s, speed_gain_1_s: forward speed law (APPROACH).
        max_turn_rad_s, turn_gain_1_s: yaw rate law.
        min_turn_rad_s: the slowest in-place turn used to face a person at the stop.
        turn_first_rad: turn in place when the target is more than this off the heading.
        arrive_bearing_rad: at the stop distance, turn in place until the person is within
            this of the heading ("stops directly in front of its chosen person").
        sweep_rate_rad_s: in-place sweep rate; ``sweep_ccw`` its direction.
        response_timeout_s: how long to wait for a response after the happy sound.
        response_bearing_rad: a fresh sound this close to the person's bearing is a response.
        engaged_hold_s: how long a one-on-one lasts before the robot looks again.
        turn_away_rad: in-place turn after giving up (CCW positive).
        reject_radius_m, reject_s: how far around, and how long, a rejected person is ignored.
        leg_snap_m: snap the aim point to a leg track this close to the fused target.
        leg_snap_bearing_rad: failing that, to the leg track nearer than the target whose
            bearing is this close to the target's (the evidence's range can be off, its
            bearing less so).
        resolve_mirror_turn_rad: the in-place turn of the mirror check (module docstring;
            20°, beyond the sound observer's 15° resolution turn); 0 disables it.
        resolve_mirror_timeout_s: the longest the mirror check turns.
        resolve_mirror_bearing_rad: an ambiguous sound candidate this close to the aim
            point's bearing makes the aim ambiguous.
        leg_confirm_cycles: only a leg track at least this many grid cycles old is a person to
            snap the aim point to or to find at the stop. The seed's leg bank starts a track
            from one detection and keeps it for 4 missed cycles, so a track from a single
            false positive (the laser's clutter) lives 5 cycles; 6 needs a second detection.
        front_m, safety_distance_m, half_width_m: the obstacle corridor (see module docstring).
        mounts: sensor mounts (the laser's is used for the obstacle check).
        finish_on: end the behaviour at the first ``"arrival"`` (happy sound), at the first
            ``"engaged"``, or ``"never"`` (run until the runner's time is up).
    """

    cycle_hz: float = 5.0
    stop_distance_m: float = 2.0
    stop_tolerance_m: float = 0.15
    max_speed_m_s: float = 0.5
    min_speed_m_s: float = 0.1
    speed_gain_1_s: float = 0.5
    max_turn_rad_s: float = 0.8
    turn_gain_1_s: float = 1.5
    min_turn_rad_s: float = 0.15
    turn_first_rad: float = math.radians(30.0)
    arrive_bearing_rad: float = math.radians(8.0)
    sweep_rate_rad_s: float = 0.5
    sweep_ccw: bool = True
    response_timeout_s: float = 6.0
    response_bearing_rad: float = math.radians(20.0)
    engaged_hold_s: float = 4.0
    turn_away_rad: float = math.radians(90.0)
    reject_radius_m: float = 1.0
    reject_s: float = 20.0
    leg_snap_m: float = 1.0
    leg_snap_bearing_rad: float = math.radians(8.0)
    leg_confirm_cycles: int = 6
    resolve_mirror_turn_rad: float = math.radians(20.0)
    resolve_mirror_timeout_s: float = 3.0
    resolve_mirror_bearing_rad: float = math.radians(15.0)
    front_m: float = 0.5
    safety_distance_m: float = 0.5
    half_width_m: float = 0.45
    mounts: Mounts = SIM_HUSKY_MOUNTS
    finish_on: Literal["never", "arrival", "engaged"] = "never"

    def __post_init__(self) -> None:
        positive = (
            "cycle_hz",
            "stop_distance_m",
            "max_speed_m_s",
            "speed_gain_1_s",
            "max_turn_rad_s",
            "turn_gain_1_s",
            "sweep_rate_rad_s",
            "response_timeout_s",
            "safety_distance_m",
            "half_width_m",
            "leg_snap_bearing_rad",
        )
        for name in positive:
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0.0):
                raise InvalidCommand(f"{name} must be finite and > 0, got {v!r}")
        if not 0.0 <= self.min_speed_m_s <= self.max_speed_m_s:
            raise InvalidCommand("need 0 <= min_speed_m_s <= max_speed_m_s")
        for name in ("resolve_mirror_turn_rad", "resolve_mirror_timeout_s"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0.0):
                raise InvalidCommand(f"{name} must be finite and >= 0, got {v!r}")
        if self.leg_confirm_cycles < 1:
            raise InvalidCommand(f"leg_confirm_cycles must be >= 1, got {self.leg_confirm_cycles}")
        if self.finish_on not in ("never", "arrival", "engaged"):
            raise InvalidCommand(f"unknown finish_on {self.finish_on!r}")


EventKind = Literal["arrived", "engaged", "gave_up", "ended", "empty"]


@dataclass(frozen=True)
class CallerEvent:
    """Something the behaviour did, for scorers and logs.

    Attributes:
        t_s: robot-clock time.
        kind: ``"arrived"`` (stopped at a person, happy sound), ``"engaged"`` (they
            responded), ``"gave_up"`` (no response, sad sound), ``"ended"`` (a one-on-one
            ended), ``"empty"`` (reached the aim point and nobody was there: no sound).
        x_m, y_m: the person's position in the odometry frame.
        cues: the per-modality grid values (``"leg"``, ``"torso"``, ``"sound"``) and the
            fused value of the winning cell at the strongest cycle of the approach (the
            evidence that made the robot go there).
    """

    t_s: float
    kind: EventKind
    x_m: float
    y_m: float
    cues: dict[str, float]


@dataclass(frozen=True)
class CycleRecord:
    """One grid cycle: state, target (odometry frame; NaN for none) and cue counts."""

    t_s: float
    state: State
    target_x_m: float
    target_y_m: float
    best_value: float
    n_legs: int
    n_torsos: int
    n_sounds: int
    cues: dict[str, float]


def _to_odom(pose: Pose2D, x_m: float, y_m: float) -> tuple[float, float]:
    c, s = math.cos(pose.theta_rad), math.sin(pose.theta_rad)
    return pose.x_m + c * x_m - s * y_m, pose.y_m + s * x_m + c * y_m


def _to_robot(pose: Pose2D, x_m: float, y_m: float) -> tuple[float, float]:
    dx, dy = x_m - pose.x_m, y_m - pose.y_m
    c, s = math.cos(pose.theta_rad), math.sin(pose.theta_rad)
    return c * dx + s * dy, -s * dx + c * dy


@dataclass
class FindCaller:
    """The find-and-approach behaviour (module docstring).

    Args:
        cues: where detections come from (rendered or modelled).
        params: the behaviour's values.
        pipeline: the fusion chain's settings (seed defaults).

    Attributes:
        state: the current :class:`State`.
        events: what happened (:class:`CallerEvent`), in order.
        cycles: one :class:`CycleRecord` per grid cycle.
        last_result: the latest :class:`~hwbridge.perception.pipeline.FusionResult`.
    """

    cues: CueSource
    params: FindCallerParams = field(default_factory=FindCallerParams)
    pipeline: PipelineParams | None = None
    state: State = field(default=State.SWEEP, init=False)
    events: list[CallerEvent] = field(default_factory=list, init=False)
    cycles: list[CycleRecord] = field(default_factory=list, init=False)
    last_result: FusionResult | None = field(default=None, init=False)
    _fusion: FusionPipeline = field(init=False, repr=False)
    _next_cycle_s: float | None = field(default=None, init=False, repr=False)
    _legs: tuple[LegDetection, ...] = field(default=(), init=False, repr=False)
    _torsos: tuple[TorsoDetection, ...] = field(default=(), init=False, repr=False)
    _sounds: tuple[SoundBearing, ...] = field(default=(), init=False, repr=False)
    _fresh_sounds: list[SoundBearing] = field(default_factory=list, init=False, repr=False)
    _aim_odom: tuple[float, float] | None = field(default=None, init=False, repr=False)
    _aim_cues: dict[str, float] = field(default_factory=dict, init=False, repr=False)
    _state_since_s: float = field(default=0.0, init=False, repr=False)
    _turn_left_rad: float = field(default=0.0, init=False, repr=False)
    _last_theta: float | None = field(default=None, init=False, repr=False)
    #: (x_m, y_m odometry frame, until_s, leg track id or -1) of each rejected person
    _rejected: list[tuple[float, float, float, int]] = field(
        default_factory=list, init=False, repr=False
    )
    _arrived_track: int = field(default=-1, init=False, repr=False)
    #: the aim's sound is still ambiguous (front/back mirror) in the latest cycle
    _aim_ambiguous: bool = field(default=False, init=False, repr=False)
    #: (start time, start heading, yaw rate) of this approach's mirror check, or None
    _mirror_check: tuple[float, float, float] | None = field(default=None, init=False, repr=False)
    _mirror_checked: bool = field(default=False, init=False, repr=False)
    _recent_sounds: tuple[float, tuple[SoundBearing, ...]] = field(
        default=(-math.inf, ()), init=False, repr=False
    )
    _done: bool = field(default=False, init=False, repr=False)

    requires: tuple[str, ...] = field(default=("drive",), init=False)

    def __post_init__(self) -> None:
        self._fusion = FusionPipeline(self.pipeline)

    # -- runner hooks ------------------------------------------------------------------------
    def start(self, robot: Robot, now_s: float) -> None:
        """Reset the fusion chain; start sweeping."""
        self._fusion.reset()
        self._set_state(State.SWEEP, now_s)
        self._next_cycle_s = now_s

    def step(self, robot: Robot, now_s: float) -> bool:
        """One control tick: gather cues, run a grid cycle when due, command the drive."""
        p = self.params
        if self._done:
            robot.drive.stop()
            return True
        odom = robot.drive.odometry()
        pose = odom.pose
        cues = self.cues.observe(robot, now_s)
        self._gather(cues)
        if self._next_cycle_s is None:
            self._next_cycle_s = now_s
        if now_s + 1e-9 >= self._next_cycle_s:
            self._next_cycle_s = now_s + 1.0 / p.cycle_hz
            self._cycle(now_s, pose)
        v, w = self._control(robot, now_s, pose)
        if v > 0.0 and self._blocked(robot):
            v = 0.0
        robot.drive.set_velocity(v, w)
        return self._done

    def finish(self, robot: Robot, now_s: float) -> None:
        """Leave the motors stopped."""
        robot.drive.stop()

    # -- perception --------------------------------------------------------------------------
    def _gather(self, cues: Cues) -> None:
        # Per grid cycle the newest fresh set of each detector (a person must not be measured
        # twice in one cycle); every fresh sound counts as a possible response.
        if cues.legs:
            self._legs = cues.legs
        if cues.torsos:
            self._torsos = cues.torsos
        if cues.sounds:
            self._sounds = cues.sounds
            self._fresh_sounds.extend(s for s in cues.sounds if not s.latched)

    def _cycle(self, now_s: float, pose: Pose2D) -> None:
        legs, torsos, sounds = self._legs, self._torsos, self._sounds
        self._legs, self._torsos, self._sounds = (), (), ()
        res = self._fusion.update(now_s, legs, torsos, sounds, pose)
        self.last_result = res
        self._rejected = [r for r in self._rejected if now_s < r[2]]
        seeking = self.state in (State.SWEEP, State.APPROACH)
        target = self._choose(res, pose) if seeking else None
        cues: dict[str, float] = {}
        if sounds:  # the sound observer runs slower than the grid: keep its latest set
            self._recent_sounds = (now_s, sounds)
        self._aim_ambiguous = False
        if target is not None:
            aim_xy, cues = target
            t_snd, recent = self._recent_sounds
            if now_s - t_snd <= 2.0 / self.params.cycle_hz:
                self._aim_ambiguous = self._ambiguous_at(recent, *aim_xy)
            # the evidence that made the robot go: the strongest cell since it last swept
            if self.state is State.SWEEP or cues.get("fused", 0.0) >= self._aim_cues.get(
                "fused", 0.0
            ):
                self._aim_cues = cues
            self._aim_odom = _to_odom(pose, *aim_xy)
            tx, ty = self._aim_odom
        elif seeking:
            self._aim_odom = None
            tx = ty = math.nan
        else:  # stopped at a person, or turning away: the person stays where they were
            tx, ty = self._aim_odom if self._aim_odom else (math.nan, math.nan)
        self.cycles.append(
            CycleRecord(
                now_s,
                self.state,
                tx,
                ty,
                res.best_value,
                len(legs),
                len(torsos),
                len(sounds),
                cues,
            )
        )

    def _ambiguous_at(self, sounds: tuple[SoundBearing, ...], x_m: float, y_m: float) -> bool:
        """True when an ambiguous sound (one with a mirror candidate) points at the point."""
        brg = math.atan2(y_m, x_m)
        tol = self.params.resolve_mirror_bearing_rad
        return any(
            abs(wrap_angle(c - brg)) < tol
            for s in sounds
            if s.mirror_rad is not None
            for c in s.candidates_rad
        )

    def _cell_cues(self, res: FusionResult, x_m: float, y_m: float) -> dict[str, float]:
        cell = self._fusion.params.grid.cell_of(x_m, y_m)
        if cell is None:
            return {}
        i, j = cell
        out = {m: float(g[i, j]) for m, g in res.grids.items()}
        out["fused"] = float(res.fused[i, j])
        return out

    def _person_legs(self, res: FusionResult) -> list[Track]:
        """The leg tracks that are people: seen in more than one detection
        (``leg_confirm_cycles``), not a single false positive the bank is still carrying."""
        n = self.params.leg_confirm_cycles
        return [tr for tr in res.tracks["leg"] if tr.age_updates >= n]

    def _rejected_points(self, res: FusionResult, pose: Pose2D) -> list[tuple[float, float]]:
        """Where the rejected people are now (robot frame): the place each one was given up
        at and, while the laser still tracks them, their leg track's position."""
        ids = {r[3] for r in self._rejected if r[3] >= 0}
        pts = [_to_robot(pose, rx, ry) for rx, ry, _, _ in self._rejected]
        pts += [(tr.x_m, tr.y_m) for tr in res.tracks["leg"] if tr.id in ids]
        return pts

    def _is_rejected(self, pts: list[tuple[float, float]], x_m: float, y_m: float) -> bool:
        r = self.params.reject_radius_m
        return any(math.hypot(x_m - px, y_m - py) < r for px, py in pts)

    def _choose(
        self, res: FusionResult, pose: Pose2D
    ) -> tuple[tuple[float, float], dict[str, float]] | None:
        """The aim point (robot frame) and its cell's cue values, or ``None``."""
        p = self.params
        spec = self._fusion.params.grid
        t = res.target
        rejected = self._rejected_points(res, pose)
        xy: tuple[float, float] | None = None
        if t is not None and not self._is_rejected(rejected, t.x_m, t.y_m):
            xy = (t.x_m, t.y_m)
        elif rejected:
            fused = res.fused.copy()
            for cx, cy in rejected:
                near = np.hypot(spec.x_m - cx, spec.y_m - cy) < p.reject_radius_m
                fused[near] = 0.0
            idx = np.unravel_index(int(np.argmax(fused)), fused.shape)
            if float(fused[idx]) - res.threshold > self._fusion.params.fusion.eps:
                xy = (float(spec.x_m[idx]), float(spec.y_m[idx]))
        if xy is None:
            return None
        legs = [
            tr for tr in self._person_legs(res) if not self._is_rejected(rejected, tr.x_m, tr.y_m)
        ]
        best, best_d = None, p.leg_snap_m
        for tr in legs:
            d = math.hypot(tr.x_m - xy[0], tr.y_m - xy[1])
            if d < best_d:
                best, best_d = (tr.x_m, tr.y_m), d
        if best is None:
            # No leg track near the cell: the range of the evidence can be off (a HOG box of
            # part of a body reads metres too far), its bearing much less so. Take the leg
            # track on the target's bearing, nearer than the target: the laser's range.
            # Not one already within the stop distance, unless it is the person being
            # approached: someone standing between the robot and the evidence is not the
            # evidence's person, and taking them would "arrive" without an approach.
            brg = math.atan2(xy[1], xy[0])
            best_b = p.leg_snap_bearing_rad
            arrive_m = p.stop_distance_m + p.stop_tolerance_m
            aim = _to_robot(pose, *self._aim_odom) if self._aim_odom is not None else None
            for tr in legs:
                db = abs(math.remainder(math.atan2(tr.y_m, tr.x_m) - brg, math.tau))
                r = math.hypot(tr.x_m, tr.y_m)
                if not (db < best_b and r < math.hypot(*xy)):
                    continue
                approached = (
                    aim is not None and math.hypot(tr.x_m - aim[0], tr.y_m - aim[1]) < p.leg_snap_m
                )
                if r > arrive_m or approached:
                    best, best_b = (tr.x_m, tr.y_m), db
        aim = best if best is not None else xy
        return aim, self._cell_cues(res, *aim)

    # -- control -----------------------------------------------------------------------------
    def _set_state(self, state: State, now_s: float) -> None:
        if state is not self.state:
            self._mirror_check = None
            self._mirror_checked = False
        self.state = state
        self._state_since_s = now_s

    def _event(self, now_s: float, kind: EventKind) -> None:
        x, y = self._aim_odom if self._aim_odom else (math.nan, math.nan)
        self.events.append(CallerEvent(now_s, kind, x, y, dict(self._aim_cues)))

    def _aim_track(self, pose: Pose2D) -> int:
        """Id of the leg track nearest the aim point (within ``leg_snap_m``), or -1."""
        if self._aim_odom is None or self.last_result is None:
            return -1
        ax, ay = _to_robot(pose, *self._aim_odom)
        track_id, best_d = -1, self.params.leg_snap_m
        for tr in self._person_legs(self.last_result):
            d = math.hypot(tr.x_m - ax, tr.y_m - ay)
            if d < best_d:
                track_id, best_d = tr.id, d
        return track_id

    def _reject_current(self, now_s: float) -> None:
        """Reject the person at the aim point: the place, and their leg track as it was
        when the robot arrived (the laser follows a person who walks away; a place alone
        would let the robot come back to them as soon as they are a metre from it)."""
        if self._aim_odom is not None:
            self._rejected.append(
                (*self._aim_odom, now_s + self.params.reject_s, self._arrived_track)
            )
        self._aim_odom = None
        self._arrived_track = -1

    def _control(self, robot: Robot, now_s: float, pose: Pose2D) -> tuple[float, float]:
        p = self.params
        st = self.state
        sweep_w = p.sweep_rate_rad_s if p.sweep_ccw else -p.sweep_rate_rad_s
        if st in (State.SWEEP, State.APPROACH):
            if self._aim_odom is None:
                if st is not State.SWEEP:
                    self._set_state(State.SWEEP, now_s)
                return 0.0, sweep_w
            if st is State.SWEEP:
                self._set_state(State.APPROACH, now_s)
            x, y = _to_robot(pose, *self._aim_odom)
            rng, brg = math.hypot(x, y), math.atan2(y, x)
            if rng <= p.stop_distance_m + p.stop_tolerance_m and abs(brg) > p.arrive_bearing_rad:
                # close enough but not facing the person: turn to face them first
                w = max(-p.max_turn_rad_s, min(p.max_turn_rad_s, p.turn_gain_1_s * brg))
                return 0.0, math.copysign(max(abs(w), p.min_turn_rad_s), brg)
            if rng <= p.stop_distance_m + p.stop_tolerance_m and not self._someone_at(x, y):
                # nobody where the aim point is: the evidence has gone (module docstring)
                self._event(now_s, "empty")
                hold_s = self._fusion.params.fusion.hold_s
                self._rejected.append((*self._aim_odom, now_s + hold_s, -1))
                self._aim_odom = None
                self._set_state(State.SWEEP, now_s)
                return 0.0, sweep_w
            if rng <= p.stop_distance_m + p.stop_tolerance_m:
                self._set_state(State.WAIT_RESPONSE, now_s)
                self._arrived_track = self._aim_track(pose)
                self._fresh_sounds.clear()
                self._event(now_s, "arrived")
                if robot.has("speaker"):
                    robot.speaker.play(HAPPY_SONG)
                if p.finish_on == "arrival":
                    self._done = True
                return 0.0, 0.0
            w = max(-p.max_turn_rad_s, min(p.max_turn_rad_s, p.turn_gain_1_s * brg))
            if abs(brg) > p.turn_first_rad:
                return 0.0, math.copysign(p.max_turn_rad_s, brg)
            turn = self._mirror_turn(now_s, pose, brg, sweep_w)
            if turn is not None:
                return 0.0, turn
            v = p.speed_gain_1_s * (rng - p.stop_distance_m)
            v = max(p.min_speed_m_s, min(p.max_speed_m_s, v)) * math.cos(brg)
            return v, w
        if st is State.WAIT_RESPONSE:
            playing = robot.has("speaker") and robot.speaker.is_playing()
            if playing:
                self._fresh_sounds.clear()
            elif self._responded(pose):
                self._set_state(State.ENGAGED, now_s)
                self._event(now_s, "engaged")
                if p.finish_on == "engaged":
                    self._done = True
                return 0.0, 0.0
            if now_s - self._state_since_s >= p.response_timeout_s:
                self._event(now_s, "gave_up")
                self._reject_current(now_s)
                if robot.has("speaker"):
                    robot.speaker.play(SAD_SONG)
                self._set_state(State.TURN_AWAY, now_s)
                self._turn_left_rad = p.turn_away_rad
                self._last_theta = pose.theta_rad
            return 0.0, 0.0
        if st is State.ENGAGED:
            if now_s - self._state_since_s >= p.engaged_hold_s:
                self._event(now_s, "ended")
                self._reject_current(now_s)
                self._set_state(State.SWEEP, now_s)
            return 0.0, 0.0
        # TURN_AWAY
        if self._last_theta is not None:
            self._turn_left_rad -= wrap_angle(pose.theta_rad - self._last_theta)
        self._last_theta = pose.theta_rad
        if (self._turn_left_rad > 0.0) != (p.turn_away_rad > 0.0) or abs(
            self._turn_left_rad
        ) < math.radians(2.0):
            self._aim_odom = None
            self._set_state(State.SWEEP, now_s)
            return 0.0, sweep_w
        return 0.0, math.copysign(p.max_turn_rad_s, self._turn_left_rad)

    def _mirror_turn(self, now_s: float, pose: Pose2D, brg: float, sweep_w: float) -> float | None:
        """The yaw rate of the mirror check (module docstring), or ``None`` to go on."""
        p = self.params
        if self._mirror_checked or p.resolve_mirror_turn_rad <= 0.0:
            return None
        if self._mirror_check is None:
            if not self._aim_ambiguous:
                return None
            side = brg if abs(brg) > math.radians(1.0) else sweep_w
            self._mirror_check = (now_s, pose.theta_rad, math.copysign(p.max_turn_rad_s, side))
        t0, theta0, w = self._mirror_check
        turned = abs(wrap_angle(pose.theta_rad - theta0))
        if turned >= p.resolve_mirror_turn_rad or now_s - t0 >= p.resolve_mirror_timeout_s:
            self._mirror_checked = True
            return None
        return w

    def _someone_at(self, x_m: float, y_m: float) -> bool:
        """A person at the robot-frame point: a leg track within ``leg_snap_m``, or fused
        evidence above the threshold in its cell in the latest cycle."""
        res = self.last_result
        if res is None:
            return False
        if any(
            math.hypot(tr.x_m - x_m, tr.y_m - y_m) < self.params.leg_snap_m
            for tr in self._person_legs(res)
        ):
            return True
        fused = self._cell_cues(res, x_m, y_m).get("fused", 0.0)
        return fused - res.threshold > self._fusion.params.fusion.eps

    def _responded(self, pose: Pose2D) -> bool:
        if self._aim_odom is None:
            return False
        x, y = _to_robot(pose, *self._aim_odom)
        brg = math.atan2(y, x)
        hit = any(
            abs(wrap_angle(s.bearing_rad - brg)) <= self.params.response_bearing_rad
            for s in self._fresh_sounds
        )
        self._fresh_sounds.clear()
        return hit

    def _blocked(self, robot: Robot) -> bool:
        """True when something is in the corridor ahead (module docstring)."""
        if not robot.has("ranges"):
            return False
        scan = robot.ranges.latest()
        if scan is None:
            return False
        p = self.params
        r = np.asarray(scan.ranges_m, dtype=np.float64)
        a = scan.angles_rad()
        ok = np.isfinite(r) & (r >= scan.range_min_m) & (r <= scan.range_max_m)
        if not ok.any():
            return False
        m = p.mounts.laser
        c, s = math.cos(m.theta_rad), math.sin(m.theta_rad)
        lx, ly = r[ok] * np.cos(a[ok]), r[ok] * np.sin(a[ok])
        x = m.x_m + c * lx - s * ly
        y = m.y_m + s * lx + c * ly
        hit = (x > 0.0) & (x < p.front_m + p.safety_distance_m) & (np.abs(y) < p.half_width_m)
        return bool(hit.any())
