"""Shared pieces of paper 2's four experiments (``p2_exp_a`` ... ``p2_exp_d``).

* :func:`open_p2_husky`: the sim Husky with the paper's sensors: its SICK laser and Kinect
  camera (:func:`hwbridge.sim.robot.open_sim_husky`) plus the Kinect's microphone array
  (:class:`~hwbridge.sim.microphones.SimMicrophoneArray` with MUSIC, on the camera mast, with
  the scene's ambient noise level) and a speaker (:class:`~hwbridge.sim.speaker.SimSpeaker`)
  for the happy and sad sounds, as ``open_sim_husky`` builds them;
  :func:`open_p2_hil_husky` / :func:`start_p2_hil_husky`: the same sim Husky served over
  hardware-in-the-loop (:class:`~hwbridge.sim.hil_husky.HilHusky`) and driven through the
  *real* Husky backend, in wall time (the scenarios' ``hil`` variant);
* :func:`make_cue_source`: the perception fidelity (``--perception`` /
  ``-p perception=rendered|modelled``); ``"modelled"`` imports
  ``hwbridge.perception.cues_modelled`` lazily and raises a clear
  :class:`~hwbridge.errors.ConfigError` while that module does not exist. That module plugs
  in with a function ``p2_cue_source(ctx, scene) -> CueSource`` (preferred: it receives the
  :class:`~hwbridge.experiments.scenario.TrialContext` and the :class:`P2Scene`, with the
  world, robot, people and callers), else ``ModelledCues.for_scene(world=, robot=, people=,
  mounts=)``, else ``ModelledCues(world, people)``;
* :class:`Caller`: a person's calling habit (how often, how long, voice or claps, stopping once
  the robot moves) and their answer to the robot's happy sound, as the activity of a sound
  emitter; :class:`GameMaster` makes the current interactor answer when the robot arrives;
* :func:`add_leg_cover`: a board in front of a person's legs (paper Exp A: "cover their legs");
* :class:`TruthLog`: wraps the behaviour and samples the robot's odometry, its true pose and
  every person's true position after each tick, so events in the odometry frame can be mapped
  to the person the robot really attended;
* :class:`WatchGrid`: a stationary observer running the fusion chain only (Exp A);
* :func:`explain`: which cue misled the robot, from the winning cell's modality values.

World frame: the robot starts at the origin facing +x unless a scenario says otherwise.
"""

from __future__ import annotations

import importlib
import math
from collections.abc import Callable, Sequence
from contextlib import ExitStack
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Literal

import numpy as np

from hwbridge.behaviours.find_caller import CallerEvent, FindCaller, FindCallerParams
from hwbridge.errors import ConfigError
from hwbridge.experiments.scenario import ParamValue, Scenario, Setup, Trace, TrialContext
from hwbridge.perception.cues import CueSource
from hwbridge.perception.cues_rendered import (
    SIM_HUSKY_MOUNTS,
    SIM_HUSKY_TORSO,
    RenderedCueParams,
    RenderedCues,
)
from hwbridge.perception.pipeline import FusionPipeline, PipelineParams
from hwbridge.robot import Robot
from hwbridge.runner import Behaviour
from hwbridge.types import Pose2D

if TYPE_CHECKING:  # the scenarios must import without pybullet (``--list``)
    from hwbridge.sim.hil_husky import HilHusky
    from hwbridge.sim.microphones import SimMicrophoneArray
    from hwbridge.sim.person import Person
    from hwbridge.sim.sound_emitters import SoundEmitter
    from hwbridge.sim.speaker import SimSpeaker
    from hwbridge.sim.world import SimWorld

__all__ = [
    "COMMON_PARAMS",
    "PERCEPTION_MODES",
    "CallPattern",
    "Caller",
    "FindCallerScenario",
    "GameMaster",
    "P2Scenario",
    "P2Scene",
    "TruthLog",
    "WatchGrid",
    "add_leg_cover",
    "attended_at",
    "attended_person",
    "corridor_laser_range_m",
    "explain",
    "make_cue_source",
    "open_p2_husky",
]

PERCEPTION_MODES = ("rendered", "modelled")
#: The module that provides ``ModelledCues`` (built in parallel; imported lazily).
MODELLED_MODULE = "hwbridge.perception.cues_modelled"
ROBOT = "husky"

#: Parameters every paper-2 scenario has.
COMMON_PARAMS: dict[str, ParamValue] = {
    "perception": "rendered",
    "rate_hz": 10.0,
    "torso_rate_hz": 5.0,
    "torso_range_model": "pinhole",
    "sound_threshold_db": 12.0,
    "ambient_noise_db_spl": 40.0,
    "voice_db_spl": 65.0,
    "odom_noise": True,
    "renderer": "tiny",
    # 60 Hz (was 240 Hz until 2026-12-17), 2.6x faster. The Husky's straight runs and turns on
    # the spot measure as at 240 Hz, its arcs differ by a few points of path speed and its
    # body leads a command change by ~6 ms (firmware_notes/sim_fidelity.md, "Physics rate").
    # The modelled cues are drawn per sample of sim time, not per step (tested), Exp A is
    # identical at 60 Hz, and Exp D pooled over ten seeds gives the same figure at both rates
    # (219/340 at 240 Hz, 217/340 at 60 Hz; seed 0's 24, 21, 18 of 34 at 240, 120, 60 Hz was
    # chance: docs/experiments.md, "Physics rate and Exp D"). 240 Hz: -p physics_hz=240.
    "physics_hz": 60.0,
    "physics_substeps": 1,
}


# -- the robot ---------------------------------------------------------------------------------
@dataclass
class P2Scene:
    """What a paper-2 trial's world holds.

    Attributes:
        world: the world.
        robot: the Husky (``drive``, ``ranges``, ``camera``, ``sound``, ``speaker``).
        mic: its microphone array (``None`` when opened without: the modelled cues read the
            sound emitters directly); ``speaker`` its speaker (``None`` over HIL: the real
            backend's speaker is the host's, which the simulated people do not hear).
        people: the people, by name (``"P1"`` ...).
        callers: each person's :class:`Caller` (who calls, when).
        truth: the robot's ground-truth pose.
        sim_robot: the robot :func:`~hwbridge.sim.robot.open_sim_husky` opened (its body is
            what the modelled cues exclude from line-of-sight rays); ``scene.robot`` wraps
            its devices with the scene's microphones and speaker.
    """

    world: SimWorld
    robot: Robot
    mic: SimMicrophoneArray | None
    speaker: SimSpeaker | None
    truth: Callable[[], Pose2D]
    people: dict[str, Person] = field(default_factory=dict)
    callers: dict[str, Caller] = field(default_factory=dict)
    sim_robot: Robot | None = None


def open_p2_husky(
    world: SimWorld,
    stack: ExitStack,
    *,
    pose: Pose2D | None = None,
    odom_noise: bool = True,
    ambient_noise_db_spl: float = 40.0,
    microphones: bool = True,
    laser_rate_hz: float = 50.0,
    laser_range_max_m: float = 20.0,
    laser_mode: Literal["eager", "lazy"] = "eager",
) -> P2Scene:
    """The sim Husky with laser, Kinect camera, Kinect microphones (MUSIC) and a speaker.

    The microphone array and speaker are added to the robot that
    :func:`~hwbridge.sim.robot.open_sim_husky` builds; closing the returned robot closes
    them and then that robot (body removed). Resources are registered on ``stack``.

    ``microphones=False`` leaves the array out (no ``sound`` device): nothing synthesises
    audio and runs MUSIC four times a second for a cue source that does not listen (the
    modelled one). The random stream the array would have taken is still drawn from the
    world, so every later stream (people's voices, the modelled cue draws) is the one it
    is with the array and seeded runs are the same either way. ``laser_rate_hz``,
    ``laser_range_max_m``: the SICK's scan rate and range (its 50 Hz and 20 m by default);
    ``laser_mode``: ``"lazy"`` casts a scan only when it is read (see
    :class:`~hwbridge.sim.laser.SimLaser`).
    """
    from hwbridge.devices import Device
    from hwbridge.sim.microphones import SimMicrophoneArray
    from hwbridge.sim.robot import open_sim_husky, sim_body
    from hwbridge.sim.speaker import SimSpeaker

    # the Husky's own microphones and speaker are replaced by ones with this scene's noise
    base = open_sim_husky(
        world,
        name=ROBOT,
        pose=pose or Pose2D(),
        odom_noise=odom_noise,
        microphones=False,
        speaker=False,
        laser_rate_hz=laser_rate_hz,
        laser_range_max_m=laser_range_max_m,
        laser_mode=laser_mode,
    )
    stack.callback(base.close)
    body = sim_body(base)
    mic: SimMicrophoneArray | None = None
    if microphones:
        mic = SimMicrophoneArray(
            world, body.camera_mount, ambient_noise_db_spl=ambient_noise_db_spl
        )
    else:
        world.spawn_rng()  # the array's stream, reserved (see the docstring)
    speaker = SimSpeaker(
        world, max_notes=None, midi_range=None, duration_tick_s=None, max_note_s=None
    )
    devices: dict[str, Device] = {k: base.device(k, Device) for k in base.capabilities()}
    if mic is not None:
        devices["sound"] = mic
    devices["speaker"] = speaker
    robot = Robot(ROBOT, "husky", "sim", world.clock, devices, on_close=[base.close])
    stack.callback(robot.close)
    drive: Any = base.drive
    return P2Scene(world, robot, mic, speaker, drive.ground_truth, sim_robot=base)


def open_p2_hil_husky(
    world: SimWorld,
    stack: ExitStack,
    *,
    odom_noise: bool = True,
    ambient_noise_db_spl: float = 40.0,
) -> tuple[P2Scene, HilHusky]:
    """The sim Husky of :func:`open_p2_husky` served over HIL, its world not yet stepping.

    Add the people to the returned scene, then call :func:`start_p2_hil_husky`: once the
    world thread runs it is the only one that may touch pybullet. Until then ``scene.robot``
    is the simulated robot behind the emulators. The microphones are the sim Husky's own,
    with 40 dB SPL of ambient noise (another ``ambient_noise_db_spl`` is a
    :class:`~hwbridge.errors.ConfigError`); there is no simulated speaker (``scene.speaker``
    is ``None``), so nobody in the world hears the robot's songs.
    """
    from hwbridge.sim.hil_husky import HilHusky
    from hwbridge.sim.microphones import SimMicrophoneArray

    hil = stack.enter_context(
        HilHusky(world, name=ROBOT, odom_noise=odom_noise, seed=world.seed, start=False)
    )
    mic = hil.sim_robot.sound
    assert isinstance(mic, SimMicrophoneArray)
    if ambient_noise_db_spl != mic.ambient_noise_db_spl:
        raise ConfigError(
            f"the hil variant's microphones hear {mic.ambient_noise_db_spl:g} dB SPL of "
            f"ambient noise, not {ambient_noise_db_spl:g}"
        )
    return P2Scene(world, hil.sim_robot, mic, None, hil.true_pose, sim_robot=hil.sim_robot), hil


def start_p2_hil_husky(
    scene: P2Scene,
    hil: HilHusky,
    stack: ExitStack,
    *,
    speaker: bool | str | list[str] | None = "auto",
) -> None:
    """Let the bodies settle (0.25 s, on this thread), start the world thread and set
    ``scene.robot`` to ``open_robot("husky", backend="real", **hil.endpoints)``
    (``speaker``: that backend's argument; ``"auto"`` is the host's audio output if any)."""
    import hwbridge

    scene.world.run_for(0.25)
    hil.start()
    robot = hwbridge.open_robot(
        "husky", backend="real", name=ROBOT, speaker=speaker, **hil.endpoints
    )
    scene.robot = stack.enter_context(robot)


def make_cue_source(ctx: TrialContext, scene: P2Scene) -> CueSource:
    """The trial's :class:`~hwbridge.perception.cues.CueSource` (parameter ``perception``)."""
    mode = str(ctx.param("perception"))
    if mode == "rendered":
        model = str(ctx.param("torso_range_model"))
        if model not in ("linear", "pinhole"):
            raise ConfigError(f"torso_range_model must be 'linear' or 'pinhole', got {model!r}")
        from hwbridge.perception.sound import SoundParams

        return RenderedCues(
            RenderedCueParams(
                mounts=SIM_HUSKY_MOUNTS,
                torso=SIM_HUSKY_TORSO,
                sound=SoundParams(power_threshold=ctx.float_param("sound_threshold_db")),
                torso_rate_hz=ctx.float_param("torso_rate_hz"),
                torso_range_model="linear" if model == "linear" else "pinhole",
            )
        )
    module = modelled_module()
    hook = getattr(module, "p2_cue_source", None)
    if callable(hook):  # the module's own factory for these scenes, if it has one
        made: CueSource = hook(ctx, scene)
        return made
    factory = getattr(module, "ModelledCues", None)
    if factory is None:
        raise ConfigError(f"{MODELLED_MODULE} has no ModelledCues")
    people = list(scene.people.values())
    make = getattr(factory, "for_scene", None)
    try:
        src = (
            make(
                world=scene.world,
                robot=scene.sim_robot or scene.robot,
                people=people,
                mounts=SIM_HUSKY_MOUNTS,
            )
            if callable(make)
            else factory(scene.world, people)
        )
    except TypeError as exc:
        raise ConfigError(
            f"{MODELLED_MODULE}.ModelledCues does not take the arguments p2_common passes "
            f"(world, robot, people, mounts): {exc}"
        ) from exc
    if getattr(src, "mode", None) != "modelled":
        raise ConfigError(f"{MODELLED_MODULE}.ModelledCues gave a source of mode {src.mode!r}")
    cues: CueSource = src
    return cues


def modelled_module() -> Any:
    """Import the modelled-cue module, or raise a :class:`ConfigError` saying it is missing."""
    try:
        return importlib.import_module(MODELLED_MODULE)
    except ModuleNotFoundError as exc:
        if exc.name != MODELLED_MODULE:
            raise
        raise ConfigError(
            "perception 'modelled' needs hwbridge.perception.cues_modelled (ModelledCues, "
            "detections drawn from models calibrated on the rendered mode), which this "
            "installation does not have yet; use perception=rendered"
        ) from exc


class P2Scenario(Scenario):
    """Base of the paper-2 scenarios: checks the perception mode before any trial runs."""

    def context(
        self,
        index: int,
        root_seed: int,
        variant: str | None = None,
        params: Any = None,
    ) -> TrialContext:
        ctx = super().context(index, root_seed, variant, params)
        mode = ctx.params.get("perception")
        if mode not in PERCEPTION_MODES:
            raise ConfigError(f"perception must be one of {PERCEPTION_MODES}, got {mode!r}")
        if mode == "modelled":
            modelled_module()
        return ctx

    def world(self, ctx: TrialContext, stack: ExitStack) -> SimWorld:
        """This trial's world (seeded), with the renderer and the physics rate and substeps
        (``physics_hz``, ``physics_substeps``) the parameters ask for."""
        from hwbridge.sim.world import SimWorld

        renderer = str(ctx.param("renderer"))
        if renderer not in ("auto", "egl", "tiny"):
            raise ConfigError(f"renderer must be auto, egl or tiny, got {renderer!r}")
        world = SimWorld(
            seed=ctx.seed,
            renderer=renderer,  # type: ignore[arg-type]
            physics_hz=ctx.float_param("physics_hz"),
            physics_substeps=ctx.int_param("physics_substeps"),
        )
        return stack.enter_context(world)

    def open_scene(
        self, ctx: TrialContext, stack: ExitStack, world: SimWorld | None = None, **kw: Any
    ) -> P2Scene:
        """This trial's world (unless given) and :func:`open_p2_husky` in it, with the
        trial's ``odom_noise`` and ``ambient_noise_db_spl``, and microphones only for the
        rendered perception (``kw``: more arguments). In modelled perception the leg
        detections are drawn from ground truth and the scans' only reader is the
        behaviour's obstacle corridor, checked once a control tick: the laser scans at the
        control rate ``rate_hz``, lazily (a scan is cast only when the corridor is checked,
        which is while the robot drives forward, on the tick the scan fell due at) and
        ranges to :func:`corridor_laser_range_m` (a metre past the corridor's far corner;
        the corridor sees the same points as with the SICK's 20 m, and rays that pass no
        one are cheap)."""
        rendered = ctx.param("perception") == "rendered"
        if not rendered:
            kw.setdefault("laser_range_max_m", corridor_laser_range_m(FindCallerParams()))
            kw.setdefault("laser_mode", "lazy")
        return open_p2_husky(
            world if world is not None else self.world(ctx, stack),
            stack,
            odom_noise=ctx.bool_param("odom_noise"),
            ambient_noise_db_spl=ctx.float_param("ambient_noise_db_spl"),
            microphones=rendered,
            laser_rate_hz=50.0 if rendered else ctx.float_param("rate_hz"),
            **kw,
        )

    @staticmethod
    def setup(scene: P2Scene, **extra: Any) -> Setup:
        """The trial's :class:`Setup`: the scene's robot, its ground truth, ``extra`` and the
        scene (as ``extra["scene"]``)."""
        return Setup(
            {ROBOT: scene.robot},
            {ROBOT: scene.truth},
            world=scene.world,
            extra={"scene": scene, **extra},
        )


class FindCallerScenario(P2Scenario):
    """A paper-2 scenario whose robot runs :class:`FindCaller` (Exp B, C, D) until
    :attr:`finish_on`, wrapped in a :class:`TruthLog`; ``setup.extra`` gets ``"beh"`` and
    ``"log"``."""

    finish_on: Literal["never", "arrival", "engaged"] = "arrival"

    def behaviours(self, setup: Setup, ctx: TrialContext) -> Sequence[tuple[Robot, Behaviour]]:
        scene: P2Scene = setup.extra["scene"]
        beh, log = find_caller(ctx, scene, self.finish_on)
        setup.extra["beh"], setup.extra["log"] = beh, log
        return [(scene.robot, log)]

    @staticmethod
    def outcome(setup: Setup) -> tuple[FindCaller, TruthLog, list[CallerEvent]]:
        """The behaviour, its truth log and its arrivals (happy sounds), after the run."""
        beh: FindCaller = setup.extra["beh"]
        return beh, setup.extra["log"], [e for e in beh.events if e.kind == "arrived"]

    @staticmethod
    def run_traces(setup: Setup) -> dict[str, Trace]:
        """The per-cycle and per-event traces of the run (:func:`cycles_trace`,
        :func:`events_trace`)."""
        beh, log = setup.extra["beh"], setup.extra["log"]
        return {"p2/cycles": cycles_trace(beh, log), "p2/events": events_trace(beh, log)}


# -- people ----------------------------------------------------------------------------------
@dataclass(frozen=True)
class CallPattern:
    """How a caller calls: a call of ``burst_s`` every ``period_s``, first at ``phase_s``.

    ``signal`` ``"voice"`` is speech; ``"clap"`` is a short broadband burst (a clap), emitted
    as a noise source.
    """

    period_s: float = 3.0
    burst_s: float = 1.2
    phase_s: float = 0.0
    signal: Literal["voice", "clap"] = "voice"

    def on(self, t_s: float) -> bool:
        """True while a call sounds at ``t_s``."""
        if t_s < self.phase_s:
            return False
        return (t_s - self.phase_s) % self.period_s < self.burst_s


@dataclass(eq=False)
class Caller:
    """A person's sound behaviour: calling while in the interactor role, answering the robot.

    Attributes:
        name: the person's name.
        pattern: the calling habit, or ``None`` for a silent person.
        role: ``role(t_s)`` is True while the person wants the robot (default: always).
        stop_when_robot_moved_m: stop calling once the robot is this far from its start
            (Exp D's habit); ``None`` = never.
        answers: ``[start, end)`` windows of an answer to the robot (added by
            :class:`GameMaster`).
        stopped: set once the person has stopped calling for good.
        answers_robot: whether the person answers the robot's happy sound at all.
        emitter: the sound emitter, once attached.
    """

    name: str
    pattern: CallPattern | None
    role: Callable[[float], bool] = lambda t: True
    stop_when_robot_moved_m: float | None = None
    answers: list[tuple[float, float]] = field(default_factory=list)
    emitter: SoundEmitter | None = None
    stopped: bool = False
    answers_robot: bool = True

    def active(self, t_s: float) -> bool:
        """Whether the person's source sounds at ``t_s``."""
        if any(a <= t_s < b for a, b in self.answers):
            return True
        if self.pattern is None or self.stopped or not self.role(t_s):
            return False
        return self.pattern.on(t_s)

    def calling(self, t_s: float) -> bool:
        """True while the person is in the interactor role and still calls."""
        return self.pattern is not None and not self.stopped and self.role(t_s)

    def attach(self, person: Person, level_db_spl: float) -> Caller:
        """Give ``person`` a sound source driven by this caller; returns self."""
        if self.pattern is not None and self.pattern.signal == "clap":
            from hwbridge.sim.sound_emitters import SoundEmitter, add_sound_emitter

            w = person.world
            self.emitter = add_sound_emitter(
                w,
                SoundEmitter(
                    position=person.face_center_world,
                    rng=w.spawn_rng(),
                    level_db_spl=level_db_spl,
                    signal="noise",
                    active=self.active,
                    name=f"{self.name} claps",
                ),
            )
        else:
            self.emitter = person.add_voice(level_db_spl, active=self.active)
        return self


@dataclass(eq=False)
class GameMaster:
    """Makes the robot's happy sound mean something to the people (a world pre-step hook).

    When the robot starts its happy song it has stopped in front of someone: the person
    nearest its heading (smallest absolute bearing from its true pose, at most
    ``answer_bearing_rad``) among those within ``answer_radius_m``. If that person is a
    caller in the interactor role, she answers: her source sounds for ``answer_s`` from
    ``answer_delay_s`` after the song started. Anyone else ignores the robot (paper Exp C:
    "If she is not [the interactor], she ignores the robot"), including an interactor
    standing nearby whom the robot is not facing. ``on_arrival(t_s, name | None)`` is called
    with who answered (``None``: nobody), e.g. to switch roles (Exp C).
    """

    scene: P2Scene
    answer_radius_m: float = 3.5
    answer_bearing_rad: float = math.radians(30.0)
    answer_delay_s: float = 0.9
    answer_s: float = 1.5
    on_arrival: Callable[[float, str | None], None] | None = None
    start_xy: tuple[float, float] | None = None
    _seen: int = 0

    def install(self) -> GameMaster:
        """Register the hook with the scene's world."""
        g = self.scene.truth()
        self.start_xy = (g.x_m, g.y_m)
        self.scene.world.add_pre_step(self._hook)
        return self

    def faced(self, robot: Pose2D) -> str | None:
        """The person the robot at ``robot`` (true pose) stands in front of, or ``None``."""
        best, best_b = None, self.answer_bearing_rad
        for name, person in self.scene.people.items():
            x, y, _ = person.pose()
            dx, dy = x - robot.x_m, y - robot.y_m
            if math.hypot(dx, dy) > self.answer_radius_m:
                continue
            b = abs(math.remainder(math.atan2(dy, dx) - robot.theta_rad, math.tau))
            if b <= best_b:
                best, best_b = name, b
        return best

    def _hook(self, now_s: float) -> None:
        sc = self.scene
        g = sc.truth()
        if self.start_xy is not None:
            moved = math.hypot(g.x_m - self.start_xy[0], g.y_m - self.start_xy[1])
            for c in sc.callers.values():
                lim = c.stop_when_robot_moved_m
                if lim is not None and moved > lim and c.role(now_s):
                    c.stopped = True
        events = sc.speaker.events if sc.speaker is not None else ()
        while self._seen < len(events):
            ev = events[self._seen]
            self._seen += 1
            if ev.requested.name != "happy":
                continue
            who: str | None = None
            faced = self.faced(g)
            it = sc.callers.get(faced) if faced is not None else None
            if it is not None and it.answers_robot and it.role(ev.start_s) and it.pattern:
                t0 = ev.start_s + self.answer_delay_s
                it.answers.append((t0, t0 + self.answer_s))
                who = faced
            if self.on_arrival is not None:
                self.on_arrival(ev.start_s, who)


def add_leg_cover(world: SimWorld, person: Person, gap_m: float = 0.25) -> int:
    """A board 0.7 m wide and 0.8 m tall ``gap_m`` in front of ``person``'s legs, so a
    laser sees a flat line there, not legs (the paper's people "cover their legs")."""
    from hwbridge.sim.scene import add_box_obstacle

    x, y, yaw = person.pose()
    cx, cy = x + gap_m * math.cos(yaw), y + gap_m * math.sin(yaw)
    return add_box_obstacle(
        world, (cx, cy), (0.03, 0.7, 0.8), yaw_rad=yaw, rgba=(0.55, 0.45, 0.35, 1.0)
    )


def face(xy: tuple[float, float], at: tuple[float, float]) -> float:
    """The yaw of someone at ``xy`` facing the point ``at``."""
    return math.atan2(at[1] - xy[1], at[0] - xy[0])


# -- recording ----------------------------------------------------------------------------------
@dataclass(eq=False)
class TruthLog:
    """Wraps a behaviour; after each tick samples ``t``, the odometry pose, the true pose and
    every person's true (x, y) (rows of :attr:`rows`; people in ``names`` order)."""

    inner: Behaviour
    scene: P2Scene
    names: tuple[str, ...]
    rows: list[tuple[float, ...]] = field(default_factory=list)
    _cache: np.ndarray[Any, np.dtype[np.float64]] | None = None

    @property
    def requires(self) -> tuple[str, ...]:
        req: tuple[str, ...] = tuple(getattr(self.inner, "requires", ()))
        return req

    def start(self, robot: Robot, now_s: float) -> None:
        start = getattr(self.inner, "start", None)
        if callable(start):
            start(robot, now_s)
        self._sample(robot, now_s)

    def step(self, robot: Robot, now_s: float) -> bool | None:
        done = self.inner.step(robot, now_s)
        self._sample(robot, now_s)
        return done

    def finish(self, robot: Robot, now_s: float) -> None:
        fin = getattr(self.inner, "finish", None)
        if callable(fin):
            fin(robot, now_s)

    def _sample(self, robot: Robot, now_s: float) -> None:
        o = robot.drive.odometry().pose
        g = self.scene.truth()
        row: list[float] = [now_s, o.x_m, o.y_m, o.theta_rad, g.x_m, g.y_m, g.theta_rad]
        for n in self.names:
            x, y, _ = self.scene.people[n].pose()
            row += [x, y]
        self.rows.append(tuple(row))

    def array(self) -> np.ndarray[Any, np.dtype[np.float64]]:
        """The samples, shape (ticks, 7 + 2 * people)."""
        cached = self._cache
        if cached is not None and len(cached) == len(self.rows):
            return cached
        arr = np.asarray(self.rows, dtype=np.float64).reshape(-1, 7 + 2 * len(self.names))
        self._cache = arr
        return arr

    def at(self, t_s: float) -> tuple[Pose2D, Pose2D, dict[str, tuple[float, float]]]:
        """Odometry pose, true pose and people at the last sample at or before ``t_s``."""
        arr = self.array()
        k = int(np.clip(np.searchsorted(arr[:, 0], t_s + 1e-9, side="right") - 1, 0, len(arr) - 1))
        r = arr[k]
        people = {n: (float(r[7 + 2 * i]), float(r[8 + 2 * i])) for i, n in enumerate(self.names)}
        return Pose2D(*map(float, r[1:4])), Pose2D(*map(float, r[4:7])), people


def odom_to_world(odom: Pose2D, truth: Pose2D, x_m: float, y_m: float) -> tuple[float, float]:
    """A point the robot holds in its odometry frame, placed in the world through its true
    pose (the odometry's drift since the start does not count against the perception)."""
    dx, dy = x_m - odom.x_m, y_m - odom.y_m
    c, s = math.cos(odom.theta_rad), math.sin(odom.theta_rad)
    rx, ry = c * dx + s * dy, -s * dx + c * dy
    c, s = math.cos(truth.theta_rad), math.sin(truth.theta_rad)
    return truth.x_m + c * rx - s * ry, truth.y_m + s * rx + c * ry


def attended_person(
    log: TruthLog, t_s: float, x_m: float, y_m: float, max_error_m: float = 1.5
) -> tuple[str | None, float]:
    """The person nearest the robot's target (odometry frame) at ``t_s`` and the distance;
    ``None`` when nobody is within ``max_error_m`` (the robot attends to no person)."""
    if not (math.isfinite(x_m) and math.isfinite(y_m)):
        return None, math.inf
    odom, truth, people = log.at(t_s)
    wx, wy = odom_to_world(odom, truth, x_m, y_m)
    best, best_d = None, math.inf
    for n, (px, py) in people.items():
        d = math.hypot(px - wx, py - wy)
        if d < best_d:
            best, best_d = n, d
    return (best if best_d <= max_error_m else None), best_d


def explain(cues: dict[str, float], attended: str | None, caller_sounding: bool) -> str:
    """Which cue misled: the modalities strong (> 0.5) at the winning cell of a wrong target.

    ``caller_sounding`` says whether the attended (wrong) person was making sound then.
    """
    strong = [m for m in ("leg", "torso", "sound") if cues.get(m, 0.0) > 0.5]
    vals = ", ".join(f"{m} {cues.get(m, 0.0):.2f}" for m in ("leg", "torso", "sound"))
    who = attended or "no person"
    if "sound" in strong and not caller_sounding:
        why = "sound misled (a cone from another source crossed this cell)"
    elif "sound" in strong:
        why = "sound misled (the bystander was making sound)"
    elif strong:
        why = f"{'+'.join(strong)} of a silent person passed the threshold"
    else:
        why = "weak evidence held by the target hold"
    return f"attended {who}: {why} [{vals}]"


def attended_at(log: TruthLog, scene: P2Scene, ev: CallerEvent) -> tuple[str | None, str]:
    """Whom the robot attended at event ``ev`` and, for a wrong one, which cue misled
    (:func:`explain`, with whether that person was calling then)."""
    who, _ = attended_person(log, ev.t_s, ev.x_m, ev.y_m)
    sounding = who is not None and scene.callers[who].calling(ev.t_s)
    return who, explain(ev.cues, who, sounding)


# -- a stationary observer (Exp A) -------------------------------------------------------------
@dataclass(eq=False)
class WatchGrid:
    """Runs the fusion chain on the cues and records the target each cycle; never drives.

    Attributes:
        records: ``(t_s, x_m, y_m, value, leg, torso, sound)`` per cycle in the odometry
            frame (NaN position when there is no target).
    """

    cues: CueSource
    pipeline: PipelineParams | None = None
    cycle_hz: float = 5.0
    records: list[tuple[float, ...]] = field(default_factory=list)
    requires: tuple[str, ...] = ("drive",)
    _fusion: FusionPipeline | None = None
    _next_s: float = -math.inf
    _pending: dict[str, Any] = field(default_factory=dict)

    def step(self, robot: Robot, now_s: float) -> bool:
        if self._fusion is None:
            self._fusion = FusionPipeline(self.pipeline)
        robot.drive.stop()
        c = self.cues.observe(robot, now_s)
        for k, v in (("legs", c.legs), ("torsos", c.torsos), ("sounds", c.sounds)):
            if v:
                self._pending[k] = v
        if now_s + 1e-9 < self._next_s:
            return False
        self._next_s = now_s + 1.0 / self.cycle_hz
        pose = robot.drive.odometry().pose
        res = self._fusion.update(
            now_s,
            self._pending.get("legs", ()),
            self._pending.get("torsos", ()),
            self._pending.get("sounds", ()),
            pose,
        )
        self._pending.clear()
        t = res.target
        if t is None:
            self.records.append((now_s, math.nan, math.nan, res.best_value, 0.0, 0.0, 0.0))
            return False
        cell = self._fusion.params.grid.cell_of(t.x_m, t.y_m)
        vals = [0.0, 0.0, 0.0]
        if cell is not None:
            vals = [float(res.grids[m][cell]) for m in ("leg", "torso", "sound")]
        c_, s_ = math.cos(pose.theta_rad), math.sin(pose.theta_rad)
        ox = pose.x_m + c_ * t.x_m - s_ * t.y_m
        oy = pose.y_m + s_ * t.x_m + c_ * t.y_m
        self.records.append((now_s, ox, oy, t.value, *vals))
        return False


def seps_param(text: str) -> list[float]:
    """Parse a comma-separated list of positive floats."""
    try:
        vals = [float(v) for v in text.split(",") if v.strip()]
    except ValueError as exc:
        raise ConfigError(f"expected comma-separated numbers, got {text!r}") from exc
    if not vals or not all(v > 0 and math.isfinite(v) for v in vals):
        raise ConfigError(f"expected positive numbers, got {text!r}")
    return vals


def names(n: int) -> tuple[str, ...]:
    """``("P1", ..., "Pn")``."""
    return tuple(f"P{i + 1}" for i in range(n))


def wilson_rows(
    groups: Sequence[tuple[str, int, int]],
) -> list[str]:
    """Markdown rows ``| group | k/n | rate | Wilson 95 % |``."""
    from hwbridge.experiments.stats import wilson_interval

    out = []
    for g, k, n in groups:
        iv = wilson_interval(k, n)
        rate = f"{k / n:.0%}" if n else "—"
        out.append(f"| {g} | {k}/{n} | {rate} | [{iv.low:.2f}, {iv.high:.2f}] |")
    return out


# -- the find-caller behaviour in a scenario ------------------------------------------------
def corridor_laser_range_m(params: FindCallerParams, margin_m: float = 1.0) -> float:
    """A laser range that covers the behaviour's obstacle corridor: the distance from the
    laser to the corridor's farthest corner (the corridor runs from the robot centre to
    ``front_m + safety_distance_m`` ahead, ``half_width_m`` either side) plus ``margin_m``,
    metres. Every point the corridor can hold is within it, so the corridor sees what a
    20 m scan shows it (to rounding: a range is the hit fraction times the ray length)."""
    m = params.mounts.laser
    far = params.front_m + params.safety_distance_m
    reach = max(
        math.hypot(x - m.x_m, y - m.y_m)
        for x in (0.0, far)
        for y in (-params.half_width_m, params.half_width_m)
    )
    return reach + margin_m


STATE_CODES = ("sweep", "approach", "wait_response", "engaged", "turn_away")
EVENT_CODES = ("arrived", "engaged", "gave_up", "ended", "empty")


def find_caller(
    ctx: TrialContext, scene: P2Scene, finish_on: Literal["never", "arrival", "engaged"]
) -> tuple[FindCaller, TruthLog]:
    """The trial's :class:`~hwbridge.behaviours.find_caller.FindCaller` (default values)
    on the trial's cue source, wrapped in a :class:`TruthLog`."""
    beh = FindCaller(make_cue_source(ctx, scene), FindCallerParams(finish_on=finish_on))
    return beh, TruthLog(beh, scene, tuple(scene.people))


def cycles_trace(beh: FindCaller, log: TruthLog) -> Trace:
    """Per grid cycle: state, attended person (index in the log's names, -1 none), target
    value and the cue counts."""
    rows = []
    for c in beh.cycles:
        who, _ = attended_person(log, c.t_s, c.target_x_m, c.target_y_m)
        rows.append(
            (
                c.t_s,
                float(STATE_CODES.index(c.state.value)),
                float(log.names.index(who)) if who is not None else -1.0,
                c.best_value,
                float(c.n_legs),
                float(c.n_torsos),
                float(c.n_sounds),
            )
        )
    cols = ("t_s", "state", "attended", "best_value", "legs", "torsos", "sounds")
    return Trace.timeline(cols, rows) if rows else Trace("timeline", cols, np.empty((0, 7)))


def events_trace(beh: FindCaller, log: TruthLog) -> Trace:
    """Per behaviour event: its kind, the attended person (index, -1 none) and the winning
    cell's modality values."""
    rows = []
    for e in beh.events:
        who, _ = attended_person(log, e.t_s, e.x_m, e.y_m)
        rows.append(
            (
                e.t_s,
                float(EVENT_CODES.index(e.kind)),
                float(log.names.index(who)) if who is not None else -1.0,
                e.cues.get("leg", math.nan),
                e.cues.get("torso", math.nan),
                e.cues.get("sound", math.nan),
            )
        )
    cols = ("t_s", "event", "attended", "leg", "torso", "sound")
    return Trace.timeline(cols, rows) if rows else Trace("timeline", cols, np.empty((0, 6)))


def stop_geometry(log: TruthLog, t_s: float, name: str) -> tuple[float, float]:
    """Distance (m) and absolute bearing (rad) of person ``name`` from the robot's true pose
    at ``t_s``."""
    _, _, people = log.at(t_s)
    return point_geometry(log, t_s, *people[name])


def point_geometry(log: TruthLog, t_s: float, x_m: float, y_m: float) -> tuple[float, float]:
    """Distance (m) and absolute bearing (rad) of the world point ``(x_m, y_m)`` from the
    robot's true pose at ``t_s``."""
    _, truth, _ = log.at(t_s)
    dx, dy = x_m - truth.x_m, y_m - truth.y_m
    brg = math.atan2(dy, dx) - truth.theta_rad
    return math.hypot(dx, dy), abs(math.atan2(math.sin(brg), math.cos(brg)))
