"""SelectAndCommand on fake Creates over a SimFleet: election on face scores, gestures only
while selected (history reset otherwise), zone driving and return, ties elect nobody."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import pytest

from hwbridge.behaviours.select_and_command import (
    P1Params,
    Phase,
    SelectAndCommand,
)
from hwbridge.behaviours.zone_navigation import OdometryPose
from hwbridge.errors import ConfigError
from hwbridge.fake import open_fake
from hwbridge.fleet.sim import SimFleet
from hwbridge.robot import Robot
from hwbridge.types import Pose2D

HOMES = (
    Pose2D(-1.2, 0.5, -math.pi / 2),
    Pose2D(0.0, 0.5, -math.pi / 2),
    Pose2D(1.2, 0.5, -math.pi / 2),
)


@dataclass
class ScriptedPerception:
    """A test double: a fixed score, and a gesture decided at a given time."""

    score: int
    gesture_at_s: float | None = None
    gesture_label: str = "wave_left"
    resets: int = 0
    gesture_calls: list[float] = field(default_factory=list)

    def face_score(self, robot: Robot, now_s: float) -> int:
        return self.score

    def gesture(self, robot: Robot, now_s: float) -> str | None:
        self.gesture_calls.append(now_s)
        if self.gesture_at_s is not None and now_s >= self.gesture_at_s:
            self.gesture_at_s = None
            return self.gesture_label
        return None

    def reset_gesture(self) -> None:
        self.resets += 1


class Rig:
    def __init__(self, perceptions: list[ScriptedPerception]) -> None:
        self.fleet = SimFleet((1, 2, 3), seed=4)
        self.robots = [open_fake("create", name=f"c{i}") for i in range(3)]
        self.behs = [
            SelectAndCommand(self.fleet.nodes[i + 1], p, HOMES[i], P1Params())  # type: ignore[arg-type]
            for i, p in enumerate(perceptions)
        ]
        self.t = 0.0
        for r, b in zip(self.robots, self.behs, strict=True):
            b.start(r, 0.0)

    def run(self, until_s: float, dt: float = 0.1) -> None:
        while self.t < until_s - 1e-9:
            self.t = round(self.t + dt, 9)
            self.fleet.step(self.t)
            for r, b in zip(self.robots, self.behs, strict=True):
                r.clock.sleep_until(self.t)
                b.step(r, self.t)

    def selected(self) -> list[int]:
        return [i for i, b in enumerate(self.behs) if b.node.selected]

    def world(self, i: int) -> Pose2D:
        pose = OdometryPose(HOMES[i]).update(self.robots[i], self.t)
        assert pose is not None
        return pose


def test_the_highest_score_is_selected_and_only_it_listens() -> None:
    percs = [ScriptedPerception(5), ScriptedPerception(20), ScriptedPerception(8)]
    rig = Rig(percs)
    rig.run(2.0)
    assert rig.selected() == [1]
    assert rig.behs[1].phase is Phase.LISTENING
    assert rig.behs[0].phase is Phase.IDLE and rig.behs[2].phase is Phase.IDLE
    assert percs[1].gesture_calls and not percs[0].gesture_calls and not percs[2].gesture_calls
    # the robots that are not selected clear their gesture history every tick
    assert percs[0].resets >= 19 and percs[2].resets >= 19
    for r in rig.robots:
        assert r.drive.odometry().twist.linear_x_m_s == 0.0


def test_equal_top_scores_elect_nobody_and_nobody_listens() -> None:
    percs = [ScriptedPerception(12), ScriptedPerception(12), ScriptedPerception(3)]
    rig = Rig(percs)
    rig.run(3.0)
    assert rig.selected() == []
    assert all(not p.gesture_calls for p in percs)


def test_wave_left_sends_the_selected_robot_to_the_red_zone_and_back() -> None:
    params = P1Params()
    percs = [ScriptedPerception(5), ScriptedPerception(20, gesture_at_s=2.0), ScriptedPerception(8)]
    rig = Rig(percs)
    rig.run(2.5)
    beh = rig.behs[1]
    assert [c.zone for c in beh.commands] == ["red"] and beh.commands[0].gesture == "wave_left"
    assert beh.phase is Phase.GOING
    # a busy robot reports 0: robot 3 (score 8) takes over the selection
    rig.run(4.0)
    assert rig.selected() == [2]
    reached = False
    while rig.t < 40.0 and beh.phase is not Phase.IDLE:
        rig.run(rig.t + 0.1)
        p = rig.world(1)
        if math.hypot(p.x_m - params.red_zone_xy[0], p.y_m - params.red_zone_xy[1]) < 0.3:
            reached = True
    assert reached, "never reached the red zone"
    assert beh.phase is Phase.IDLE
    home = rig.world(1)
    assert math.hypot(home.x_m - HOMES[1].x_m, home.y_m - HOMES[1].y_m) < 0.15
    assert abs(math.remainder(home.theta_rad - HOMES[1].theta_rad, math.tau)) < math.radians(8)
    # back home with its score it stands again and wins
    rig.run(rig.t + 2.0)
    assert rig.selected() == [1]


def test_wave_right_goes_green_and_the_history_resets_on_deselection() -> None:
    percs = [ScriptedPerception(5), ScriptedPerception(20), ScriptedPerception(8)]
    rig = Rig(percs)
    rig.run(1.5)
    assert rig.selected() == [1]
    before = percs[1].resets
    percs[1].score = 0  # the user looks away
    rig.run(3.0)
    assert 1 not in rig.selected()
    assert percs[1].resets > before
    calls = len(percs[1].gesture_calls)
    rig.run(4.0)
    assert len(percs[1].gesture_calls) == calls  # not listening while not selected
    percs[1].score, percs[1].gesture_at_s, percs[1].gesture_label = 30, 5.0, "wave_right"
    rig.run(6.0)
    assert [c.zone for c in rig.behs[1].commands] == ["green"]


def test_params_are_checked() -> None:
    with pytest.raises(ConfigError):
        P1Params(arrive_tol_m=2.0)
    with pytest.raises(ConfigError):
        P1Params(zone_radius_m=0.0)
    with pytest.raises(ConfigError):
        P1Params().zone_xy("blue")


class _CountingCamera:
    """A 30 Hz camera double: a new frame every 1/30 s of ``now``; counts what is asked."""

    def __init__(self) -> None:
        self.now = 0.0
        self.calls = 0

    def latest(self) -> object:
        import numpy as np

        from hwbridge.types import Image

        self.calls += 1
        stamp = math.floor(self.now * 30.0 + 1e-9) / 30.0
        return Image(stamp_s=stamp, data=np.zeros((4, 4, 3), np.uint8), horizontal_fov_rad=1.0)


@dataclass
class _StubScorer:
    score: int = 7
    updates: int = 0
    resets: int = 0

    def update(self, image: object, stamp_s: float) -> object:
        from types import SimpleNamespace

        self.updates += 1
        return SimpleNamespace(score=self.score, face=None)

    def reset(self) -> None:
        self.resets += 1


def test_rendered_perception_scores_every_frame_only_while_listening() -> None:
    from types import SimpleNamespace

    from hwbridge.behaviours.select_and_command import ActivityAware, RenderedPerception

    cam, scorer = _CountingCamera(), _StubScorer()
    perc = RenderedPerception(scorer=scorer, recognizer=object(), idle_period_s=0.1)  # type: ignore[arg-type]
    assert isinstance(perc, ActivityAware)
    robot = SimpleNamespace(camera=cam)

    def second(phase: Phase, t0: float) -> list[int]:
        scores = []
        for k in range(30):  # 30 Hz ticks
            cam.now = t0 + k / 30.0
            perc.set_activity(phase)
            scores.append(perc.face_score(robot, cam.now))  # type: ignore[arg-type]
        return scores

    idle = second(Phase.IDLE, 0.0)
    assert scorer.updates == 10 and cam.calls == 10  # 10 Hz while idle, frames not asked for
    assert idle[1:] == [7] * 29  # the score is held between scored frames
    second(Phase.LISTENING, 1.0)
    assert scorer.updates == 40  # every frame while listening
    busy = second(Phase.GOING, 2.0)
    assert busy == [0] * 30 and scorer.updates == 40 and cam.calls == 40
    assert scorer.resets == 1  # the track is dropped once when the robot drives off
    second(Phase.IDLE, 3.0)
    assert scorer.updates == 50
    # without activity calls it scores every new frame (the old behaviour)
    plain = RenderedPerception(scorer=_StubScorer(), recognizer=object())  # type: ignore[arg-type]
    for k in range(30):
        cam.now = 5.0 + k / 30.0
        plain.face_score(robot, cam.now)  # type: ignore[arg-type]
    assert plain.frames_scored == 30
    with pytest.raises(ConfigError):
        RenderedPerception(scorer=_StubScorer(), recognizer=object(), idle_period_s=-1.0)  # type: ignore[arg-type]


@dataclass
class _SplitScorer(_StubScorer):
    """A scorer double with the search / commit split: records which path scored."""

    searches: int = 0
    commits: int = 0
    token: int = 0

    @property
    def state_token(self) -> int:
        return self.token

    def search(self, image: object, stamp_s: float) -> object:
        self.searches += 1
        return ("found", stamp_s, self.token)

    def commit(self, found: object, stamp_s: float) -> object:
        from types import SimpleNamespace

        assert found == ("found", stamp_s, self.token)  # searched at this very state
        self.commits += 1
        self.token += 1
        return SimpleNamespace(score=self.score, face=None)

    def update(self, image: object, stamp_s: float) -> object:
        self.token += 1
        return super().update(image, stamp_s)

    def reset(self) -> None:
        self.token += 1
        super().reset()


def test_rendered_perception_prefetch_scores_the_frames_it_would_have_scored() -> None:
    """Prefetched searches (on a worker thread) are committed only for the frame the tick
    scores and only at the state they were searched at; otherwise the frame is searched
    again, so the scores are those of the plain path."""
    from concurrent.futures import ThreadPoolExecutor
    from types import SimpleNamespace

    from hwbridge.behaviours.select_and_command import RenderedPerception

    cam, scorer = _CountingCamera(), _SplitScorer()
    perc = RenderedPerception(scorer=scorer, recognizer=object(), idle_period_s=0.1)  # type: ignore[arg-type]
    robot = SimpleNamespace(camera=cam)
    with ThreadPoolExecutor(1) as pool:

        def tick(k: int, prefetch_phase: Phase, phase: Phase) -> int:
            cam.now = k / 30.0
            perc.prefetch(robot, cam.now, prefetch_phase, pool)  # type: ignore[arg-type]
            perc.set_activity(phase)
            return perc.face_score(robot, cam.now)  # type: ignore[arg-type]

        for k in range(30):  # idle: every third tick is scored, each from its prefetch
            tick(k, Phase.IDLE, Phase.IDLE)
        assert scorer.searches == scorer.commits == 10 and scorer.updates == 0
        for k in range(30, 60):  # listening: every frame
            assert tick(k, Phase.LISTENING, Phase.LISTENING) == 7
        assert scorer.searches == scorer.commits == 40 and scorer.updates == 0
        # the robot drives off in the tick: the prefetched search is dropped, nothing scored
        assert tick(60, Phase.LISTENING, Phase.GOING) == 0
        assert scorer.searches == 41 and scorer.commits == 40 and scorer.resets == 1
        # the tracker changed after the prefetch: the frame is searched again
        tick(61, Phase.GOING, Phase.GOING)
        cam.now = 62 / 30.0
        perc.prefetch(robot, cam.now, Phase.LISTENING, pool)  # type: ignore[arg-type]
        perc.set_activity(Phase.LISTENING)
        scorer.reset()
        perc.face_score(robot, cam.now)  # type: ignore[arg-type]
        assert scorer.commits == 40 and scorer.updates == 1
    assert perc.frames_scored == 41
