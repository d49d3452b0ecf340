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
rest as the user-centric motion energy of each frame
(:meth:`~hwbridge.perception.gesture.MotionFeatures.energy`: the 95th percentile over the
30 x 40 cells of that one frame's four rectified, normalised flow channels summed) below
``rest_energy``; modelled perception
(:class:`~hwbridge.perception.p1_modelled.ModelledPerception`) reads rest from the ground
truth (no wave) and adds ``settle_s``, the time the rendered energy takes to fall below
the threshold once the waving stops (the arm is lowered). The figures are measured by
``benchmarks/gesture_onset_energy.py`` on rendered frames (sim users 1.3-4 m, waving 1-2 Hz,
20-40 deg; see ``docs/select_and_command.md``): a still user's energy stays under 0.05
(7 of 8 users), a wave's frames fall under 0.15 for at most one frame in a row (the
hand's reversals), and after the wave stops the energy is under 0.15 from 0.53 s on (the
0.5 s the sim person takes to lower the arm); hence ``rest_energy`` 0.15, ``rest_s``
0.2 s (6 frames at 30 fps: six times the longest in-wave dip, and under the 0.3 s
shortest reaction to the glow of the p1_demo population) and ``settle_s`` 0.55 s.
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
        rest_energy: per-frame user-centric motion energy (the features' unit,
            ``|f| / (|f| + eps)`` summed over the four channels) below which a frame is at
            rest.
        rest_s: how long the arm must be seen at rest, seconds.
        settle_s: modelled perception only: delay from the end of a wave (ground truth) to
            the rendered energy falling below ``rest_energy`` (the arm's lowering), seconds.
    """

    rest_energy: float = 0.15
    rest_s: float = 0.2
    settle_s: float = 0.55

    def __post_init__(self) -> None:
        for name in ("rest_energy", "rest_s", "settle_s"):
            v = getattr(self, name)
            if not (v >= 0 and math.isfinite(v)):
                raise ConfigError(f"OnsetGate.{name} must be finite and >= 0, got {v!r}")

    def rest_frames(self, fps_hz: float) -> int:
        """``rest_s`` in frames at ``fps_hz`` (at least 1)."""
        return max(1, math.ceil(self.rest_s * fps_hz - 1e-9))
