"""Fusion of the modality grids, the enough-evidence threshold and the seed's target hold.

**Fusion** (paper III-B.3): the fused grid is the weighted average of the modality grids,
``sum_m w_m G_m / sum_m w_m``, with the seed's weights leg 2, torso 3, sound 4 (sound is
actively generated, torso has fewer false positives than legs). A modality without a grid
this cycle counts as all zeros (its weight stays in the denominator, as in the seed).

**Threshold**: ``(max_m w_m + margin) / sum_m w_m`` (margin 0.01; 4.01 / 9 = 0.4456 with the
default weights). A single modality peaks at ``w_m / sum w <= max w / sum w`` so it never
passes; any two overlapping modalities do (leg+torso 0.556, leg+sound 0.667,
torso+sound 0.778, all three 1.0).

**Target hold** (the seed's fusion node ``transitState``, ``eps = 0.01``): each cycle the best
cell (global argmax) is compared with the held target:

* best value > threshold + eps: if it is not more than ``switch_drop`` (0.05) below the held
  target's value it becomes the target (hold timer restarts); otherwise the held target is
  kept while the hold timer is below ``hold_s`` (5 s), else the target is dropped;
* otherwise the held target is kept while its value is above threshold - eps and the timer
  is below ``hold_s``, else dropped.

The held target moves with the robot's odometry (exact SE(2) by default; the seed's polar
shortcut as an option). Dropped = :attr:`TargetHold.target` is ``None`` (the seed publishes the
corner cell ``(-10, -10)`` with value 0); the seed then accepts a new best only on the next
cycle, here in the same cycle (a dropped target is no longer in the comparison).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

from hwbridge.errors import InvalidCommand
from hwbridge.perception.geometry import (
    MotionModel,
    as_pose,
    displacement,
    transform_polar,
    xy_to_polar,
)
from hwbridge.perception.grid import GridSpec
from hwbridge.types import Odometry, Pose2D

__all__ = [
    "SEED_WEIGHTS",
    "FusionParams",
    "Target",
    "TargetHold",
    "evidence_threshold",
    "fuse",
]

FloatArray = npt.NDArray[np.float64]

#: The seed's fusion weights.
SEED_WEIGHTS: Mapping[str, float] = {"leg": 2.0, "torso": 3.0, "sound": 4.0}


def evidence_threshold(weights: Mapping[str, float], margin: float = 0.01) -> float:
    """``(max weight + margin) / sum of weights``: the fused value two modalities must reach."""
    if not weights or any(w < 0.0 for w in weights.values()) or sum(weights.values()) <= 0:
        raise InvalidCommand("fusion weights must be >= 0 with a positive sum")
    return (max(weights.values()) + margin) / sum(weights.values())


def fuse(
    grids: Mapping[str, FloatArray], weights: Mapping[str, float], spec: GridSpec
) -> FloatArray:
    """Weighted average of the modality grids; a modality missing from ``grids`` is zeros.

    Raises:
        InvalidCommand: a grid of a modality without a weight, or of the wrong shape.
    """
    total = sum(weights.values())
    if total <= 0.0:
        raise InvalidCommand("fusion weights must have a positive sum")
    out = np.zeros(spec.shape)
    for name, grid in grids.items():
        if name not in weights:
            raise InvalidCommand(f"no fusion weight for modality {name!r}")
        if grid.shape != spec.shape:
            raise InvalidCommand(f"{name} grid has shape {grid.shape}, expected {spec.shape}")
        out += weights[name] * grid
    out /= total
    return out


@dataclass(frozen=True)
class FusionParams:
    """Fusion and target-hold settings (seed values).

    Attributes:
        weights: per-modality weights (leg 2, torso 3, sound 4).
        threshold_margin: the 0.01 in ``(max w + 0.01) / sum w``.
        eps: the hysteresis of the target hold (0.01).
        switch_drop: a new best more than this below the held target does not replace it
            (0.05).
        hold_s: how long a target is held without being re-accepted (5 s; the unused
            constructor of the seed's fusion node says 10 s).
        motion_model: odometry compensation of the held target (``"exact"`` or ``"seed"``).
    """

    weights: Mapping[str, float] = field(default_factory=lambda: dict(SEED_WEIGHTS))
    threshold_margin: float = 0.01
    eps: float = 0.01
    switch_drop: float = 0.05
    hold_s: float = 5.0
    motion_model: MotionModel = "exact"

    @property
    def threshold(self) -> float:
        """The enough-evidence threshold."""
        return evidence_threshold(self.weights, self.threshold_margin)


@dataclass(frozen=True)
class Target:
    """The attended person: a point in the robot frame and its fused value.

    Attributes:
        x_m, y_m: position (REP-103 robot frame) at the time of the last update.
        value: fused value when the target was accepted.
        accepted_stamp_s: when it was last accepted.
        held: ``True`` when kept by the hold rather than accepted this cycle.
    """

    x_m: float
    y_m: float
    value: float
    accepted_stamp_s: float
    held: bool = False

    @property
    def range_m(self) -> float:
        """Distance from the robot, metres."""
        return math.hypot(self.x_m, self.y_m)

    @property
    def bearing_rad(self) -> float:
        """Bearing from the robot's heading, radians."""
        return math.atan2(self.y_m, self.x_m)


class TargetHold:
    """The seed's target selection with hold and hysteresis (see the module docstring)."""

    def __init__(self, spec: GridSpec, params: FusionParams | None = None) -> None:
        self.spec = spec
        self.params = params or FusionParams()
        self.target: Target | None = None
        self._last_pose: Pose2D | None = None

    def reset(self) -> None:
        """Drop the target and the odometry reference."""
        self.target = None
        self._last_pose = None

    def release(self) -> None:
        """Drop the held target (the evidence it was accepted on was retracted); the next
        :meth:`update` picks the best cell afresh."""
        self.target = None

    def update(
        self, stamp_s: float, fused: FloatArray, robot_pose: Pose2D | Odometry | None = None
    ) -> Target | None:
        """One cycle: pick, keep or drop the target given this cycle's fused grid."""
        robot_pose = as_pose(robot_pose)
        p = self.params
        thr = p.threshold
        if robot_pose is not None:
            if self._last_pose is not None and self.target is not None:
                motion = displacement(self._last_pose, robot_pose)
                r, b = xy_to_polar(self.target.x_m, self.target.y_m)
                rn, bn, _ = transform_polar(r, b, motion, p.motion_model)
                t = self.target
                self.target = Target(
                    rn * math.cos(bn), rn * math.sin(bn), t.value, t.accepted_stamp_s, t.held
                )
            self._last_pose = robot_pose
        idx = np.unravel_index(int(np.argmax(fused)), fused.shape)
        best = float(fused[idx])
        held = self.target
        age = math.inf if held is None else stamp_s - held.accepted_stamp_s
        if best - thr > p.eps:
            if held is None or best - held.value > -p.switch_drop or age >= p.hold_s:
                self.target = Target(
                    float(self.spec.x_m[idx]), float(self.spec.y_m[idx]), best, stamp_s
                )
            else:
                self.target = Target(held.x_m, held.y_m, held.value, held.accepted_stamp_s, True)
        elif held is not None and held.value - thr > -p.eps and age < p.hold_s:
            self.target = Target(held.x_m, held.y_m, held.value, held.accepted_stamp_s, True)
        else:
            self.target = None
        return self.target
