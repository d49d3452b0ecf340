"""The wave-onset gate of paper 1's command: a robot takes only a wave begun after it began
listening.

Couture-Beil, Vaughan & Mori (CRV 2010, section 6.2) put their 3 errors in 77 tasks down to
a user who commanded one robot and then quickly selected another: "the newly selected
robot classifying the previously issued gesture". Their fix, clearing the flow history
whenever a robot is not selected, does not cover a wave still in progress at the moment
the next robot is elected: that robot's fresh window fills with the wave's tail. Their
users were told to select a robot and wave "once the robot starts to glow", so a command
begins with the arm at rest in front of a glowing robot. The gate asks exactly that: a
selected robot accepts a wave only after it has seen the user's arm at rest for
``rest_s`` since its election, and its decision window starts at that rest (a wave in
progress at election is the previous command's tail).

Rendered perception (:class:`~hwbridge.perception.gesture.GestureRecognizer`) measures
rest as the user-centric motion energy of each frame (mean of the 4800 rectified,
normalised flow features of that one frame) below ``rest_energy``; modelled perception
(:class:`~hwbridge.perception.p1_modelled.ModelledPerception`) reads rest from the ground
truth (no wave) and adds ``settle_s``, the time the rendered energy takes to fall below
the threshold once the waving stops (the arm is lowered). The figures are measured by
``benchmarks/gesture_onset_energy.py`` on rendered frames (see ``docs/select_and_command.md``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from hwbridge.errors import ConfigError

__all__ = ["OnsetGate"]


@dataclass(frozen=True)
class OnsetGate:
    """A wave counts only if it began after the arm was seen at rest since the election.

    Attributes:
        rest_energy: per-frame user-centric motion energy (mean rectified normalised flow,
            the feature's unit: ``|f| / (|f| + eps)`` per pixel) below which a frame is at
            rest.
        rest_s: how long the arm must be seen at rest, seconds.
        settle_s: modelled perception only: delay from the end of a wave (ground truth) to
            the rendered energy falling below ``rest_energy`` (the arm's lowering), seconds.
    """

    rest_energy: float = 0.02
    rest_s: float = 0.2
    settle_s: float = 0.5

    def __post_init__(self) -> None:
        for name in ("rest_energy", "rest_s", "settle_s"):
            v = getattr(self, name)
            if not (v >= 0 and math.isfinite(v)):
                raise ConfigError(f"OnsetGate.{name} must be finite and >= 0, got {v!r}")

    def rest_frames(self, fps_hz: float) -> int:
        """``rest_s`` in frames at ``fps_hz`` (at least 1)."""
        return max(1, math.ceil(self.rest_s * fps_hz - 1e-9))
