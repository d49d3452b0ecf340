"""Paper 1's demonstration: select one of three Creates by looking at it, command it by a wave.

Couture-Beil, Vaughan & Mori (CRV 2010) had users pick one of three robots by looking at
it and send it to one of two zones by waving the left or right hand: 74 of 77 tasks
succeeded. This scenario re-runs that demonstration in the emulator.

**Room and robots.** A 7 x 10 m room (:func:`hwbridge.sim.scene.build_room`) centred on
the origin, a red and a green 2 m floor circle (:data:`RED_ZONE`, :data:`GREEN_ZONE`)
behind a row of three simulated Creates (:data:`HOMES`, 1.2 m apart, facing the user), each
running :class:`~hwbridge.behaviours.select_and_command.SelectAndCommand` with its own
:class:`~hwbridge.fleet.node.FleetNode` on a :class:`~hwbridge.fleet.sim.SimFleet`
(in-process transport, lock-step with the world: stepped to the world's time at each
control tick, frames and timers resolved at their own times in between).

**Participants** are drawn from a seeded population (parameters below): height, distance
from the robot row (``dist_min_m``..``dist_max_m``), gaze noise (each look misses the
camera by ``N(0, gaze_std)`` in yaw, ``gaze_std ~ U(0, gaze_std_max_deg)`` per
participant), wave timing (reaction to the glow, wave frequency and how long the arm is
kept up after the robot moves off) and impatience (with probability ``impatient_p`` a
participant turns to the next robot ``U(0, impatient_gap_s)`` after the robot moved off,
while the arm is still coming down; others wait ``U(1, 3)`` s). Participant ``p`` does the
paper's script: its first three tasks command each robot once (in a drawn order), two to
one zone and the third to the other; the rest are free tasks (a drawn robot and zone).

**One trial is one task** (trial ``i`` is task ``i % tasks_per_participant`` of
participant ``i // tasks_per_participant``; 77 trials = 7 participants x 11 tasks by
default), so the harness's success rate is the paper's per-task rate. A task after the
first starts with its *lead-in*: the participant's previous task replayed (same robot and
zone, unscored) up to the moment that robot drives off, so the impatient hand-over from
the previous robot, which caused the paper's three errors, is part of every task.
``onset_gate`` (default on) gives every robot's perception the wave-onset gate
(:class:`~hwbridge.perception.onset.OnsetGate`: a robot takes only a wave begun after it
saw the arm at rest since its election); ``-p onset_gate=false`` reproduces the runs
before it.

**The simulated user** is a :class:`~hwbridge.sim.person.Person` scripted in sim time: it
looks toward the chosen robot's camera (with gaze noise); when that robot glows (its LEDs,
ground truth) it waves, after its reaction time, the hand for the zone (left = red, right =
green) until the robot drives off (plus its arm-down delay). When no robot glows for
``patience_s`` (a *tie*: equal scores elect nobody, or no face seen) or the wrong one
glows, it looks again (a new gaze draw): that is how ties resolve here. A task whose robot
is still executing the previous command starts when that robot is back home.

**Scoring** (ground truth, the task phase after the lead-in): ``right_robot_selected``
(the first robot to glow is the target), ``right_zone_reached`` (the target's true
position entered the commanded zone), ``wrong_executions`` (commands taken by another
robot, or to the other zone), ``ties`` (periods of >= ``patience_s`` with nobody selected
while the user looked) and ``ties_resolved``, ``relooks``, ``time_to_select_s``,
``time_to_command_s``. Success: exactly the right command by the right robot, and it
reached its zone, within ``task_timeout_s``.

**Perception modes** (``-p perception=``): ``modelled`` (default: scores and gestures
drawn from the calibrated :mod:`hwbridge.perception.p1_modelled` model, 10 Hz control) or
``rendered`` (each robot's 640 x 480 camera rendered, Haar + optical flow on every frame,
30 Hz control). The mode is in the report's parameters and in every trial's detail.
``renderer`` (default ``tiny``: TinyRenderer, on which the face model of the modelled mode
and the marker noise were calibrated; ``auto``: EGL where present; ``egl``). EGL's images
differ from TinyRenderer's (lighting, anti-aliasing), so the rendered scores do too: the
looked-at robot's face score is ~27 % higher at 2 m (15.0 +- 0.4 against 11.8 +- 1.1
neighbours); on a CPU (Mesa's llvmpipe) EGL costs this mode as much CPU as TinyRenderer
(a 4 s rendered trial: 16.1 against 15.9 CPU seconds; EGL's work is mostly on llvmpipe's
own threads, which compete with the Haar searches), so it does not make it faster on two
cores. The
renderer that ran is in every rendered trial's detail (the modelled mode renders nothing
and always builds its world without the EGL plugin). Each world's first two EGL frames are
discarded (:class:`~hwbridge.sim.camera.SimCamera`); EGL draws only on the thread that
built the world, which is the trial's thread here (frames are rendered in the control
loop, only the Haar searches run on a worker thread).

**Localisation** (``-p localisation=``): ``markers`` (default) — each robot navigates on a
:class:`~hwbridge.perception.localiser.MarkerLocaliser` (EKF of odometry and ArUco marker
fixes, chi-square gated) started at its home pose; the room has 18 ``DICT_4X4_50`` markers
of 0.2 m on its walls at 1.2 m (:func:`add_wall_markers`, below the users' faces). The
localiser looks every 0.2 s of robot time (5 Hz: what a laptop running ArUco beside Haar
and optical flow keeps up with). Its fixes come, in the *rendered* mode, from ArUco on the
robot's rendered frames (the frames the face scorer already rendered), in the *modelled*
mode from :class:`~hwbridge.perception.marker_observers.ModelledMarkerObserver` (field of
view, range, incidence, image size, one occlusion ray, noise fit on the rendered
detector). ``odometry`` — dead reckoning from the home pose. ``track_scale`` (default 1)
is the sim Create's odometry track-width error (e.g. 1.04: a worn robot over-counting its
turns by 4 %), on top of the default encoder noise. ``arrival_error_m`` is the distance
between where the target robot believed it was and where it was when it entered the
commanded zone (its true position crossing the zone's edge: the scored task ends there);
``arrival_error_max_m`` is the worst such entry of any robot in the trial, lead-in
included. The localisation that ran is in every trial's detail.

**Physics rate** (``physics_hz``, default 60 Hz; PyBullet's usual 240 Hz is an option).
The room is flat and the robots cruise at 0.25 m/s, so the Create's drive does not need
240 Hz: on a 7.5 s course of straight runs, turns on the spot and arcs, the true pose at
60 Hz stays within 8 mm and 0.8 deg of the 240 Hz one (120 Hz: 3 mm, 0.2 deg;
``benchmarks/p1_demo_rtf.py --drive-rates 240 120 60``), far inside the zones' 1 m radius
and the localiser's centimetre errors. Control ticks (10 Hz modelled,
30 Hz rendered) and the 30 Hz camera fall on whole steps at 60 Hz; the Create's 66.7 Hz
bump/cliff switches sample at most once a step, i.e. at 60 Hz. The light bumper (``ranges``)
is sampled at the control rate, on the control ticks (the trial starts after 0.3 s of
settling, a whole number of control periods): its only reader is the navigator, once a
tick, so it reads a scan of that very step instead of one up to 15 ms old from the OI's
66.7 Hz stream. Together these are most of what makes the modelled mode fast (its cost is
the physics and the robots' per-step sensors, not the modelled perception).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from contextlib import ExitStack
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np
import numpy.typing as npt

from hwbridge.errors import ConfigError
from hwbridge.experiments.scenario import ParamValue, Scenario, Score, Setup, Trace, TrialContext
from hwbridge.experiments.stats import Reference
from hwbridge.robot import Robot
from hwbridge.runner import Behaviour, RunResult
from hwbridge.types import Pose2D

if TYPE_CHECKING:
    from hwbridge.perception.markers import MarkerMap
    from hwbridge.sim.scene import Room
    from hwbridge.sim.world import SimWorld

__all__ = [
    "GREEN_ZONE",
    "HOMES",
    "RED_ZONE",
    "SCENARIO",
    "P1Demo",
    "Participant",
    "add_wall_markers",
    "homes_facing",
    "task_plan",
]

ROOM_W_M, ROOM_D_M = 7.0, 10.0
#: Zone centres (world frame, m); the zones are 2 m circles.
RED_ZONE = (-2.0, 3.0)
GREEN_ZONE = (2.0, 3.0)
ZONE_RADIUS_M = 1.0
#: The robots' home positions: a row at y = 0.5 m facing -y (the user's side); in a trial
#: each robot is turned to face the participant (:func:`homes_facing`).
HOMES = (
    Pose2D(-1.2, 0.5, -math.pi / 2),
    Pose2D(0.0, 0.5, -math.pi / 2),
    Pose2D(1.2, 0.5, -math.pi / 2),
)
#: Each robot's parking spot inside a zone, relative to its centre (two robots may share a zone).
SLOTS = ((-0.45, 0.0), (0.0, 0.45), (0.45, 0.0))
NAMES = ("create1", "create2", "create3")
ZONES = ("red", "green")
#: Wall markers: offsets along each wall (m, from its middle), height and side of the
#: black square (m).
MARKER_OFFSETS = {
    "+y": (-2.6, -0.9, 0.9, 2.6),
    "-y": (-2.6, -0.9, 0.9, 2.6),
    "+x": (-3.5, -1.75, 0.0, 1.75, 3.5),
    "-x": (-3.5, -1.75, 0.0, 1.75, 3.5),
}
#: Marker centres 1.2 m up: in the 30°-up laptop camera's view (its lower edge is 6.6°
#: above level) from 0.8 m to the far walls; at 0.8 m the markers the robots face at home
#: and on the way to a zone fell below the frame. Still under the shortest user's face.
MARKER_HEIGHT_M = 1.2
MARKER_SIZE_M = 0.2


def add_wall_markers(world: SimWorld, room: Room) -> MarkerMap:
    """The p1_demo room's wall markers (ids 0-17, :data:`MARKER_OFFSETS`) and their map."""
    from hwbridge.perception.markers import MarkerMap
    from hwbridge.sim.scene import add_marker

    markers = []
    mid = 0
    for wall, offsets in MARKER_OFFSETS.items():
        for off in offsets:
            pose = room.wall_pose(wall, off, MARKER_HEIGHT_M)  # type: ignore[arg-type]
            markers.append(add_marker(world, mid, pose, MARKER_SIZE_M))
            mid += 1
    return MarkerMap.from_markers(markers)


def homes_facing(x_m: float, y_m: float) -> tuple[Pose2D, ...]:
    """The home poses turned to face a user standing at ``(x_m, y_m)``."""
    return tuple(Pose2D(h.x_m, h.y_m, math.atan2(y_m - h.y_m, x_m - h.x_m)) for h in HOMES)


@dataclass(frozen=True)
class Participant:
    """One simulated user, drawn from the population."""

    index: int
    height_m: float
    distance_m: float
    x_m: float
    gaze_std_rad: float
    reaction_s: float
    wave_hz: float
    arm_down_s: float
    impatient: bool
    plan: tuple[tuple[int, str], ...]


def _draw_participant(ctx: TrialContext, p: int) -> Participant:
    rng = np.random.default_rng([ctx.root_seed, 0x51, p])
    lo, hi = ctx.float_param("dist_min_m"), ctx.float_param("dist_max_m")
    if not (0.5 <= lo <= hi <= 4.5):
        raise ConfigError(f"need 0.5 <= dist_min_m <= dist_max_m <= 4.5, got {lo}, {hi}")
    hlo, hhi = ctx.float_param("height_min_m"), ctx.float_param("height_max_m")
    if not (1.3 <= hlo <= hhi <= 2.1):
        raise ConfigError(f"need 1.3 <= height_min_m <= height_max_m <= 2.1, got {hlo}, {hhi}")
    n = ctx.int_param("tasks_per_participant")
    return Participant(
        index=p,
        height_m=float(rng.uniform(hlo, hhi)),
        distance_m=float(rng.uniform(lo, hi)),
        x_m=float(rng.uniform(-0.5, 0.5)),
        gaze_std_rad=math.radians(float(rng.uniform(0.0, ctx.float_param("gaze_std_max_deg")))),
        reaction_s=float(rng.uniform(0.3, 0.9)),
        wave_hz=float(rng.uniform(1.0, 2.0)),
        arm_down_s=float(rng.uniform(0.0, ctx.float_param("arm_down_max_s"))),
        impatient=bool(rng.uniform() < ctx.float_param("impatient_p")),
        plan=task_plan(rng, n),
    )


def task_plan(rng: np.random.Generator, n: int) -> tuple[tuple[int, str], ...]:
    """The paper's script: each robot once (two to one zone, the third to the other), then
    ``n - 3`` free tasks; ``(robot index, zone)`` per task."""
    order = [int(i) for i in rng.permutation(3)]
    first = ZONES[int(rng.integers(2))]
    other = ZONES[1 - ZONES.index(first)]
    odd = int(rng.integers(3))
    plan = [(r, other if k == odd else first) for k, r in enumerate(order)]
    while len(plan) < n:
        plan.append((int(rng.integers(3)), ZONES[int(rng.integers(2))]))
    return tuple(plan[:n])


@dataclass
class _Leg:
    robot: int
    zone: str
    scored: bool
    start_s: float = math.nan
    first_selected: int | None = None
    t_selected: float = math.nan
    commands: list[tuple[float, int, str]] = field(default_factory=list)
    ties: int = 0
    ties_resolved: int = 0
    relooks: int = 0
    done_s: float = math.nan  # the target drove off with a command (or gave up)


#: How long the simulated person's arm takes to come down (``Person.wave``: 0.5 s), s.
_ARM_LOWER_S = 0.5


class _Director:
    """The user's script and the fleet's lock-step, run first at every control tick."""

    def __init__(self, setup: Setup, ctx: TrialContext, part: Participant, task: int) -> None:
        self.s = setup
        self.ctx = ctx
        self.part = part
        self.rng = np.random.default_rng([ctx.root_seed, 0x7A, part.index, task])
        legs = []
        if task > 0:
            r, z = part.plan[task - 1]
            legs.append(_Leg(r, z, scored=False))
        r, z = part.plan[task]
        legs.append(_Leg(r, z, scored=True))
        self.legs = legs
        self.leg_i = 0
        self.state = "gap"
        self.t_next = 0.5
        self.wave_side: str | None = None
        self.wave_start: float | None = None
        #: when the arm comes down after a command was taken (the user saw the robot drive
        #: off); kept across legs, so an impatient user who has already turned to the next
        #: robot still lowers it
        self.arm_down_at: float | None = None
        #: when the arm last lowered is down (sim s)
        self.arm_rest_at = -math.inf
        self.nobody_since: float | None = None
        self.tie_open = False
        self.done = False
        self.end_s = math.inf
        self.timeline: list[tuple[float, float, float, float, float]] = []
        self.patience_s = ctx.float_param("patience_s")
        self.task_timeout_s = ctx.float_param("task_timeout_s")
        self._n_cmd = [0, 0, 0]
        self._last_tick = -1.0
        #: ``(t_s, robot index, believed pose, true pose)`` when a robot driving to a zone
        #: enters it (its true position crosses the zone's edge)
        self.arrivals: list[tuple[float, int, Pose2D, Pose2D]] = []
        self._face_t: float | None = None
        self._face: tuple[tuple[float, float, float], tuple[float, ...]] = ((0.0,) * 3, (0.0,) * 3)

    def user_face(self, now: float) -> tuple[tuple[float, float, float], tuple[float, ...]]:
        """The user's face centre and forward vector (world frame) at this tick, read once
        for all robots (the user moves only between ticks and in :meth:`tick`, which runs
        before any robot's behaviour)."""
        if self._face_t != now:
            person = self.s.extra["person"]
            self._face = (person.face_center_world(), person.face_normal_world())
            self._face_t = now
        return self._face

    @property
    def leg(self) -> _Leg:
        return self.legs[self.leg_i]

    def glowing(self) -> list[int]:
        out = []
        for i, robot in enumerate(self.s.robots.values()):
            if any(st.on for st in robot.leds.state().values()):
                out.append(i)
        return out

    def look(self, now: float) -> None:
        person = self.s.extra["person"]
        cam = self.s.extra["cameras"][self.leg.robot]
        cx, cy, cz = cam.pose()[0]
        fx, fy, _ = person.face_center_world()
        e = float(self.rng.normal(0.0, self.part.gaze_std_rad))
        dx, dy = cx - fx, cy - fy
        c, s = math.cos(e), math.sin(e)
        person.look_at(fx + c * dx - s * dy, fy + s * dx + c * dy, cz)

    def tick(self, now: float) -> None:
        if now <= self._last_tick:
            return
        self._last_tick = now
        self._face_t = None  # the user may move in this tick
        self.s.extra["fleet"].step(now)
        if self.done:
            return
        behs = self.s.extra["behaviours"]
        # commands taken since the last tick
        for i, b in enumerate(behs):
            for ev in b.commands[self._n_cmd[i] :]:
                self.leg.commands.append((ev.t_s, i, ev.zone))
            self._n_cmd[i] = len(b.commands)
        sel = [i for i, b in enumerate(behs) if b.node.selected]
        glow = self.glowing()
        person = self.s.extra["person"]
        leg = self.leg
        self.timeline.append(
            (
                now,
                float(sel[0] + 1) if sel else 0.0,
                float(leg.robot + 1),
                float(len(self.leg.commands) and self.leg.commands[-1][1] + 1),
                1.0 if self.wave_side == "left" else (2.0 if self.wave_side == "right" else 0.0),
            )
        )
        if self.wave_side is not None and self.arm_down_at is not None and now >= self.arm_down_at:
            self._lower_arm(person, now)
            self.wave_side, self.arm_down_at = None, None
        if self.state == "gap":
            # the user waits for the chosen robot to be back (a task may pick the robot
            # that is still executing the previous command)
            if now >= self.t_next and not behs[leg.robot].busy:
                leg.start_s = now
                self.look(now)
                self.state = "looking"
                self.nobody_since = now
            return
        if now - leg.start_s > self.task_timeout_s:
            self._end_leg(now)
            return
        if leg.commands:
            t_cmd = leg.commands[0][0]
            # the user sees a robot drive off: the arm comes down after arm_down_s (above,
            # on every tick from now on, whichever robot the user turns to meanwhile)
            if self.wave_side is not None and self.arm_down_at is None:
                self.arm_down_at = t_cmd + self.part.arm_down_s
                if now >= self.arm_down_at:
                    self._lower_arm(person, now)
                    self.wave_side, self.arm_down_at = None, None
            if self.state != "handing_over":
                self.state = "handing_over"
                leg.done_s = t_cmd
            if self.wave_side is None or self.part.impatient:
                self._end_leg(now)
            return
        if glow and leg.first_selected is None:
            leg.first_selected, leg.t_selected = glow[0], now
        if self.state == "looking":
            if glow == [leg.robot]:
                if self.tie_open:
                    leg.ties_resolved += 1
                    self.tie_open = False
                self.state = "reacting"
                # a user lowering the arm (a retry) reacts once it is down: a wave does not
                # restart halfway down
                self.t_next = max(now, self.arm_rest_at) + self.part.reaction_s
                return
            if glow:
                self.nobody_since = None
                if now - leg.start_s > self.patience_s * (leg.relooks + 1):
                    leg.relooks += 1
                    self.look(now)
                return
            if self.nobody_since is None:
                self.nobody_since = now
            if now - self.nobody_since >= self.patience_s:
                if not self.tie_open:
                    leg.ties += 1
                    self.tie_open = True
                leg.relooks += 1
                self.nobody_since = now
                self.look(now)
            return
        if self.state == "reacting" and now >= self.t_next:
            side = "left" if leg.zone == "red" else "right"
            person.wave(side, now, frequency_hz=self.part.wave_hz)
            self.wave_side, self.wave_start = side, now
            self.arm_down_at = None
            self.state = "waving"
            return
        if self.state == "waving" and now - (self.wave_start or now) > 6.0:
            # the robot did not take the command in 6 s: lower the arm, look again
            self._lower_arm(person, now)
            self.wave_side = None
            self.state = "looking"
            self.nobody_since = now
            leg.relooks += 1
            self.look(now)

    def _lower_arm(self, person: Any, now: float) -> None:
        """The user lowers the waving arm (over :data:`_ARM_LOWER_S`, the person model's)."""
        person.stop_waving(now)
        self.arm_rest_at = now + _ARM_LOWER_S

    def _end_leg(self, now: float) -> None:
        leg = self.leg
        if math.isnan(leg.done_s):
            leg.done_s = now
        if not leg.scored:
            self.leg_i += 1
            self.state = "gap"
            gap = self.ctx.float_param("impatient_gap_s")
            self.t_next = now + (
                float(self.rng.uniform(0.0, gap))
                if self.part.impatient
                else float(self.rng.uniform(1.0, 3.0))
            )
            self.nobody_since = None
            self.tie_open = False
            return
        # the scored leg: keep running until the target reaches its zone (or time is up)
        self.state = "settling"
        self.end_s = now + self.ctx.float_param("drive_timeout_s")

    def finished(self, now: float) -> bool:
        if self.state == "settling" and (now >= self.end_s or self.s.extra["reached"]()):
            self.done = True
        return self.done


@dataclass
class _Directed:
    """A robot's behaviour that ends with the director (the first one also ticks it); it
    also records, for scoring, where the robot believed it was when it entered the zone it
    was sent to."""

    inner: Any
    director: _Director
    ticks_director: bool
    index: int = 0
    pose_source: Any = None
    truth: Any = None
    requires: tuple[str, ...] = ("drive", "leds")
    #: called with the tick's time after the director's tick, before any robot's
    #: (the rendered perceptions' frame prefetch: see ``P1Demo.behaviours``)
    prefetchers: Sequence[Any] = ()
    _entered: bool = False

    def start(self, robot: Robot, now_s: float) -> None:
        self.inner.start(robot, now_s)

    def step(self, robot: Robot, now_s: float) -> bool:
        from hwbridge.behaviours.select_and_command import Phase

        if self.ticks_director:
            self.director.tick(now_s)
            for prefetch in self.prefetchers:
                prefetch(now_s)
        self.inner.step(robot, now_s)
        going = self.inner.phase is Phase.GOING and self.inner.commands
        if not going:
            self._entered = False
        elif not self._entered and self.truth is not None:
            g = self.truth()
            if _in_zone(g.x_m, g.y_m, self.inner.commands[-1].zone):
                self._entered = True
                src = self.pose_source
                est = src.pose if hasattr(src, "pose") else src.update(robot, now_s)
                if est is not None:
                    self.director.arrivals.append((now_s, self.index, est, g))
        return self.director.finished(now_s)

    def finish(self, robot: Robot, now_s: float) -> None:
        self.inner.finish(robot, now_s)


def _in_zone(x: float, y: float, zone: str) -> bool:
    cx, cy = RED_ZONE if zone == "red" else GREEN_ZONE
    return math.hypot(x - cx, y - cy) <= ZONE_RADIUS_M


class P1Demo(Scenario):
    """See the module docstring."""

    name = "p1_demo"
    description = (
        "paper 1's demo: a user selects one of three Creates by looking at it and sends it "
        "to the red or green zone by waving; one trial = one task; scored from ground truth"
    )
    variants = ("sim",)
    params: Mapping[str, ParamValue] = {
        "perception": "modelled",
        "localisation": "markers",
        "track_scale": 1.0,
        "renderer": "tiny",
        "model_path": "",
        "tasks_per_participant": 11,
        "dist_min_m": 1.0,
        "dist_max_m": 4.0,
        "height_min_m": 1.55,
        "height_max_m": 1.95,
        "gaze_std_max_deg": 8.0,
        "arm_down_max_s": 1.5,
        "impatient_p": 0.3,
        "impatient_gap_s": 0.5,
        "onset_gate": True,
        "patience_s": 3.0,
        "task_timeout_s": 25.0,
        "drive_timeout_s": 25.0,
        "timeout_s": 90.0,
        "physics_hz": 60.0,
    }
    reference = Reference.paper(74, 77, "Couture-Beil, Vaughan & Mori, CRV 2010: 74/77 tasks")
    default_trials = 77

    def control_rate_hz(self, ctx: TrialContext) -> float:
        return 30.0 if ctx.param("perception") == "rendered" else 10.0

    def build(self, ctx: TrialContext, stack: ExitStack) -> Setup:
        from hwbridge.fleet.sim import SimFleet
        from hwbridge.sim.camera import SimCamera
        from hwbridge.sim.person import Appearance, Person, random_appearance
        from hwbridge.sim.robot import open_sim_create
        from hwbridge.sim.scene import Circle, add_floor_zone, build_room
        from hwbridge.sim.world import SimWorld

        mode = ctx.param("perception")
        if mode not in ("modelled", "rendered"):
            raise ConfigError(f"perception must be 'modelled' or 'rendered', got {mode!r}")
        loc = ctx.param("localisation")
        if loc not in ("markers", "odometry"):
            raise ConfigError(f"localisation must be 'markers' or 'odometry', got {loc!r}")
        renderer = str(ctx.param("renderer"))
        if renderer not in ("tiny", "egl", "auto"):
            raise ConfigError(f"renderer must be 'tiny', 'egl' or 'auto', got {renderer!r}")
        track_scale = ctx.float_param("track_scale")
        if not 0.8 <= track_scale <= 1.2:
            raise ConfigError(f"track_scale must be in [0.8, 1.2], got {track_scale}")
        n = ctx.int_param("tasks_per_participant")
        if n < 1:
            raise ConfigError("tasks_per_participant must be >= 1")
        part = _draw_participant(ctx, ctx.index // n)
        task = ctx.index % n
        world = stack.enter_context(
            SimWorld(
                seed=ctx.seed,
                physics_hz=ctx.float_param("physics_hz"),
                # nothing renders in the modelled mode: no EGL plugin (its load and its
                # per-step work made the modelled mode ~15 % slower per CPU second)
                renderer=renderer if mode == "rendered" else "tiny",  # type: ignore[arg-type]
            )
        )
        room = build_room(world, ROOM_W_M, ROOM_D_M)
        marker_map = add_wall_markers(world, room)
        add_floor_zone(world, Circle(RED_ZONE, ZONE_RADIUS_M), (0.85, 0.1, 0.1), name="red")
        add_floor_zone(world, Circle(GREEN_ZONE, ZONE_RADIUS_M), (0.1, 0.7, 0.2), name="green")
        robots: dict[str, Robot] = {}
        homes = homes_facing(part.x_m, HOMES[1].y_m - part.distance_m)
        for name, home in zip(NAMES, homes, strict=True):
            robots[name] = stack.enter_context(
                open_sim_create(
                    world,
                    name=name,
                    pose=home,
                    odom_noise=True,
                    effective_track_scale=track_scale,
                    # the navigator reads the light bumper once a control tick (and
                    # nothing else does): sample it then, not at the stream's 66.7 Hz
                    ir_rate_hz=self.control_rate_hz(ctx),
                )
            )
        app = random_appearance(np.random.default_rng([ctx.root_seed, 0xA9, part.index]))
        app = Appearance(
            part.height_m, app.shirt_rgba, app.trousers_rgba, app.shirt_name, app.trousers_name
        )
        person = Person(
            world,
            part.x_m,
            HOMES[1].y_m - part.distance_m,
            math.pi / 2,
            appearance=app,
            name=f"participant{part.index}",
        )
        # settle; 0.3 s is a whole number of control periods, so the light bumper's samples
        # fall on the control ticks
        world.run_for(0.3)
        pool = None
        if mode == "rendered":
            from concurrent.futures import ThreadPoolExecutor

            # one worker: the three robots' Haar searches in turn, beside the main thread's
            # rendering (OpenCV's own threads split each search over the cores)
            pool = stack.enter_context(ThreadPoolExecutor(1, thread_name_prefix="p1-haar"))
        fleet = SimFleet((1, 2, 3), seed=ctx.seed % (1 << 32))
        cams = [r.device("camera", SimCamera) for r in robots.values()]
        truth = {name: r.drive.ground_truth for name, r in robots.items()}  # type: ignore[attr-defined]
        setup = Setup(robots, truth, world=world)
        setup.extra.update(
            {
                "fleet": fleet,
                "person": person,
                "cameras": cams,
                "participant": part,
                "task": task,
                "mode": mode,
                "localisation": loc,
                "marker_map": marker_map,
                "homes": homes,
                "haar_pool": pool,
            }
        )
        return setup

    def _perception(self, setup: Setup, ctx: TrialContext, i: int, director: _Director) -> Any:
        from hwbridge.perception.onset import OnsetGate

        gate = OnsetGate() if ctx.bool_param("onset_gate") else None
        if ctx.param("perception") == "rendered":
            from hwbridge.behaviours.select_and_command import RenderedPerception
            from hwbridge.perception.gesture import GestureRecognizer

            return RenderedPerception(recognizer=GestureRecognizer(onset_gate=gate))
        from hwbridge.perception.p1_modelled import (
            ModelledPerception,
            P1PerceptionModel,
            UserView,
            user_view,
        )

        path = str(ctx.param("model_path")) or None
        model = setup.extra.get("model") or P1PerceptionModel.load(path)
        setup.extra["model"] = model
        cam = setup.extra["cameras"][i]

        client = setup.world.client
        k = cam.intrinsics
        last: list[Any] = [None, None]  # (time, view): face_score and gesture share a tick's

        def view(now: float) -> UserView:
            if last[0] == now:
                return last[1]  # type: ignore[no-any-return]
            pos, q = cam.pose()
            cx, cy, _ = pos
            face, (nx, ny, _) = director.user_face(now)
            fx, fy, _ = face
            cam_yaw = math.atan2(2 * (q[3] * q[2] + q[0] * q[1]), 1 - 2 * (q[1] ** 2 + q[2] ** 2))
            # the face's image row (SimCamera.project's arithmetic on the pose read above):
            # the vertical field of view
            r = np.asarray(client.getMatrixFromQuaternion(q), dtype=np.float64).reshape(3, 3)
            p = r.T @ (np.asarray(face, dtype=np.float64) - np.asarray(pos, dtype=np.float64))
            if p[0] <= 1e-9:
                elev = math.pi / 2
            else:
                v_px = k.cy_px - k.fy_px * p[2] / p[0]
                elev = math.atan((k.cy_px - v_px) / k.fy_px)
            out = user_view(
                (cx, cy),
                cam_yaw,
                (fx, fy),
                (nx, ny),
                director.wave_side,
                director.wave_start,
                elev,
            )
            last[0], last[1] = now, out
            return out

        rng = np.random.default_rng([ctx.root_seed, 0xF0, ctx.index, i])
        return ModelledPerception(model, view, rng, onset_gate=gate)

    def _pose_source(self, setup: Setup, ctx: TrialContext, i: int, robot: Robot) -> Any:
        """Robot ``i``'s map pose source: the marker localiser (observations rendered or
        modelled, as the perception mode) or dead reckoning, from its home pose."""
        from hwbridge.behaviours.zone_navigation import OdometryPose

        home = setup.extra["homes"][i]
        if setup.extra["localisation"] == "odometry":
            return OdometryPose(home)
        from hwbridge.perception.localiser import MarkerLocaliser

        mmap = setup.extra["marker_map"]
        observer = None
        if setup.extra["mode"] == "modelled":
            from hwbridge.perception.marker_observers import (
                ModelledMarkerObserver,
                sim_occlusion_test,
            )
            from hwbridge.sim.robot import sim_body

            cam = setup.extra["cameras"][i]
            observer = ModelledMarkerObserver(
                mmap,
                cam.pose,
                cam.width,
                cam.height,
                cam.intrinsics.fx_px,
                np.random.default_rng([ctx.root_seed, 0x3A, ctx.index, i]),
                occluded=sim_occlusion_test(setup.world, [sim_body(robot).uid]),
            )
        return MarkerLocaliser(mmap, initial_pose=home, observer=observer)

    def behaviours(self, setup: Setup, ctx: TrialContext) -> Sequence[tuple[Robot, Behaviour]]:
        from hwbridge.behaviours.select_and_command import P1Params, SelectAndCommand, ZoneNavigator
        from hwbridge.behaviours.selection_feedback import FeedbackParams

        part: Participant = setup.extra["participant"]
        director = _Director(setup, ctx, part, setup.extra["task"])
        fleet = setup.extra["fleet"]
        behs, pairs, sources = [], [], []
        for i, robot in enumerate(setup.robots.values()):
            cx, cy = SLOTS[i]
            params = P1Params(
                red_zone_xy=(RED_ZONE[0] + cx, RED_ZONE[1] + cy),
                green_zone_xy=(GREEN_ZONE[0] + cx, GREEN_ZONE[1] + cy),
                zone_radius_m=ZONE_RADIUS_M,
                feedback=FeedbackParams(seed=ctx.seed % (1 << 31) + i),
            )
            src = self._pose_source(setup, ctx, i, robot)
            beh = SelectAndCommand(
                fleet.nodes[i + 1],
                self._perception(setup, ctx, i, director),
                setup.extra["homes"][i],
                params,
                navigator=ZoneNavigator(src, params.nav, params.arrive_tol_m),
            )
            behs.append(beh)
            sources.append(src)
            truth = setup.ground_truth[NAMES[i]]
            pairs.append((robot, _Directed(beh, director, i == 0, i, pose_source=src, truth=truth)))
        pool = setup.extra.get("haar_pool")
        if pool is not None:
            # every camera's frame of a tick is rendered after the director's tick and before
            # any robot acts, its Haar search started on the pool (OpenCV runs while the next
            # frame renders); the robots' acts within a tick change nothing another robot's
            # camera sees (they face the user, their neighbours are beside them, and nothing
            # moves before the next physics step), so the frames are the same as rendered
            # in each robot's own tick
            def _prefetcher(beh: Any, robot: Robot) -> Any:
                return lambda now: beh.perception.prefetch(robot, now, beh.phase, pool)

            pairs[0][1].prefetchers = [
                _prefetcher(b, r) for b, r in zip(behs, setup.robots.values(), strict=True)
            ]
        setup.extra["behaviours"] = behs
        setup.extra["pose_sources"] = sources
        setup.extra["director"] = director
        target = director.legs[-1]

        def reached() -> bool:
            scored = director.legs[-1]
            if not scored.commands:
                return False
            name = NAMES[scored.robot]
            g = setup.ground_truth[name]()
            return _in_zone(g.x_m, g.y_m, scored.zone)

        setup.extra["reached"] = reached
        setup.extra["target"] = target
        return pairs

    def score(
        self, setup: Setup, ctx: TrialContext, run: RunResult, traces: Mapping[str, Trace]
    ) -> Score:
        director: _Director = setup.extra["director"]
        leg = director.legs[-1]
        world_traces = setup.extra.get("world_tracks", {})
        reached = False
        t0 = leg.start_s
        wrong = 0
        right_cmd = 0
        for _t, who, zone in leg.commands:
            if who == leg.robot and zone == leg.zone:
                right_cmd += 1
            else:
                wrong += 1
        if right_cmd:
            reached = bool(setup.extra["reached"]())
        first_cmd = leg.commands[0][0] if leg.commands else math.nan
        arrival_err = math.nan
        for t, who, est, truth in director.arrivals:
            if who == leg.robot and t >= first_cmd:
                arrival_err = est.distance_to(truth)
                break
        errs = [est.distance_to(truth) for _, _, est, truth in director.arrivals]
        fixes = sum(
            src.stats.fixes_accepted for src in setup.extra["pose_sources"] if hasattr(src, "stats")
        )
        metrics = {
            "right_robot_selected": float(leg.first_selected == leg.robot),
            "right_zone_reached": float(reached),
            "wrong_executions": float(wrong),
            "ties": float(leg.ties),
            "ties_resolved": float(leg.ties_resolved),
            "relooks": float(leg.relooks),
            "time_to_select_s": leg.t_selected - t0,
            "time_to_command_s": first_cmd - t0,
            "participant": float(director.part.index),
            "distance_m": director.part.distance_m,
            "impatient": float(director.part.impatient),
            "lead_in_commands": float(len(director.legs[0].commands))
            if len(director.legs) > 1
            else 0.0,
            "arrival_error_m": arrival_err,
            "arrival_error_max_m": max(errs) if errs else math.nan,
            "marker_fixes": float(fixes),
        }
        ok = right_cmd == 1 and wrong == 0 and reached
        first = None if leg.first_selected is None else leg.first_selected + 1
        mode = setup.extra["mode"]
        drawn = f" [{setup.world.renderer_name}]" if mode == "rendered" else ""
        detail = (
            f"[{mode}]{drawn} [{setup.extra['localisation']}] participant {director.part.index} "
            f"task {setup.extra['task']}: "
            f"robot {leg.robot + 1} -> {leg.zone}; "
            + (
                "done"
                if ok
                else (
                    f"first selected {first}, "
                    f"{right_cmd} right / {wrong} wrong commands, zone reached {reached}"
                )
            )
        )
        out: dict[str, Trace] = dict(world_traces)
        out["selection"] = Trace.timeline(
            ("t_s", "selected_robot", "target_robot", "last_command_robot", "wave_side"),
            director.timeline or [(0.0, 0.0, 0.0, 0.0, 0.0)],
        )
        for name, tr in _world_tracks(traces, setup).items():
            out[name] = tr
        return Score(ok, metrics, detail, out)

    def overlays(self, params: Mapping[str, ParamValue]) -> dict[str, npt.NDArray[np.float64]]:
        a = np.linspace(0.0, 2 * math.pi, 73)
        out = {}
        for name, (cx, cy) in (("red zone", RED_ZONE), ("green zone", GREEN_ZONE)):
            out[name] = np.column_stack(
                [cx + ZONE_RADIUS_M * np.cos(a), cy + ZONE_RADIUS_M * np.sin(a)]
            )
        return out


def _world_tracks(traces: Mapping[str, Trace], setup: Setup) -> dict[str, Trace]:
    """Each robot's ground truth in the world frame (the recorder's is zeroed at the start)."""
    out = {}
    for i, name in enumerate(NAMES):
        gt = traces.get(f"{name}/ground_truth")
        if gt is None or len(gt) == 0:
            continue
        h = setup.extra["homes"][i]
        c, s = math.cos(h.theta_rad), math.sin(h.theta_rad)
        x, y = gt.column("x_m"), gt.column("y_m")
        data = np.column_stack(
            [
                gt.column("t_s"),
                h.x_m + c * x - s * y,
                h.y_m + s * x + c * y,
                gt.column("theta_rad") + h.theta_rad,
            ]
        )
        out[f"{name}/world"] = Trace("trajectory", gt.columns, data)
    return out


SCENARIO = P1Demo()
