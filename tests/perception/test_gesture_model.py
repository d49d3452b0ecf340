"""The shipped gesture model: loads, matches the feature pipeline, classifies freshly
generated simulated users (never seen in training) above a floor, and works end to end on
Haar-tracked faces in 640x480 frames from a simulated Create's camera."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from hwbridge.perception.face import FaceScorer
from hwbridge.perception.gesture import (
    GESTURE_CLASSES,
    NONE,
    WAVE_LEFT,
    WAVE_RIGHT,
    GestureClassifier,
    GestureRecognizer,
    MotionFeatureParams,
    default_model_path,
)
from hwbridge.perception.gesture_data import GestureDataParams, draw_users, generate
from hwbridge.perception.gesture_train import evaluate
from hwbridge.sim.person import Appearance, Person
from hwbridge.sim.robot import open_sim_create
from hwbridge.sim.world import SimWorld

pytestmark = pytest.mark.render

#: Floors for 2 fresh users x 3 gestures x 2 times (12 samples). The shipped report gives
#: the full held-out figures; these leave room for a different renderer and few samples.
ACCURACY_FLOOR = 0.8
PRECISION_FLOOR = 0.9


@pytest.fixture(scope="module")
def classifier() -> GestureClassifier:
    return GestureClassifier.load()


def test_shipped_model_matches_the_default_features(classifier: GestureClassifier) -> None:
    assert default_model_path().is_file()
    assert classifier.feature_params == MotionFeatureParams(window_frames=30)
    assert classifier.window_frames == 30
    assert set(classifier.model.classes) == set(GESTURE_CLASSES)
    assert classifier.threshold >= 0.8  # a high threshold, for precision
    assert "held_out" in classifier.model.metadata["training"]


def test_shipped_model_on_fresh_users(classifier: GestureClassifier) -> None:
    users = draw_users(seed=20261217, split=2, n=2)  # split 2: neither train nor held out
    params = GestureDataParams(query_s=(1.2, 1.8), window_frames=(30,))
    ds = generate(users, params, seed=5)
    assert len(ds) == 12
    m = evaluate(classifier.model, ds.x[30], list(ds.label))
    assert m.accuracy_argmax >= ACCURACY_FLOOR, m
    assert m.command_precision >= PRECISION_FLOOR, m
    assert m.command_recall > 0.5, m


def test_shipped_model_close_in(classifier: GestureClassifier) -> None:
    """A fresh user 1.3 m away, where the camera (30 deg up) looks steeply up at the face:
    the model trained on 2-4 m only decided none of these waves; the 1-4 m one must."""
    (user,) = draw_users(seed=20261217, split=2, n=1)
    user = dataclasses.replace(user, distance_m=1.3)
    params = GestureDataParams(query_s=(1.2, 1.8), window_frames=(30,))
    ds = generate([user], params, seed=5)
    assert len(ds) == 6 and ds.out_of_view == 0  # the face is in view at 1.3 m
    assert np.all(ds.distance_m == 1.3)
    m = evaluate(classifier.model, ds.x[30], list(ds.label))
    assert m.accuracy_argmax >= ACCURACY_FLOOR, m
    assert m.command_precision >= PRECISION_FLOOR, m
    assert m.command_recall > 0.5, m


def test_end_to_end_haar_tracked_wave_on_a_create_camera(classifier: GestureClassifier) -> None:
    """640x480 frames: Haar face score + tracker place the rectangle; the decision is the
    waved side (a wave begun after the arm was seen at rest: the default onset gate), and
    after reset() the history is empty (the paper's fix)."""
    with SimWorld(seed=3) as world:
        robot = open_sim_create(world, ir=False, speaker=False, leds=False)
        cam = robot.camera
        person = Person(world, 2.5, 0.2, math.pi, appearance=Appearance(height_m=1.75), name="user")
        pos, _ = cam.pose()  # type: ignore[attr-defined]
        person.look_at(*pos)
        scorer = FaceScorer()
        rec = GestureRecognizer(classifier)
        steps = round(1 / (30 * world.dt))
        decided: dict[str, list[str]] = {}
        for side, label in (("left", WAVE_LEFT), ("right", WAVE_RIGHT)):
            rec.reset()
            out = []
            # the user waits for the glow (the onset gate needs the arm seen at rest):
            # 0.3 s, the shortest reaction of the p1_demo population
            for _ in range(9):
                world.step(steps)
                frame = cam.latest()
                assert frame is not None
                obs = scorer.update(frame)
                d = rec.update(frame, obs.face)
                out.append(d.label if d is not None else "-")
            assert rec.armed
            person.wave(side, world.now())  # type: ignore[arg-type]
            for _ in range(40):
                world.step(steps)
                frame = cam.latest()
                assert frame is not None
                obs = scorer.update(frame)
                d = rec.update(frame, obs.face)
                out.append(d.label if d is not None else "-")
            assert obs.score > 0 and obs.face is not None
            decided[label] = out
            person.stop_waving(world.now())
            world.run_for(0.6)
        for label, out in decided.items():
            # no decision before the 1 s window is full (it starts at the arm's rest)
            first = next(i for i, v in enumerate(out) if v != "-")
            assert first >= 30, (label, out)
            final = out[-8:]
            assert final.count(label) >= 6, (label, out)
            assert all(v in (label, NONE) for v in out[first:]), (label, " ".join(out))
        rec.reset()
        assert rec.features.available == 0
        assert np.isfinite(obs.face.size)
