"""``hwbridge calibrate p2-cues``: fit the modelled mode's cue model on the rendered mode.

Runs :mod:`hwbridge.perception.cues_calibration` (HOG on rendered sim frames, IAV on sim
laser scans, MUSIC on synthesised audio, all seeded) and writes the model JSON read by
:class:`~hwbridge.perception.cues_modelled.ModelledCues` (default: the shipped
``hwbridge/perception/models/p2_cues.json``) and a short Markdown report beside it. The same
arguments give the same file. ``--only sound`` re-measures and re-fits only the sound part
of an existing model (the HOG table takes the longest to measure and needs the renderer),
keeping the rest and noting the re-fit in the model's provenance.
"""

from __future__ import annotations

import argparse
import json
import logging
from pathlib import Path
from typing import Any

__all__ = ["DEFAULT_MODEL_PATH", "refit_sound", "register", "run_calibration"]

_log = logging.getLogger(__name__)

#: Where the shipped model lives.
DEFAULT_MODEL_PATH = Path(__file__).resolve().parent / "models" / "p2_cues.json"


def register(top: Any) -> None:
    """Add ``calibrate`` to the top-level subparsers: ``p2-cues`` here, ``p1-perception``
    from :mod:`hwbridge.perception.calibrate_p1_cli`."""
    from hwbridge.perception.calibrate_p1_cli import register_calibration

    cal = top.add_parser("calibrate", help="fit sensor models on the simulator")
    sub = cal.add_subparsers(dest="what", metavar="WHAT", required=True)
    register_calibration(sub)
    p = sub.add_parser("p2-cues", help="paper 2's modelled cues (HOG, IAV legs, MUSIC)")
    p.add_argument("--out", type=Path, default=DEFAULT_MODEL_PATH, help="model JSON to write")
    p.add_argument("--seed", type=int, default=0, help="base seed of the scenes")
    p.add_argument("--hog-scenes", type=int, default=8, help="scenes per HOG table cell")
    p.add_argument("--leg-scenes", type=int, default=6, help="scenes of the leg table")
    p.add_argument("--sound-windows", type=int, default=24, help="windows per SNR")
    p.add_argument("--renderer", default="auto", choices=("auto", "egl", "tiny"))
    p.add_argument("--raw", type=Path, default=None, help="also write the raw measurements")
    p.add_argument(
        "--only",
        choices=("sound",),
        default=None,
        help="re-fit only this part of the existing model at --out",
    )
    p.set_defaults(func=_main)


def run_calibration(
    *,
    seed: int = 0,
    hog_scenes: int = 8,
    leg_scenes: int = 6,
    sound_windows: int = 24,
    renderer: str = "auto",
) -> tuple[dict[str, Any], dict[str, Any]]:
    """Measure the three detectors and fit the model: ``(model, raw measurements)``."""
    from hwbridge.perception import cues_calibration as cc

    hog = cc.measure_hog(scenes=hog_scenes, seed=seed, renderer=renderer)
    legs = cc.measure_legs(scenes=leg_scenes, seed=seed)
    sound = cc.measure_sound(windows=sound_windows, seed=seed)
    model = cc.fit_cue_model(hog, legs, sound)
    model["provenance"] = {
        "command": (
            f"hwbridge calibrate p2-cues --seed {seed} --hog-scenes {hog_scenes} "
            f"--leg-scenes {leg_scenes} --sound-windows {sound_windows} --renderer {renderer}"
        ),
        "renderer_used": hog["renderer"],
    }
    return model, {"hog": hog, "legs": legs, "sound": sound}


def report_markdown(model: dict[str, Any]) -> str:
    """A short human-readable summary of a model."""
    t, lg, s = model["torso"], model["legs"], model["sound"]
    lines = [
        "# Paper 2 modelled cues: calibration report",
        "",
        f"Command: `{model['provenance']['command']}` "
        f"(renderer {model['provenance']['renderer_used']}).",
        "",
        "## Torso (HOG) true-positive rate per frame, range x body yaw",
        "",
        "| range m | " + " | ".join(f"{y:.0f} deg" for y in t["yaws_deg"]) + " |",
        "|---|" + "---|" * len(t["yaws_deg"]),
    ]
    for r, row in zip(t["ranges_m"], t["p_detect"], strict=True):
        lines.append(f"| {r:g} | " + " | ".join(f"{p:.2f}" for p in row) + " |")
    lines += [
        "",
        "Frames with only a partial box on the person (no true positive; the box is "
        f"{t['partial_height_ratio']:.2f} of the ground-truth height, median):",
        "",
        "| range m | " + " | ".join(f"{y:.0f} deg" for y in t["yaws_deg"]) + " |",
        "|---|" + "---|" * len(t["yaws_deg"]),
    ]
    for r, row in zip(t["ranges_m"], t["p_partial"], strict=True):
        lines.append(f"| {r:g} | " + " | ".join(f"{p:.2f}" for p in row) + " |")
    fit = t["range_fit"]
    lines += [
        "",
        f"False positives per frame: {t['false_positives_per_frame']:.3f}. Range fit "
        + (
            f"{fit['intercept_m']:.4f} m + {fit['slope_m_per_px']:.6f} m/px * h"
            if fit
            else "(none)"
        )
        + f" from {t['range_fit_pairs']} pairs at 3-7 m.",
        "",
        "## Legs (IAV) per-leg detection rate against range",
        "",
        "| range m | p | range std m | bearing std deg |",
        "|---|---|---|---|",
    ]
    for r, p, sr, sb in zip(
        lg["ranges_m"], lg["p_detect_leg"], lg["range_std_m"], lg["bearing_std_rad"], strict=True
    ):
        lines.append(f"| {r:g} | {p:.2f} | {sr:.3f} | {sb * 57.29578:.2f} |")
    lines += [
        "",
        f"False positives per scan (cluttered room): {lg['false_positives_per_scan']:.3f}.",
        "",
        "## Sound (MUSIC) detection rate against SNR",
        "",
        "| SNR dB | p | bearing std deg | median power dB |",
        "|---|---|---|---|",
    ]
    for q, p, sb, pw in zip(
        s["snr_db"], s["p_detect"], s["bearing_std_rad"], s["power_db"], strict=True
    ):
        lines.append(f"| {q:g} | {p:.2f} | {sb * 57.29578:.2f} | {pw:.1f} |")
    lines += ["", f"Noise-only windows with a source: {s['false_positives_per_window']:.3f}."]
    b = s.get("behind")
    if b:
        lines += [
            "",
            f"A talker behind the linear array ({b['snr_db']:g} dB SNR, {b['windows']} windows, "
            f"{b['heard']} with a source): {b['at_true']} reported at her true azimuth, "
            f"{b['at_mirror']} at her front mirror image: p_report_back = "
            f"{b['p_report_back']:.2f}.",
        ]
    prov = model["provenance"]
    if "sound_refit" in prov:
        lines += ["", f"Sound part re-fitted alone: `{prov['sound_refit']}`."]
    return "\n".join(lines) + "\n"


def refit_sound(model: dict[str, Any], *, seed: int = 0, sound_windows: int = 24) -> dict[str, Any]:
    """``model`` with its sound part re-measured and re-fitted (the rest kept)."""
    from hwbridge.perception import cues_calibration as cc

    sound = cc.measure_sound(windows=sound_windows, seed=seed)
    out = dict(model)
    out["sound"] = cc.fit_sound_model(sound)
    prov = dict(out.get("provenance", {}))
    prov["sound_refit"] = (
        f"hwbridge calibrate p2-cues --only sound --seed {seed} --sound-windows {sound_windows}"
    )
    out["provenance"] = prov
    return out


def _main(args: argparse.Namespace) -> int:
    out: Path = args.out
    if args.only == "sound":
        try:
            old = json.loads(out.read_text())
        except (OSError, ValueError) as exc:
            from hwbridge.errors import ConfigError

            raise ConfigError(f"--only needs an existing model at {out}: {exc}") from exc
        model = refit_sound(old, seed=args.seed, sound_windows=args.sound_windows)
        out.write_text(json.dumps(model, indent=1, sort_keys=True) + "\n")
        out.with_name(out.stem + "_report.md").write_text(report_markdown(model))
        _log.warning("re-fitted the sound part of %s", out)
        return 0
    model, raw = run_calibration(
        seed=args.seed,
        hog_scenes=args.hog_scenes,
        leg_scenes=args.leg_scenes,
        sound_windows=args.sound_windows,
        renderer=args.renderer,
    )
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(model, indent=1, sort_keys=True) + "\n")
    out.with_name(out.stem + "_report.md").write_text(report_markdown(model))
    if args.raw is not None:
        args.raw.write_text(json.dumps(raw) + "\n")
    _log.warning("wrote %s", out)
    return 0
