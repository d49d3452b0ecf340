"""Modelled-mode cues: rates match the shipped calibration, seeded draws repeat, people behind
people are hidden from the torso detector, and the calibration pipeline runs end to end."""

from __future__ import annotations

import json
import math
from collections.abc import Iterator

import pytest

import hwbridge
from hwbridge.errors import ConfigError
from hwbridge.perception.calibrate_cli import report_markdown
from hwbridge.perception.cues import Cues, CueSource
from hwbridge.perception.cues_calibration import (
    fit_cue_model,
    measure_hog,
    measure_legs,
    measure_sound,
)
from hwbridge.perception.cues_modelled import (
    DEFAULT_MODEL_PATH,
    CueModel,
    ModelledCueParams,
    ModelledCues,
    fold_yaw_deg,
)
from hwbridge.robot import Robot
from hwbridge.sim.person import Appearance, Person
from hwbridge.sim.world import SimWorld

NO_FP = ModelledCueParams(false_positives=False)


@pytest.fixture
def world() -> Iterator[SimWorld]:
    with SimWorld(seed=3, renderer="tiny") as w:
        yield w


def husky(w: SimWorld) -> Robot:
    return hwbridge.open_robot("husky", backend="sim", world=w, laser=False, camera=False)


def run(
    src: ModelledCues, robot: Robot, seconds: float, dt: float = 0.05, start_s: float = 0.0
) -> list[Cues]:
    return [src.observe(robot, start_s + k * dt) for k in range(round(seconds / dt))]


def binomial_ok(k: int, n: int, p: float) -> bool:
    """``k`` successes of ``n`` within 4 standard deviations (and 2 counts) of ``n p``."""
    return abs(k - n * p) <= 4.0 * math.sqrt(n * p * (1.0 - p)) + 2.0


def near(det_range: float, det_bearing: float, x: float, y: float, tol_m: float) -> bool:
    return (
        math.hypot(det_range * math.cos(det_bearing) - x, det_range * math.sin(det_bearing) - y)
        < tol_m
    )


def test_the_shipped_model_loads_and_is_a_cue_source(world: SimWorld) -> None:
    model = CueModel.load()
    assert DEFAULT_MODEL_PATH.exists()
    assert model.torso_p.shape == (len(model.torso_ranges_m), len(model.torso_yaws_deg))
    robot = husky(world)
    src: CueSource = ModelledCues.for_scene(world=world, robot=robot, people=[])
    assert src.mode == "modelled"
    # frontal beats side-on somewhere in 3-7 m, and far beats nothing at 1 m
    assert model.p_torso(5.0, 0.0) > model.p_torso(5.0, 90.0)
    assert model.p_torso(1.0, 0.0) == 0.0
    assert fold_yaw_deg(math.radians(150)) == pytest.approx(30.0)


def test_rates_match_the_calibration(world: SimWorld) -> None:
    robot = husky(world)
    # a person 5 m ahead of the camera, facing it; one 2 m ahead for the legs, off to the side
    far = Person(world, 5.2, 0.0, math.pi, appearance=Appearance(height_m=1.75))
    legs_p = Person(world, 0.4127 + 2.0, -2.5, 0.0)  # outside the camera's view
    far.add_voice(60.0)
    src = ModelledCues.for_scene(world=world, robot=robot, people=[far, legs_p], seed=1)
    src = ModelledCues(
        world,
        [far, legs_p],
        robot_uid=src.robot_uid,
        robot_pose=src.robot_pose,
        params=NO_FP,
        seed=1,
    )
    cues = run(src, robot, 60.0)
    m = src.model
    frames = sum(1 for _ in range(int(60.0 * 5)))
    torso_hits = sum(
        any(near(t.range_m, t.bearing_rad, 5.2, 0.0, 2.0) for t in c.torsos) for c in cues
    )
    d_cam = 5.0
    assert src.counts["frames"] == frames
    assert binomial_ok(torso_hits, frames, m.p_torso(d_cam, 0.0)), (torso_hits, frames)
    # sound: 60 dB SPL at 1 m, heard from ~5 m over 40 dB ambient
    snr = 60.0 - 20.0 * math.log10(math.hypot(5.0, 0.0, 1.0 - far.face_center_world()[2])) - 40.0
    sound_hits = sum(1 for c in cues for s in c.sounds if not s.latched)
    assert binomial_ok(sound_hits, src.counts["sound_frames"], m.p_sound(snr))
    bearings = [s.bearing_rad for c in cues for s in c.sounds]
    assert all(abs(b) < math.radians(30) for b in bearings)


def test_leg_rate_matches_the_calibration(world: SimWorld) -> None:
    robot = husky(world)
    p = Person(world, 0.4127 + 3.0, 0.0, math.pi / 2)  # side-on: both legs in view
    base = ModelledCues.for_scene(world=world, robot=robot, people=[p])
    src = ModelledCues(
        world, [p], robot_uid=base.robot_uid, robot_pose=base.robot_pose, params=NO_FP, seed=2
    )
    cues = run(src, robot, 30.0)
    scans = src.counts["scans"]
    legs = sum(len(c.legs) for c in cues)
    r = math.hypot(3.0, 0.1)
    assert binomial_ok(legs, 2 * scans, src.model.p_leg(r)), (legs, scans, src.model.p_leg(r))
    for c in cues:
        for leg in c.legs:
            assert near(leg.range_m, leg.bearing_rad, 0.4127 + 3.0, 0.0, 0.5)


def test_same_seed_same_detections() -> None:
    def trace(seed: int) -> list[Cues]:
        with SimWorld(seed=5, renderer="tiny") as w:
            robot = husky(w)
            a = Person(w, 5.0, 0.5, math.pi)
            a.add_voice(62.0)
            b = Person(w, 2.5, -0.6, 2.0)
            src = ModelledCues.for_scene(world=w, robot=robot, people=[a, b], seed=seed)
            return run(src, robot, 10.0)

    first, again, other = trace(7), trace(7), trace(8)
    assert first == again
    assert first != other


def test_a_person_behind_another_is_hidden_from_the_torso_detector(world: SimWorld) -> None:
    robot = husky(world)
    # camera at x = 0.2: the front person 5 m from it, the one behind 8 m, same bearing
    front = Person(world, 5.2, 0.0, math.pi, appearance=Appearance(height_m=1.85))
    behind = Person(world, 8.2, 0.0, math.pi, appearance=Appearance(height_m=1.65))
    base = ModelledCues.for_scene(world=world, robot=robot, people=[front, behind])
    src = ModelledCues(
        world,
        [front, behind],
        robot_uid=base.robot_uid,
        robot_pose=base.robot_pose,
        params=NO_FP,
        seed=4,
    )
    truth = src._ground_truth(legs=True, torso=True)
    assert [e["torso_visible"] for e in truth["people"]] == [3, 0]
    assert truth["people"][1]["leg_visible"] == [False, False]
    cues = run(src, robot, 20.0)
    ranges = [t.range_m for c in cues for t in c.torsos]
    assert ranges, "the front person is detected"
    # every box is the front person's (the sim Kinect's fit: 5 m -> ~5.4 m, 8 m -> ~7 m)
    assert max(ranges) < 6.2, ranges
    assert not any(c.legs and max(leg.range_m for leg in c.legs) > 7.0 for c in cues)
    # moved aside, the back person is seen
    behind.set_pose(8.2, 1.5, math.pi)
    cues = run(src, robot, 20.0, start_s=20.0)
    assert sum(t.range_m > 6.2 for c in cues for t in c.torsos) > 0.5 * src.counts["frames"] / 2


def test_bad_models_are_refused(tmp_path: object) -> None:
    with pytest.raises(ConfigError):
        CueModel.from_dict({"torso": {}})
    with pytest.raises(ConfigError):
        CueModel.load("/nonexistent/p2_cues.json")
    d = json.loads(DEFAULT_MODEL_PATH.read_text())
    d["torso"]["p_detect"] = d["torso"]["p_detect"][:-1]
    with pytest.raises(ConfigError):
        CueModel.from_dict(d)


@pytest.mark.render
def test_calibration_pipeline_end_to_end() -> None:
    hog = measure_hog(scenes=1, ranges_m=(3.0, 6.0), yaws_deg=(0.0,), seed=2, renderer="tiny")
    legs = measure_legs(scenes=1, ranges_m=(1.5, 3.0), scans_per_range=1, seed=2)
    sound = measure_sound(snrs_db=(20.0,), windows=3, seed=2)
    model = fit_cue_model(hog, legs, sound)
    model["provenance"] = {"command": "test", "renderer_used": hog["renderer"]}
    m = CueModel.from_dict(json.loads(json.dumps(model)))
    assert m.torso_p.shape == (2, 1)
    assert sound["windows"] == [3] and 0 <= sound["hits"][0] <= 3
    # behind the array our MUSIC (front half-plane only) reports the front image, never the
    # true azimuth: the modelled mode's p_report_back is 0
    assert sound["behind"]["windows"] == 3 and sound["behind"]["at_true"] == 0
    assert m.sound_p_report_back == 0.0
    assert legs["legs"] == [2, 2]
    assert "| 6 |" in report_markdown(model)


def test_close_up_partial_boxes_range_too_far(world: SimWorld) -> None:
    """At 3 m side-on HOG boxes only part of the body (rendered mode); the modelled mode
    draws those boxes too, and the linear range fit puts them well beyond the person."""
    robot = husky(world)
    p = Person(world, 3.2, 0.0, math.pi / 2, appearance=Appearance(height_m=1.75))
    base = ModelledCues.for_scene(world=world, robot=robot, people=[p])
    src = ModelledCues(
        world, [p], robot_uid=base.robot_uid, robot_pose=base.robot_pose, params=NO_FP, seed=6
    )
    m = src.model
    assert m.p_torso(3.0, 90.0) < m.p_torso_partial(3.0, 90.0)
    ranges = [t.range_m for c in run(src, robot, 20.0) for t in c.torsos]
    assert len(ranges) > 0.5 * src.counts["frames"] * m.p_torso_partial(3.0, 90.0)
    assert min(ranges) > 4.5, ranges


def test_ray_tests_run_through_the_given_call(world: SimWorld) -> None:
    """With ``call`` (e.g. ``WorldThread.call``) the ground truth is read inside it."""
    robot = husky(world)
    p = Person(world, 4.2, 0.0, math.pi)
    calls: list[int] = []

    def on_world_thread(fn):  # type: ignore[no-untyped-def]
        calls.append(1)
        return fn()

    base = ModelledCues.for_scene(world=world, robot=robot, people=[p])
    src = ModelledCues(
        world,
        [p],
        robot_uid=base.robot_uid,
        robot_pose=base.robot_pose,
        seed=3,
        call=on_world_thread,
    )
    cues = run(src, robot, 1.0)
    # one call per 20 Hz tick with a sample due: legs (10 Hz) every other tick, sound (4 Hz)
    # every fifth, torso (5 Hz) every fourth (already a leg tick)
    assert len(calls) == sum(1 for k in range(20) if k % 2 == 0 or k % 5 == 0)
    assert any(c.torsos for c in cues) or any(c.legs for c in cues)


def test_table_lookups_are_np_interp_bit_for_bit() -> None:
    """The model's plain-Python interpolation returns exactly what ``np.interp`` does, on the
    shipped tables, inside, outside and on their knots (and with repeated knots)."""
    import numpy as np

    from hwbridge.perception.cues_modelled import CueModel, _interp

    m = CueModel.load()
    rng = np.random.default_rng(7)
    pairs = [
        ("leg_ranges_m", "leg_p"),
        ("leg_ranges_m", "leg_range_std_m"),
        ("leg_ranges_m", "leg_bearing_std_rad"),
        ("sound_snr_db", "sound_p"),
        ("sound_snr_db", "sound_bearing_std_rad"),
        ("sound_snr_db", "sound_power_db"),
    ]
    for xs_name, ys_name in pairs:
        xs, ys = getattr(m, xs_name), getattr(m, ys_name)
        span = float(xs[-1] - xs[0])
        probe = [*xs.tolist(), *rng.uniform(xs[0] - 0.2 * span, xs[-1] + 0.2 * span, 300)]
        for x in probe:
            assert m.interp(float(x), xs_name, ys_name) == float(np.interp(x, xs, ys))
    for r in rng.uniform(0.0, 12.0, 60):
        for yaw in rng.uniform(-5.0, 95.0, 5):
            rows = np.array([np.interp(yaw, m.torso_yaws_deg, row) for row in m.torso_p])
            assert m.p_torso(float(r), float(yaw)) == float(np.interp(r, m.torso_ranges_m, rows))
    xs_rep, ys_rep = [0.0, 1.0, 1.0, 2.0], [0.0, 1.0, 3.0, 4.0]
    for x in (-1.0, 0.0, 0.5, 1.0, 1.5, 2.0, 3.0, math.nan):
        got, want = _interp(x, xs_rep, ys_rep), float(np.interp(x, xs_rep, ys_rep))
        assert got == want or (math.isnan(got) and math.isnan(want))


@pytest.mark.parametrize("p_back", [0.0, 1.0])
def test_a_caller_behind_the_array_is_heard_at_both_candidates(
    world: SimWorld, p_back: float
) -> None:
    """A caller behind the robot, 155 deg off the microphones' heading: the shipped model
    (p_report_back 0, as measured on the sim's MUSIC) reports her front image, 25 deg; a
    model reporting the back (1.0) her true bearing; either way the observation carries the
    other as its mirror, so the fusion gets both cones."""
    import dataclasses

    robot = husky(world)
    caller = Person(world, 0.2 - 3.2, 3.2 * math.tan(math.radians(25.0)), 0.0)
    caller.add_voice(65.0)
    base = ModelledCues.for_scene(world=world, robot=robot, people=[caller])
    assert base.model.sound_p_report_back == 0.0
    src = ModelledCues(
        world,
        [caller],
        robot_uid=base.robot_uid,
        robot_pose=base.robot_pose,
        model=dataclasses.replace(base.model, sound_p_report_back=p_back),
        params=NO_FP,
        seed=4,
    )
    heard = [s for c in run(src, robot, 6.0) for s in c.sounds if not s.latched]
    assert len(heard) >= 10
    reported = 25.0 if p_back == 0.0 else 155.0
    for s in heard:
        assert s.mirror_rad is not None
        assert math.degrees(s.bearing_rad) == pytest.approx(reported, abs=12.0)
        assert math.degrees(s.mirror_rad) == pytest.approx(180.0 - reported, abs=12.0)


def test_refit_sound_keeps_the_other_parts() -> None:
    from hwbridge.perception.calibrate_cli import refit_sound

    old = json.loads(DEFAULT_MODEL_PATH.read_text())
    new = refit_sound(old, seed=5, sound_windows=1)
    assert new["torso"] == old["torso"] and new["legs"] == old["legs"]
    assert new["sound"]["seed"] == 5 and new["sound"]["behind"]["windows"] == 1
    assert "--only sound --seed 5" in new["provenance"]["sound_refit"]
    assert new["provenance"]["command"] == old["provenance"]["command"]
    CueModel.from_dict(new)


def _cue_stream(physics_hz: float) -> list[tuple[float, ...]]:
    """Modelled cues of a still Husky at a 10 Hz control rate for 8 s in a ``physics_hz``
    world: a caller who calls 1.2 s in every 3 s, a pair talking in turn, a walker crossing
    the view; per tick the stamp and every detection's range, bearing and power."""
    from hwbridge.sim.person import Walker

    with SimWorld(seed=4, renderer="tiny", physics_hz=physics_hz) as w:
        robot = husky(w)
        caller = Person(w, 5.5, -1.0, math.pi, appearance=Appearance(height_m=1.7))
        caller.add_voice(70.0, active=lambda t: (t - 0.3) % 3.0 < 1.2)
        a = Person(w, 6.0, 0.7, -math.pi / 2)
        b = Person(w, 6.0, 1.6, math.pi / 2)
        a.add_voice(62.0, active=lambda t: t % 6.0 < 2.2)
        b.add_voice(62.0, active=lambda t: (t - 3.0) % 6.0 < 2.2)
        walker = Person(w, 3.5, -3.0, math.pi / 2)
        Walker(w, walker, [(3.5, -3.0), (3.5, 3.0)], speed_m_s=0.6)
        src = ModelledCues.for_scene(world=w, robot=robot, people=[caller, a, b, walker], seed=11)
        out: list[tuple[float, ...]] = []
        for _ in range(80):
            w.run_for(0.1)
            c = src.observe(robot, w.now())
            row: list[float] = [c.stamp_s]
            row += [v for leg in c.legs for v in (leg.range_m, leg.bearing_rad)]
            row += [v for t in c.torsos for v in (t.range_m, t.bearing_rad)]
            row += [v for s in c.sounds for v in (s.bearing_rad, s.power, float(s.latched))]
            out.append(tuple(row))
        return out


def test_the_physics_rate_does_not_change_the_modelled_cues() -> None:
    """Detections are drawn per sample of simulated time, never per physics step: at 60 Hz
    a still robot gets the detections it gets at 240 Hz, draw for draw (the same count in
    every tick; values within the micrometres the robot settles differently on its tyres)."""
    fast, slow = _cue_stream(240.0), _cue_stream(60.0)
    assert [len(r) for r in fast] == [len(r) for r in slow]
    assert sum(len(r) > 1 for r in fast) > 60  # most ticks carry detections
    for r240, r60 in zip(fast, slow, strict=True):
        assert r60 == pytest.approx(r240, abs=1e-3)
