"""The rendered recogniser's wave-onset gate on synthetic frames: a hand-sized textured
patch beside a fixed face box, moving (a wave) or still. Deterministic (no renderer)."""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt
import pytest

from hwbridge.errors import ConfigError
from hwbridge.perception.gesture import WAVE_LEFT, WAVE_RIGHT, GestureClassifier, GestureRecognizer
from hwbridge.perception.onset import OnsetGate

FACE = (300.0, 120.0, 40.0, 40.0)  # x, y, w, h in 640x480 frame pixels


@pytest.fixture(scope="module")
def classifier() -> GestureClassifier:
    return GestureClassifier.load()


def _frames() -> tuple[npt.NDArray[np.uint8], npt.NDArray[np.uint8]]:
    rng = np.random.default_rng(4)
    bg = np.kron((rng.random((60, 80)) * 255).astype(np.uint8), np.ones((8, 8), np.uint8))
    patch = np.kron((rng.random((10, 10)) * 255).astype(np.uint8), np.ones((8, 8), np.uint8))
    return bg, patch


def frame(offset_px: float) -> npt.NDArray[np.uint8]:
    """The patch ``offset_px`` right of its rest place, beside the face."""
    bg, patch = _frames()
    img = bg.copy()
    x = 420 + round(offset_px)
    img[140:220, x : x + 80] = patch
    return img


def waving(i: int) -> npt.NDArray[np.uint8]:
    return frame(60.0 * math.sin(2 * math.pi * 1.5 * i / 30.0))


def test_gate_defaults_and_validation() -> None:
    g = OnsetGate()
    assert g.rest_frames(30.0) == math.ceil(g.rest_s * 30.0 - 1e-9) >= 1
    with pytest.raises(ConfigError):
        OnsetGate(rest_s=-0.1)
    with pytest.raises(ConfigError):
        OnsetGate(rest_energy=math.nan)


def test_energy_is_zero_still_and_high_while_the_hand_moves(classifier: GestureClassifier) -> None:
    rec = GestureRecognizer(classifier)
    rec.update(frame(0.0), FACE)
    assert rec.features.energy(FACE) is None  # the first frame only primes the flow
    rec.update(frame(0.0), FACE)
    e_still = rec.features.energy(FACE)
    rec.update(frame(12.0), FACE)
    e_move = rec.features.energy(FACE)
    assert e_still is not None and e_move is not None
    assert e_still < OnsetGate().rest_energy < e_move


def test_a_wave_in_progress_at_election_is_not_taken_until_the_arm_rests(
    classifier: GestureClassifier,
) -> None:
    gate = OnsetGate()
    rec = GestureRecognizer(classifier, onset_gate=gate)
    ungated = GestureRecognizer(classifier, onset_gate=None)
    rec.reset()  # elected with the wave going on
    ungated.reset()
    decided_ungated = 0
    for i in range(60):  # 2 s of the previous command's tail
        assert rec.update(waving(i), FACE) is None
        decided_ungated += ungated.update(waving(i), FACE) is not None
        assert not rec.armed
    assert decided_ungated == 60 - 30  # without the gate: a decision every frame once full
    n_rest = gate.rest_frames(30.0)
    # the arm comes down (one frame of motion), then rests
    for j in range(n_rest + 1):
        assert rec.update(frame(0.0), FACE) is None
        assert rec.armed == (j == n_rest)
    # the window restarted at the rest: none of the tail is left in it
    assert rec.features.available == n_rest
    out = [rec.update(waving(i), FACE) for i in range(40)]
    full = 30 - n_rest - 1  # the frame at which the window is full again
    assert all(d is None for d in out[:full])
    assert all(d is not None for d in out[full:])


def test_a_wave_begun_after_election_is_decided_as_without_the_gate(
    classifier: GestureClassifier,
) -> None:
    rec = GestureRecognizer(classifier)  # the default: gated
    ungated = GestureRecognizer(classifier, onset_gate=None)
    seq = [frame(0.0)] * 10 + [waving(i) for i in range(50)]
    for img in seq:
        a, b = rec.update(img, FACE), ungated.update(img, FACE)
        assert (a is None) == (b is None)
        if a is not None and b is not None:
            assert a.label == b.label and a.probabilities == b.probabilities
    assert rec.armed and b is not None
    rec.reset()
    assert not rec.armed and rec.features.available == 0


@pytest.mark.render
def test_rendered_wave_in_progress_at_election_is_skipped_then_a_new_one_taken(
    classifier: GestureClassifier,
) -> None:
    """A sim user 2.5 m in front of a sim Create's camera, Haar-tracked: listening starts
    while the user waves (the previous command's tail); the gated recogniser decides
    nothing, the ungated one takes the tail; once the arm is down and still, a new wave is
    decided by the gated one."""
    from hwbridge.perception.face import FaceScorer
    from hwbridge.sim.person import Appearance, Person
    from hwbridge.sim.robot import open_sim_create
    from hwbridge.sim.world import SimWorld

    with SimWorld(seed=3) as world:
        robot = open_sim_create(world, ir=False, speaker=False, leds=False)
        cam = robot.camera
        person = Person(world, 2.5, 0.2, math.pi, appearance=Appearance(height_m=1.75), name="user")
        person.look_at(*cam.pose()[0])  # type: ignore[attr-defined]
        scorer = FaceScorer()
        steps = round(1 / (30 * world.dt))
        gated = GestureRecognizer(classifier)
        ungated = GestureRecognizer(classifier, onset_gate=None)

        def tick() -> tuple[str, str]:
            world.step(steps)
            frame = cam.latest()
            assert frame is not None
            face = scorer.update(frame).face
            a, b = gated.update(frame, face), ungated.update(frame, face)
            return (a.label if a else "-", b.label if b else "-")

        person.wave("left", world.now())
        world.run_for(0.5)
        tail = [tick() for _ in range(40)]  # elected 0.5 s into the wave
        assert [a for a, _ in tail] == ["-"] * 40 and not gated.armed
        assert [b for _, b in tail].count(WAVE_LEFT) >= 3, tail  # the error the gate stops
        person.stop_waving(world.now())
        rest = [tick() for _ in range(24)]  # the arm lowers (0.5 s), then rests
        assert gated.armed and [a for a, _ in rest] == ["-"] * 24
        person.wave("right", world.now())
        fresh = [tick()[0] for _ in range(45)]
        assert fresh.count(WAVE_RIGHT) >= 6 and WAVE_LEFT not in fresh, fresh
