"""The Kinect's front/back mirror through the fusion chain: both cones while ambiguous, a
turn resolves it, the refuted image's evidence and a target held on it are dropped."""

from __future__ import annotations

import math

import pytest

from hwbridge.perception.grid import GridSpec
from hwbridge.perception.legs import LegDetection
from hwbridge.perception.pipeline import FusionPipeline, FusionResult
from hwbridge.perception.sound import MirrorPolicy, SoundBearing, SoundObserver, SoundParams
from hwbridge.perception.torso import BoundingBox, TorsoDetection
from hwbridge.types import Pose2D, SoundSource, SoundSources

SPEC = GridSpec()
DEG = math.radians(1.0)


def leg(r: float, b: float) -> LegDetection:
    return LegDetection(r, b, r * math.cos(b), r * math.sin(b), "leg", "iav", 0.12)


def torso(r: float, b: float) -> TorsoDetection:
    return TorsoDetection(BoundingBox(0, 0, 80, 160), 1.0, r, b)


def cell(grid_value: object, r: float, b: float) -> float:
    c = SPEC.cell_of(r * math.cos(b), r * math.sin(b))
    assert c is not None
    return float(grid_value[c])  # type: ignore[index]


def test_an_ambiguous_sound_puts_a_cone_at_each_candidate() -> None:
    pipe = FusionPipeline()
    for k in range(3):
        out = pipe.update(0.2 * k, sounds=[SoundBearing(30 * DEG, 40.0, 0.2 * k, False, 150 * DEG)])
    g = out.grids["sound"]
    assert cell(g, 5.0, 30 * DEG) > 0.8
    assert cell(g, 5.0, 150 * DEG) == pytest.approx(cell(g, 5.0, 30 * DEG), abs=0.02)
    assert cell(g, 5.0, -90 * DEG) < 0.01 and cell(g, 5.0, 90 * DEG) < 0.01
    assert len(out.tracks["sound"]) == 2


def run_scene(policy: MirrorPolicy) -> list[tuple[float, FusionResult]]:
    """A silent bystander at odometry-frame 30 deg (legs + torso) and the caller at 150 deg
    (legs; the camera does not see her), both 5 m away. The Kinect reports her call at its
    front image, the mirror of 150 deg about the array's axis, which turns with the robot.
    The robot stands for 1 s, then turns left at 0.5 rad/s for 1.2 s."""
    obs = SoundObserver(SoundParams(power_threshold=12.0, mirror=policy))
    pipe = FusionPipeline()
    out = []
    for k in range(16):
        t = 0.2 * k
        h = 0.0 if k < 5 else 0.1 * (k - 4)
        by, caller = math.remainder(30 * DEG - h, math.tau), math.remainder(150 * DEG - h, math.tau)
        image = math.pi - caller if abs(caller) > 0.5 * math.pi else caller
        pose = Pose2D(0.0, 0.0, h)
        sounds = obs.observe(SoundSources(t, (SoundSource(image, 20.0),)), pose)
        res = pipe.update(
            t, [leg(5.0, by), leg(5.0, caller)], [torso(5.0, by)], sounds, robot_pose=pose
        )
        out.append((h, res))
    return out


def target_world_bearing(h: float, res: FusionResult) -> float:
    assert res.target is not None
    return math.degrees(math.remainder(res.target.bearing_rad + h, math.tau))


def test_a_turn_resolves_the_mirror_and_the_robot_attends_the_caller() -> None:
    cycles = run_scene("resolve")
    # standing still the image is as good as the caller, and the bystander has more cues
    h, res = cycles[4]
    assert target_world_bearing(h, res) == pytest.approx(30.0, abs=8.0)
    assert cell(res.grids["sound"], 5.0, 150 * DEG) > 0.8  # her cone is there too
    # after the turn: the image refuted, its sound track gone, the held target released
    h, res = cycles[-1]
    assert target_world_bearing(h, res) == pytest.approx(150.0, abs=8.0)
    (only,) = res.tracks["sound"]
    assert math.degrees(only.bearing_rad + h) == pytest.approx(150.0, abs=4.0)


def test_the_seed_path_stays_on_the_bystander() -> None:
    """The reported azimuth only (the seed's Kalman-filter sound grid): the image's track
    follows the image round and the hold keeps the bystander (the failure the mirror
    handling removes)."""
    h, res = run_scene("reported")[-1]
    assert target_world_bearing(h, res) == pytest.approx(30.0, abs=8.0)
