"""Modelled paper-1 face score: the field-of-view tests and the shipped grid's draws."""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from hwbridge.perception.onset import OnsetGate
from hwbridge.perception.p1_modelled import (
    FACE_HALF_M,
    ModelledPerception,
    P1PerceptionModel,
    UserView,
    face_in_view,
)

VFOV = 2 * math.atan(math.tan(math.radians(30)) * 3 / 4)  # 640x480 at 60 deg: ~46.8 deg


def test_face_in_view_needs_the_whole_face_box_inside_the_frame() -> None:
    half = 0.5 * VFOV
    assert face_in_view(0.0, 3.0, VFOV)
    edge = half - math.atan2(FACE_HALF_M, 3.0)
    assert face_in_view(edge - 1e-3, 3.0, VFOV) and face_in_view(-(edge - 1e-3), 3.0, VFOV)
    assert not face_in_view(edge + 1e-3, 3.0, VFOV)
    # the same elevation is out of view nearer (the face box is larger)
    assert face_in_view(edge - 0.01, 3.0, VFOV) and not face_in_view(edge - 0.01, 1.0, VFOV)


def scores(model: P1PerceptionModel, view: UserView, n: int = 60) -> list[int]:
    perc = ModelledPerception(model, lambda _t: view, np.random.default_rng(3))
    return [perc.face_score(None, i / 10) for i in range(n)]  # type: ignore[arg-type]


def test_a_face_above_the_frame_scores_zero_and_one_in_it_is_scored() -> None:
    m = P1PerceptionModel.load()
    assert m.vfov_rad is not None and abs(m.vfov_rad - VFOV) < 1e-6
    ahead = UserView(2.0, 0.0, 0.0, elevation_rad=0.1)
    above = UserView(2.0, 0.0, 0.0, elevation_rad=0.5 * VFOV)
    unknown = UserView(2.0, 0.0, 0.0)  # no elevation: horizontal test only
    assert np.mean(scores(m, ahead)) > 5
    assert scores(m, above) == [0] * 60
    assert np.mean(scores(m, unknown)) > 5
    beside = UserView(2.0, 0.0, 0.6 * m.hfov_rad, elevation_rad=0.0)
    assert scores(m, beside) == [0] * 60


def test_shipped_grid_scores_far_faces_and_falls_with_head_yaw() -> None:
    m = P1PerceptionModel.load()
    for d in (3.5, 4.0):
        front = np.mean(scores(m, UserView(d, 0.0, 0.0, elevation_rad=0.0), 200))
        turned = np.mean(scores(m, UserView(d, math.radians(30), 0.0, elevation_rad=0.0), 200))
        assert front > 4 and turned == 0, (d, front, turned)


def _decide(
    gate: OnsetGate | None, view: Callable[[float], UserView], seed: int
) -> list[tuple[float, str]]:
    perc = ModelledPerception(
        P1PerceptionModel.load(), view, np.random.default_rng(seed), onset_gate=gate
    )
    out = []
    for i in range(60):  # 6 s at 10 Hz, listening from t = 0
        t = i / 10
        g = perc.gesture(None, t)  # type: ignore[arg-type]
        if g is not None:
            out.append((t, g))
    return out


def test_onset_gate_skips_a_wave_in_progress_at_election_until_the_arm_rests() -> None:
    """The previous command's tail (waving from before listening began, until 1.5 s) is not
    taken; a wave begun after the rest is, and only from its own onset."""
    gate = OnsetGate()

    def view(t: float) -> UserView:
        if t < 1.5:
            return UserView(2.0, 0.0, 0.0, "right", -1.0, 0.0)
        if t < 3.0:
            return UserView(2.0, 0.0, 0.0, None, None, 0.0)
        return UserView(2.0, 0.0, 0.0, "left", 3.0, 0.0)

    tail_taken = 0
    for seed in range(20):
        gated = _decide(gate, view, seed)
        assert all(t >= 3.0 for t, _ in gated), (seed, gated)
        ungated = _decide(None, view, seed)
        tail_taken += any(t < 1.5 for t, _ in ungated)
    assert tail_taken >= 10  # without the gate the tail is a command
    # the fresh wave is taken with the gate: some seed decides it, after its onset
    assert any(g == "wave_left" for seed in range(20) for _, g in _decide(gate, view, seed))


def test_onset_gate_takes_a_wave_begun_after_election_as_before() -> None:
    """User at rest when listening starts, waving from 0.8 s: identical decisions (time and
    label) with and without the gate."""

    def view(t: float) -> UserView:
        if t < 0.8:
            return UserView(2.5, 0.0, 0.0, None, None, 0.0)
        return UserView(2.5, 0.0, 0.0, "right", 0.8, 0.0)

    taken = 0
    for seed in range(20):
        gated = _decide(OnsetGate(), view, seed)
        ungated = _decide(None, view, seed)
        taken += bool(gated)
        assert [(t, g) for t, g in gated if g] == [(t, g) for t, g in ungated if g], seed
    assert taken >= 10
