"""Detectors → pipeline on synthetic inputs: the caller among two people is the target."""

from __future__ import annotations

import math

from hwbridge.perception.legs import LegDetector
from hwbridge.perception.pipeline import FusionPipeline
from hwbridge.perception.sound import SoundObserver
from hwbridge.perception.torso import TorsoDetector, TorsoParams
from hwbridge.types import Image, SoundSource, SoundSources
from tests.perception.people import scene
from tests.perception.scans import cast

FOV = math.radians(57.0)
WIDTH = 640
FOCAL = 0.5 * WIDTH / math.tan(0.5 * FOV)
HEIGHT_M = 1.7


def frame_column(x: float, y: float) -> float:
    return 0.5 * WIDTH - FOCAL * y / x


def test_caller_is_chosen_over_a_silent_bystander() -> None:
    # Both within the detectors' working ranges: legs span >= 3 beams and the drawn bodies
    # (227 and 250 px tall) are ones the people detector finds.
    caller, bystander = (4.4, 0.8), (4.0, -1.1)  # robot frame, metres
    heights = (HEIGHT_M, HEIGHT_M)
    legs = [(px, py + s * 0.1, 0.06) for px, py in (caller, bystander) for s in (-1, 1)]
    scan = cast(circles=legs, walls=[((7.0, -5.0), (7.0, 5.0))], noise_m=0.003)
    people = [
        (frame_column(px, py), 40.0, FOCAL * h / px)
        for (px, py), h in zip((caller, bystander), heights, strict=True)
    ]
    image = Image(0.0, scene(people), FOV)
    leg_det = LegDetector()
    torso_det = TorsoDetector(TorsoParams(range_model="pinhole", person_height_m=HEIGHT_M))
    sound = SoundObserver()
    pipe = FusionPipeline()
    torsos = torso_det.detect(image)
    assert len(torsos) == 2
    caller_az = math.atan2(caller[1], caller[0])
    for k in range(10):
        t = 0.2 * k
        # The caller claps every second; the latch bridges the gaps.
        frame = SoundSources(t, (SoundSource(caller_az, 45.0),) if k % 5 == 0 else ())
        out = pipe.update(
            t,
            legs=leg_det.detect(scan),
            torsos=torsos,
            sounds=sound.observe(frame),
        )
        assert len(out.tracks["leg"]) == 2 and len(out.tracks["torso"]) == 2
        # the Kinect's linear array: her direction and its mirror behind (the robot does
        # not turn, so nothing tells them apart; nobody stands behind)
        assert sorted(round(tr.bearing_rad, 6) for tr in out.tracks["sound"]) == sorted(
            round(b, 6) for b in (caller_az, math.pi - caller_az)
        )
    assert out.target is not None and not out.target.held
    assert math.hypot(out.target.x_m - caller[0], out.target.y_m - caller[1]) < 0.75
    assert out.best_value > 0.9  # legs, torso and sound agree on the caller
    # The bystander has legs and a torso: above the threshold, but below the caller.
    cell = pipe.params.grid.cell_of(*bystander)
    assert cell is not None
    i, j = cell
    assert out.threshold < out.fused[i - 1 : i + 2, j - 1 : j + 2].max() < out.best_value
