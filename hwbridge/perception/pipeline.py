"""The paper-2 estimation chain in one object: detections → track banks → grids → fused target.

:class:`FusionPipeline` runs the seed's 5 Hz cycle: leg, torso and sound observations of the
cycle go to their :class:`~hwbridge.perception.tracks.TrackBank`; the tracks are rendered to
:mod:`evidence grids <hwbridge.perception.grid>` (legs and torso as normals, sound as a
cone); the grids are fused and :class:`~hwbridge.perception.fusion.TargetHold` picks the
target. Detection is not part of it (run :mod:`~hwbridge.perception.legs`,
:mod:`~hwbridge.perception.torso`, :mod:`~hwbridge.perception.sound` at their own rates and
pass their latest outputs).

**Sound mirrors** (a linear array, :mod:`hwbridge.perception.sound`): an observation still
ambiguous (``SoundBearing.mirror_rad``) feeds the sound bank both candidates, so the sound
grid holds a cone at each; the other modalities decide between them in the fusion (a person
there, with legs or torso, or nobody). When an observation resolves the ambiguity (the
robot turned), the sound tracks on the directions it refuted are dropped at once (not after
the bank's missed cycles), and a held target on a refuted direction is released, so the
hold does not keep the robot on evidence that has been explained away.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

from hwbridge.perception.fusion import FusionParams, Target, TargetHold, fuse
from hwbridge.perception.geometry import MotionModel, as_pose
from hwbridge.perception.grid import GridSpec, render_tracks
from hwbridge.perception.legs import LegDetection, filter_leg_measurements
from hwbridge.perception.sound import SoundBearing
from hwbridge.perception.torso import TorsoDetection
from hwbridge.perception.tracks import (
    LEG_TRACKS,
    SOUND_TRACKS,
    TORSO_TRACKS,
    Track,
    TrackBank,
    TrackParams,
)
from hwbridge.types import Odometry, Pose2D

__all__ = ["FusionPipeline", "FusionResult", "PipelineParams"]

FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True)
class PipelineParams:
    """Settings of the whole chain (seed defaults everywhere).

    Attributes:
        grid: grid size and resolution.
        leg_tracks, torso_tracks, sound_tracks: the three banks.
        fusion: weights, threshold and target hold.
        cone_max_range_m: the sound cone's cap (paper 10 m; ``None`` = seed code, no cap).
        leg_max_range_m, leg_merge_distance_m: the seed leg grid's input filter.
        motion_model: if set, overrides the motion model of the banks and the target hold.
        refute_radius_rad: a sound track, or a held target, within this of a refuted mirror
            direction is dropped, unless a candidate of this cycle's sounds is as near
            (default: the sound bank's 30° gate, within which the refuted images were
            associated to that track).
    """

    grid: GridSpec = field(default_factory=GridSpec)
    leg_tracks: TrackParams = LEG_TRACKS
    torso_tracks: TrackParams = TORSO_TRACKS
    sound_tracks: TrackParams = SOUND_TRACKS
    fusion: FusionParams = field(default_factory=FusionParams)
    cone_max_range_m: float | None = 10.0
    leg_max_range_m: float = 10.0
    leg_merge_distance_m: float = 1.0
    motion_model: MotionModel | None = None
    refute_radius_rad: float = math.radians(30.0)


@dataclass(frozen=True)
class FusionResult:
    """One cycle's output.

    Attributes:
        stamp_s: the cycle's time.
        grids: the modality grids (``"leg"``, ``"torso"``, ``"sound"``), values in [0, 1].
        fused: the fused grid.
        tracks: each bank's tracks after the cycle.
        best_value: the fused grid's maximum; ``best_xy_m`` its cell centre.
        threshold: the enough-evidence threshold.
        target: the held target, ``None`` when there is not enough evidence.
    """

    stamp_s: float
    grids: dict[str, FloatArray]
    fused: FloatArray
    tracks: dict[str, list[Track]]
    best_value: float
    best_xy_m: tuple[float, float]
    threshold: float
    target: Target | None


class FusionPipeline:
    """Track banks, evidence grids, fusion and target hold for legs, torso and sound."""

    def __init__(self, params: PipelineParams | None = None) -> None:
        p = params or PipelineParams()
        if p.motion_model is not None:
            m = p.motion_model
            p = dataclasses.replace(
                p,
                leg_tracks=dataclasses.replace(p.leg_tracks, motion_model=m),
                torso_tracks=dataclasses.replace(p.torso_tracks, motion_model=m),
                sound_tracks=dataclasses.replace(p.sound_tracks, motion_model=m),
                fusion=dataclasses.replace(p.fusion, motion_model=m),
            )
        self.params = p
        self.banks = {
            "leg": TrackBank(p.leg_tracks),
            "torso": TrackBank(p.torso_tracks),
            "sound": TrackBank(p.sound_tracks),
        }
        self.hold = TargetHold(p.grid, p.fusion)

    def reset(self) -> None:
        """Forget every track and the target."""
        for bank in self.banks.values():
            bank.reset()
        self.hold.reset()

    def update(
        self,
        stamp_s: float,
        legs: Sequence[LegDetection] = (),
        torsos: Sequence[TorsoDetection] = (),
        sounds: Sequence[SoundBearing] = (),
        robot_pose: Pose2D | Odometry | None = None,
    ) -> FusionResult:
        """Run one cycle with this cycle's detections (robot frame) and odometry pose."""
        robot_pose = as_pose(robot_pose)
        p = self.params
        leg_z = filter_leg_measurements(list(legs), p.leg_max_range_m, p.leg_merge_distance_m)
        tracks = {
            "leg": self.banks["leg"].update(stamp_s, leg_z, robot_pose),
            "torso": self.banks["torso"].update(
                stamp_s, [(t.range_m, t.bearing_rad) for t in torsos], robot_pose
            ),
            "sound": self.banks["sound"].update_bearings(
                stamp_s, [b for s in sounds for b in s.candidates_rad], robot_pose
            ),
        }
        refuted = self._refuted(sounds)
        if refuted:
            gone = [t.id for t in tracks["sound"] if refuted(t.bearing_rad)]
            if gone:
                self.banks["sound"].remove(gone)
                tracks["sound"] = self.banks["sound"].tracks
            held = self.hold.target
            if held is not None and refuted(held.bearing_rad):
                self.hold.release()
        grids = {
            "leg": render_tracks(p.grid, tracks["leg"], "normal"),
            "torso": render_tracks(p.grid, tracks["torso"], "normal"),
            "sound": render_tracks(p.grid, tracks["sound"], "cone", p.cone_max_range_m),
        }
        fused = fuse(grids, p.fusion.weights, p.grid)
        idx = np.unravel_index(int(np.argmax(fused)), fused.shape)
        target = self.hold.update(stamp_s, fused, robot_pose)
        return FusionResult(
            stamp_s,
            grids,
            fused,
            tracks,
            float(fused[idx]),
            (float(p.grid.x_m[idx]), float(p.grid.y_m[idx])),
            p.fusion.threshold,
            target,
        )

    def _refuted(self, sounds: Sequence[SoundBearing]) -> Callable[[float], bool] | None:
        """A test "this bearing is on a refuted mirror direction" for this cycle's sounds,
        or ``None`` when none was refuted."""
        dirs = [r for s in sounds for r in s.refuted_rad]
        if not dirs:
            return None
        keep = [b for s in sounds for b in s.candidates_rad]
        rad = self.params.refute_radius_rad

        def near(a: float, b: float) -> bool:
            return abs(math.remainder(a - b, math.tau)) < rad

        def test(bearing_rad: float) -> bool:
            return any(near(bearing_rad, r) for r in dirs) and not any(
                near(bearing_rad, k) for k in keep
            )

        return test
