"""Paper 1's robot: be selected by a look, take a command by a wave, drive to a zone.

Couture-Beil, Vaughan & Mori (CRV 2010): every robot scores the user's face in its own
camera (the neighbour count of the frontal-face Haar cluster); the robots elect the one
with the highest score over a ring; the elected robot glows and listens for a wave — left
hand sends it to one zone, right hand to the other — and then goes there. A robot that is
not selected is dark and idle, and its gesture history is cleared (the paper's own fix for
its three wrong executions: a robot selected just after a wave meant for another robot
must not see the tail of that wave).

:class:`SelectAndCommand` is that robot's behaviour, per robot, each tick of the robot's
clock:

1. ``perception.face_score(robot, now)``, held at its highest over ``score_hold_s`` ->
   :meth:`FleetNode.set_score` (0 while the robot is executing a command: a busy robot
   does not stand for election);
2. ``selected = node.selected``; :class:`~hwbridge.behaviours.selection_feedback.SelectionFeedback`
   glows while selected, dark otherwise;
3. while selected and idle: ``perception.gesture(robot, now)``; ``wave_left`` -> drive to
   the red zone, ``wave_right`` -> the green zone (:class:`P1Params`); while not selected
   (or busy) the recogniser is reset;
4. executing: the navigator drives to the zone's centre, waits ``dwell_s`` there, drives
   back to the robot's home pose and faces the user's side again; then idle.

It uses only the :class:`~hwbridge.robot.Robot` interface (drive, optional LEDs/speaker,
camera through the perception), the ``now_s`` the runner passes, and a
:class:`~hwbridge.fleet.node.FleetNode`. The node is stepped by its owner: a
:class:`~hwbridge.fleet.sim.SimFleet` in lock-step simulation, :meth:`FleetNode.start` on
a wall clock. Perception is behind :class:`P1Perception`: :class:`RenderedPerception` runs
Haar + optical flow on the robot's camera frames; the *modelled* perception of
:mod:`hwbridge.perception.p1_modelled` draws both from calibrated models.

Navigation is behind :class:`Navigator`; the default, :class:`ZoneNavigator`, is
:class:`~hwbridge.behaviours.zone_navigation.GoTo` (free-heading obstacle avoidance on the
light bumper and bumps) on a pluggable pose source: dead reckoning from the home pose by
default, or the ArUco :class:`~hwbridge.perception.localiser.MarkerLocaliser`.
"""

from __future__ import annotations

import collections
import enum
import logging
import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Protocol, runtime_checkable

from hwbridge.behaviours.selection_feedback import FeedbackParams, SelectionFeedback
from hwbridge.behaviours.zone_navigation import (
    GoTo,
    NavParams,
    ObstacleMemory,
    OdometryPose,
    PoseSource,
)
from hwbridge.errors import ConfigError
from hwbridge.robot import Robot
from hwbridge.types import Pose2D

if TYPE_CHECKING:
    from concurrent.futures import Executor, Future

    from hwbridge.fleet.node import FleetNode
    from hwbridge.perception.face import FaceScorer, FaceSearch
    from hwbridge.perception.face_tracker import TrackedFace
    from hwbridge.perception.gesture import GestureRecognizer
    from hwbridge.types import Image

__all__ = [
    "ZONE_FOR_GESTURE",
    "ActivityAware",
    "CommandEvent",
    "Navigator",
    "P1Params",
    "P1Perception",
    "Phase",
    "RenderedPerception",
    "SelectAndCommand",
    "ZoneNavigator",
]

_log = logging.getLogger(__name__)

#: The paper's mapping: wave the left hand for one zone, the right hand for the other.
ZONE_FOR_GESTURE = {"wave_left": "red", "wave_right": "green"}


@dataclass(frozen=True)
class P1Params:
    """Parameters of :class:`SelectAndCommand`.

    Attributes:
        red_zone_xy, green_zone_xy: zone centres, world frame, metres (the p1_demo room's).
        zone_radius_m: the zones are 2 m circles (radius 1 m), as in issue #8.
        arrive_tol_m: a goal is reached within this distance, metres (well inside a zone).
        dwell_s: time spent in the zone before returning, seconds.
        nav: the navigator's parameters (speed, clearance, bump back-off).
        busy_score_zero: a robot executing a command reports score 0 (does not stand).
        score_hold_s: the score put to the election is the highest of the last
            ``score_hold_s`` seconds (0 = this tick's only). The cascade misses a face on
            single frames (a score of 0 for one frame); without a hold each miss drops the
            selection and with it the gesture history, and a 1 s gesture window is never
            filled. 0.5 s bridges such misses; looking away takes that much longer to
            hand the selection over.
        feedback: LED glow / song parameters.
    """

    red_zone_xy: tuple[float, float] = (-2.0, 3.0)
    green_zone_xy: tuple[float, float] = (2.0, 3.0)
    zone_radius_m: float = 1.0
    arrive_tol_m: float = 0.1
    dwell_s: float = 1.0
    nav: NavParams = field(default_factory=NavParams)
    busy_score_zero: bool = True
    score_hold_s: float = 0.5
    feedback: FeedbackParams = field(default_factory=FeedbackParams)

    def __post_init__(self) -> None:
        for name in ("zone_radius_m", "arrive_tol_m"):
            v = getattr(self, name)
            if not (v > 0 and math.isfinite(v)):
                raise ConfigError(f"{name} must be finite and > 0, got {v!r}")
        if self.arrive_tol_m >= self.zone_radius_m:
            raise ConfigError("arrive_tol_m must be smaller than the zone radius")
        if not (self.score_hold_s >= 0 and math.isfinite(self.score_hold_s)):
            raise ConfigError(f"score_hold_s must be finite and >= 0, got {self.score_hold_s!r}")
        if not (self.dwell_s >= 0 and math.isfinite(self.dwell_s)):
            raise ConfigError(f"dwell_s must be finite and >= 0, got {self.dwell_s!r}")

    def zone_xy(self, zone: str) -> tuple[float, float]:
        """Centre of zone ``"red"`` or ``"green"``."""
        if zone == "red":
            return self.red_zone_xy
        if zone == "green":
            return self.green_zone_xy
        raise ConfigError(f"unknown zone {zone!r}")


class P1Perception(Protocol):
    """What the behaviour needs to see: a face score and gesture decisions."""

    def face_score(self, robot: Robot, now_s: float) -> int:
        """This tick's face score (neighbour count of the tracked user's face; 0 = none)."""
        ...

    def gesture(self, robot: Robot, now_s: float) -> str | None:
        """``"wave_left"`` / ``"wave_right"`` when a command is decided this tick, else
        ``None``. Called only while the robot is selected and idle."""
        ...

    def reset_gesture(self) -> None:
        """Clear the gesture history (the robot is not listening)."""
        ...


@runtime_checkable
class ActivityAware(Protocol):
    """A perception told what the robot is doing at the start of each tick, so that it can
    skip work nobody needs (:meth:`SelectAndCommand.step` calls it when it is one)."""

    def set_activity(self, phase: Phase) -> None:
        """The robot's phase as this tick starts."""
        ...


class RenderedPerception:
    """Haar face score + optical-flow gesture recognition on the robot's camera frames.

    New frames (by stamp) go to the :class:`~hwbridge.perception.face.FaceScorer`; while
    listening, the same frame and the tracked face go to the
    :class:`~hwbridge.perception.gesture.GestureRecognizer`. A decision other than ``none``
    is a command.

    What runs depends on the robot's phase (:class:`ActivityAware`): while listening, every
    frame is scored (the gesture recogniser needs the camera's rate and the tracked face
    on each frame); while idle (standing for election), a frame is scored at most every
    ``idle_period_s`` of robot time and the score held in between (the election takes the
    highest score of the last ``score_hold_s`` = 0.5 s, so 10 Hz still gives it 5 scores);
    while executing a command nothing is scored (the robot does not stand: its score is 0)
    and the face track is dropped (the user is out of view while it drives). A frame that
    is not scored is not asked for, so a sim camera does not render it. Without
    :meth:`set_activity` calls every frame is scored, as while listening.

    Both cores: :meth:`prefetch` (called by whoever ticks several robots, before their
    ticks) renders the frame this tick will score and starts its Haar search on an
    executor, so that one robot's search (OpenCV, which releases the GIL) runs while the
    next robot's frame renders; :meth:`face_score` then tracks that search's result. The
    search does not touch the tracker and is used only if the tracker has not changed
    since and the tick scores that very frame (else it is searched again, as without
    prefetching), so prefetching changes no score.

    Args:
        scorer, recognizer: the face scorer and gesture recogniser (defaults: their
            defaults).
        idle_period_s: least time between scored frames while idle, seconds (0: every
            frame).
    """

    requires: tuple[str, ...] = ("camera",)

    def __init__(
        self,
        scorer: FaceScorer | None = None,
        recognizer: GestureRecognizer | None = None,
        idle_period_s: float = 0.1,
    ) -> None:
        from hwbridge.perception.face import FaceScorer
        from hwbridge.perception.gesture import GestureRecognizer

        if not (idle_period_s >= 0 and math.isfinite(idle_period_s)):
            raise ConfigError(f"idle_period_s must be finite and >= 0, got {idle_period_s!r}")
        self.scorer = scorer or FaceScorer()
        self.recognizer = recognizer or GestureRecognizer()
        self.idle_period_s = float(idle_period_s)
        self._stamp: float | None = None
        self._score = 0
        self._face: TrackedFace | None = None
        self._img: Image | None = None
        self._fresh = False
        self._phase: Phase | None = None
        self._next_idle_s = -math.inf
        self._pending: tuple[float, int, Future[FaceSearch]] | None = None
        #: frames scored so far
        self.frames_scored = 0

    def _wants_frame(self, phase: Phase | None, now_s: float) -> bool:
        if phase in (Phase.GOING, Phase.DWELLING, Phase.RETURNING):
            return False
        return not (phase is Phase.IDLE and now_s < self._next_idle_s)

    def prefetch(self, robot: Robot, now_s: float, phase: Phase, executor: Executor) -> None:
        """Render the frame a tick at ``now_s`` in ``phase`` would score and start its
        search on ``executor`` (see the class docstring); nothing when it scores none."""
        self._settle()
        if not self._wants_frame(phase, now_s):
            return
        img = robot.camera.latest()
        if img is None or img.stamp_s == self._stamp:
            return
        job = executor.submit(self.scorer.search, img, img.stamp_s)
        self._pending = (img.stamp_s, self.scorer.state_token, job)

    def _settle(self) -> FaceSearch | None:
        """Wait for a prefetched search (the scorer is not shared between threads)."""
        if self._pending is None:
            return None
        found = self._pending[2].result()
        return found

    def set_activity(self, phase: Phase) -> None:
        busy = phase in (Phase.GOING, Phase.DWELLING, Phase.RETURNING)
        was_busy = self._phase in (Phase.GOING, Phase.DWELLING, Phase.RETURNING)
        if busy and not was_busy:
            self._settle()
            self.scorer.reset()
            self._score, self._face, self._img = 0, None, None
        self._phase = phase

    def _frame(self, robot: Robot, now_s: float) -> None:
        self._fresh = False
        found = self._settle()
        pending, self._pending = self._pending, None
        if not self._wants_frame(self._phase, now_s):
            return
        img = robot.camera.latest()
        if img is None or img.stamp_s == self._stamp:
            return
        self._next_idle_s = now_s + self.idle_period_s - 1e-9
        self._stamp = img.stamp_s
        if (
            found is not None
            and pending is not None
            and pending[0] == img.stamp_s
            and pending[1] == self.scorer.state_token
        ):
            obs = self.scorer.commit(found, img.stamp_s)
        else:
            obs = self.scorer.update(img, img.stamp_s)
        self.frames_scored += 1
        self._score, self._face, self._fresh = obs.score, obs.face, True
        self._img = img

    def face_score(self, robot: Robot, now_s: float) -> int:
        self._frame(robot, now_s)
        return (
            0 if self._phase in (Phase.GOING, Phase.DWELLING, Phase.RETURNING) else int(self._score)
        )

    def gesture(self, robot: Robot, now_s: float) -> str | None:
        if not self._fresh or self._img is None:
            return None
        decision = self.recognizer.update(self._img, self._face)
        if decision is None or decision.label == "none":
            return None
        return decision.label

    def reset_gesture(self) -> None:
        self.recognizer.reset()


class Navigator(Protocol):
    """Drives the robot to a world-frame goal."""

    def go_to(self, robot: Robot, goal: Pose2D, now_s: float, face_goal_heading: bool) -> None:
        """Start (or replace) the goal; ``face_goal_heading`` turns to ``goal.theta_rad`` at
        the end."""
        ...

    def step(self, robot: Robot, now_s: float) -> bool:
        """One tick; ``True`` once the goal is reached (the robot is then stopped)."""
        ...


class ZoneNavigator:
    """:class:`Navigator` over :class:`~hwbridge.behaviours.zone_navigation.GoTo`: free-heading
    obstacle avoidance on the light bumper's ranges and bumps, on a map pose from
    ``pose_source`` (a :class:`~hwbridge.perception.localiser.MarkerLocaliser`, or
    :class:`~hwbridge.behaviours.zone_navigation.OdometryPose` dead reckoning from the home
    pose). One obstacle memory is kept across goals.
    """

    def __init__(
        self,
        pose_source: PoseSource,
        params: NavParams | None = None,
        tolerance_m: float | None = None,
    ) -> None:
        self.pose_source = pose_source
        self.params = params or NavParams()
        self.tolerance_m = tolerance_m
        self.memory = ObstacleMemory(self.params)
        self._goto: GoTo | None = None

    def go_to(self, robot: Robot, goal: Pose2D, now_s: float, face_goal_heading: bool) -> None:
        self._goto = GoTo(
            goal,
            self.pose_source,
            self.params,
            use_heading=face_goal_heading,
            tolerance_m=self.tolerance_m,
            memory=self.memory,
        )

    def step(self, robot: Robot, now_s: float) -> bool:
        if self._goto is None:
            return True
        return self._goto.step(robot, now_s)

    def pose(self, robot: Robot, now_s: float) -> Pose2D | None:
        """The map pose (as the navigator sees it)."""
        return self.pose_source.update(robot, now_s)


class Phase(enum.Enum):
    """What the robot is doing."""

    IDLE = "idle"  # not selected: dark, still
    LISTENING = "listening"  # selected: glowing, recognising gestures
    GOING = "going"  # driving to the commanded zone
    DWELLING = "dwelling"  # in the zone
    RETURNING = "returning"  # driving home


@dataclass(frozen=True)
class CommandEvent:
    """A command the robot took: when, which gesture, which zone."""

    t_s: float
    gesture: str
    zone: str


@dataclass
class SelectAndCommand:
    """The paper-1 robot (see the module docstring).

    Args:
        node: this robot's election member.
        perception: face score + gestures (:class:`RenderedPerception` or modelled).
        navigator: drives to world goals (default: :class:`OdometryGoToGoal` from ``home``).
        home: the robot's world pose at odometry origin; it returns here after a command.
        params: :class:`P1Params`.

    Attributes (read by scenarios and tests):
        phase: the current :class:`Phase`.
        commands: every command taken.
        selected_log: ``(t_s, selected)`` at each change of ``node.selected``.
    """

    node: FleetNode
    perception: P1Perception
    home: Pose2D
    params: P1Params = field(default_factory=P1Params)
    navigator: Navigator | None = None
    requires: tuple[str, ...] = ("drive",)
    phase: Phase = field(default=Phase.IDLE, init=False)
    commands: list[CommandEvent] = field(default_factory=list, init=False)
    selected_log: list[tuple[float, bool]] = field(default_factory=list, init=False)
    _feedback: SelectionFeedback = field(init=False, repr=False)
    _dwell_until: float = field(default=0.0, init=False, repr=False)
    _was_selected: bool = field(default=False, init=False, repr=False)
    _scores: collections.deque[tuple[float, int]] = field(
        default_factory=collections.deque, init=False, repr=False
    )
    _aware_of: object = field(default=None, init=False, repr=False)
    _aware: bool = field(default=False, init=False, repr=False)

    def __post_init__(self) -> None:
        self._feedback = SelectionFeedback(self.params.feedback)
        if self.navigator is None:
            self.navigator = ZoneNavigator(
                OdometryPose(self.home), self.params.nav, self.params.arrive_tol_m
            )

    @property
    def busy(self) -> bool:
        """True while executing a command."""
        return self.phase in (Phase.GOING, Phase.DWELLING, Phase.RETURNING)

    def start(self, robot: Robot, now_s: float) -> None:
        """Start dark, still, and with an empty gesture history."""
        robot.drive.stop()
        self.perception.reset_gesture()
        self._feedback.update(robot, False, now_s)

    def step(self, robot: Robot, now_s: float) -> bool:
        """One tick; never finishes by itself (the runner's duration ends it)."""
        perception = self.perception
        if self._aware_of is not perception:  # a runtime Protocol check costs ~20 us a tick
            self._aware_of, self._aware = perception, isinstance(perception, ActivityAware)
        if self._aware:
            perception.set_activity(self.phase)  # type: ignore[attr-defined]
        raw = int(self.perception.face_score(robot, now_s))
        hist = self._scores
        hist.append((now_s, raw))
        while hist and hist[0][0] < now_s - self.params.score_hold_s - 1e-9:
            hist.popleft()
        score = max(s for _, s in hist)
        if self.busy and self.params.busy_score_zero:
            score = 0
            hist.clear()
        self.node.set_score(int(score))
        selected = bool(self.node.selected)
        if selected != self._was_selected:
            self.selected_log.append((now_s, selected))
            self._was_selected = selected
        if self.busy:
            self._feedback.update(robot, False, now_s)
            self.perception.reset_gesture()
            self._execute(robot, now_s)
            return False
        self._feedback.update(robot, selected, now_s)
        if not selected:
            if self.phase is not Phase.IDLE:
                self.phase = Phase.IDLE
            self.perception.reset_gesture()  # the paper's fix
            robot.drive.stop()
            return False
        self.phase = Phase.LISTENING
        robot.drive.stop()
        gesture = self.perception.gesture(robot, now_s)
        if gesture in ZONE_FOR_GESTURE:
            zone = ZONE_FOR_GESTURE[gesture]
            self.commands.append(CommandEvent(now_s, gesture, zone))
            _log.info("%s: %s -> %s zone", robot.name, gesture, zone)
            self.phase = Phase.GOING
            self.perception.reset_gesture()
            self.node.set_score(0)
            x, y = self.params.zone_xy(zone)
            assert self.navigator is not None
            self.navigator.go_to(robot, Pose2D(x, y, 0.0), now_s, False)
            self._feedback.update(robot, False, now_s)
        return False

    def _execute(self, robot: Robot, now_s: float) -> None:
        nav = self.navigator
        assert nav is not None
        if self.phase is Phase.GOING:
            if nav.step(robot, now_s):
                self.phase = Phase.DWELLING
                self._dwell_until = now_s + self.params.dwell_s
        elif self.phase is Phase.DWELLING:
            robot.drive.stop()
            if now_s >= self._dwell_until:
                self.phase = Phase.RETURNING
                nav.go_to(robot, self.home, now_s, True)
        elif self.phase is Phase.RETURNING and nav.step(robot, now_s):
            self.phase = Phase.IDLE

    def finish(self, robot: Robot, now_s: float) -> None:
        """Leave the robot dark and stopped."""
        robot.drive.stop()
        self._feedback.update(robot, False, now_s)
