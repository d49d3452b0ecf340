"""Train the gesture classifier on emulated data and evaluate it on held-out users.

Used by ``hwbridge train gesture`` (:mod:`hwbridge.perception.cli`) and the benchmarks.
"""

from __future__ import annotations

import datetime
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from hwbridge.perception.adaboost import AdaBoostMH
from hwbridge.perception.gesture import GESTURE_CLASSES, NONE
from hwbridge.perception.gesture_data import DISTANCE_RANGE_M, GestureDataParams, GestureDataset

__all__ = [
    "DISTANCE_BANDS_M",
    "GestureMetrics",
    "TrainReport",
    "evaluate",
    "evaluate_by_distance",
    "train_and_report",
    "train_model",
]

MODEL_NAME = "gesture_adaboost.npz"
REPORT_NAME = "gesture_adaboost_report.md"

#: distance bands of the per-distance held-out figures, metres, ``[lo, hi)``
DISTANCE_BANDS_M: tuple[tuple[float, float], ...] = ((1.0, 1.5), (1.5, 2.0), (2.0, 3.0), (3.0, 4.0))


@dataclass(frozen=True)
class GestureMetrics:
    """Held-out figures. Confusion matrices are ``[true][predicted]`` in
    :data:`GESTURE_CLASSES` order."""

    n: int
    accuracy_argmax: float
    accuracy_at_threshold: float
    #: correct commands / commands issued (wave_left, wave_right) at the threshold
    command_precision: float
    #: correct commands / true waves at the threshold
    command_recall: float
    #: commands issued for the wrong side or during idling, at the threshold
    wrong_commands: int
    confusion_argmax: list[list[int]]
    confusion_at_threshold: list[list[int]]


def _confusion(truth: Sequence[str], pred: Sequence[str]) -> list[list[int]]:
    idx = {c: i for i, c in enumerate(GESTURE_CLASSES)}
    m = [[0] * len(GESTURE_CLASSES) for _ in GESTURE_CLASSES]
    for t, p in zip(truth, pred, strict=True):
        m[idx[t]][idx[p]] += 1
    return m


def evaluate(
    model: AdaBoostMH, x: npt.ArrayLike, y: Sequence[str], threshold: float | None = None
) -> GestureMetrics:
    """Figures of ``model`` on ``(x, y)`` at ``threshold`` (default the model's)."""
    truth = [str(v) for v in y]
    arg = model.predict(x, threshold=0.0)
    thr = model.predict(x, threshold=threshold)
    t = np.asarray(truth)
    a = np.asarray(arg)
    p = np.asarray(thr)
    issued = p != NONE
    waves = t != NONE
    correct_cmd = issued & (p == t)
    return GestureMetrics(
        n=len(truth),
        accuracy_argmax=float(np.mean(a == t)) if len(t) else float("nan"),
        accuracy_at_threshold=float(np.mean(p == t)) if len(t) else float("nan"),
        command_precision=float(correct_cmd.sum() / issued.sum()) if issued.any() else 1.0,
        command_recall=float(correct_cmd.sum() / waves.sum()) if waves.any() else float("nan"),
        wrong_commands=int((issued & (p != t)).sum()),
        confusion_argmax=_confusion(truth, arg),
        confusion_at_threshold=_confusion(truth, thr),
    )


def evaluate_by_distance(
    model: AdaBoostMH,
    data: GestureDataset,
    k: int,
    bands: Sequence[tuple[float, float]] = DISTANCE_BANDS_M,
) -> list[tuple[tuple[float, float], int, GestureMetrics]]:
    """:func:`evaluate` on the rows of ``data`` (window ``k``) whose user stands in each
    ``[lo, hi)`` band: ``(band, users, metrics)``; bands without rows are left out."""
    dist = np.asarray(data.distance_m, dtype=np.float64)
    out = []
    for lo, hi in bands:
        sel = (dist >= lo) & (dist < hi)
        if sel.any():
            users = len(set(data.user[sel].tolist()))
            out.append(((lo, hi), users, evaluate(model, data.x[k][sel], list(data.label[sel]))))
    return out


def train_model(
    x: npt.ArrayLike,
    y: Sequence[str] | npt.ArrayLike,
    *,
    rounds: int,
    threshold: float,
    params: GestureDataParams,
    window_frames: int,
    learning_rate: float = 1.0,
    progress: Callable[[int, int], None] | None = None,
) -> AdaBoostMH:
    """An AdaBoost.MH gesture model with the metadata :class:`GestureClassifier` needs."""
    model = AdaBoostMH(
        GESTURE_CLASSES,
        NONE,
        threshold=threshold,
        metadata={
            "feature_params": params.features.as_dict(),
            "window_frames": int(window_frames),
            "fps_hz": params.fps_hz,
        },
    )
    return model.fit(x, y, rounds, learning_rate=learning_rate, progress=progress)


@dataclass(frozen=True)
class TrainReport:
    """What :func:`train_and_report` produced."""

    model: AdaBoostMH
    held_out: GestureMetrics
    train: GestureMetrics
    summary: str
    report_path: Path
    model_path: Path


def _matrix_md(m: list[list[int]]) -> str:
    head = "| true \\ predicted | " + " | ".join(GESTURE_CLASSES) + " |\n"
    head += "|---" * (len(GESTURE_CLASSES) + 1) + "|\n"
    rows = "".join(
        f"| {c} | " + " | ".join(str(v) for v in row) + " |\n"
        for c, row in zip(GESTURE_CLASSES, m, strict=True)
    )
    return head + rows


def train_and_report(
    train: GestureDataset,
    test: GestureDataset,
    params: GestureDataParams,
    *,
    rounds: int,
    threshold: float,
    seed: int,
    out_dir: Path,
    learning_rate: float = 1.0,
    generation_s: float = float("nan"),
    command: str = "hwbridge train gesture",
    progress: Callable[[int, int], None] | None = None,
) -> TrainReport:
    """Train on ``train``, evaluate on ``test``, write the model and the report."""
    (k,) = params.window_frames
    t0 = time.monotonic()
    model = train_model(
        train.x[k],
        train.label,
        rounds=rounds,
        threshold=threshold,
        params=params,
        window_frames=k,
        learning_rate=learning_rate,
        progress=progress,
    )
    fit_s = time.monotonic() - t0
    held = evaluate(model, test.x[k], list(test.label))
    by_dist = evaluate_by_distance(model, test, k)
    tr = evaluate(model, train.x[k], list(train.label))
    n_train_users = len(set(train.user.tolist()))
    n_test_users = len(set(test.user.tolist()))
    meta: dict[str, Any] = model.metadata
    meta["training"] = {
        "seed": seed,
        "train_users": n_train_users,
        "test_users": n_test_users,
        "train_samples": len(train),
        "test_samples": len(test),
        "rounds": rounds,
        "learning_rate": learning_rate,
        "render_px": [params.width, params.height],
        "query_s": list(params.query_s),
        "box_jitter": params.box_jitter,
        "renderer_asked": params.renderer,
        "distance_m": list(DISTANCE_RANGE_M),
        "out_of_view": [train.out_of_view, test.out_of_view],
        "users_without_samples": [train.users_without_samples, test.users_without_samples],
        "held_out": asdict(held),
        "held_out_by_distance": [
            {"band_m": list(b), "users": u, **asdict(m)} for b, u, m in by_dist
        ],
    }
    out_dir.mkdir(parents=True, exist_ok=True)
    model_path = out_dir / MODEL_NAME
    model.save(model_path)
    used = np.unique(model.features)
    ch = np.bincount(used // (params.features.out_rows * params.features.out_cols), minlength=4)
    summary = (
        f"held-out users: accuracy {100 * held.accuracy_argmax:.1f} % (argmax), "
        f"{100 * held.accuracy_at_threshold:.1f} % at threshold {threshold}; command precision "
        f"{100 * held.command_precision:.1f} %, recall {100 * held.command_recall:.1f} % "
        f"({held.n} samples, {n_test_users} users)"
    )
    gen = (
        f"Rendering and features took {generation_s:.0f} s"
        if np.isfinite(generation_s)
        else "The datasets were loaded from a `--save-data` run"
    )
    times = ", ".join(f"{q} s" for q in params.query_s)
    from hwbridge.sim.bodies.create import CREATE_SPECS

    tilt_deg = -math.degrees(CREATE_SPECS["create2"].camera_pitch_rad)
    chans = ", ".join(str(int(c)) for c in ch)
    bands = "".join(
        f"| {lo:.1f}-{hi:.1f} | {u} | {m.n} | {100 * m.accuracy_argmax:.1f} | "
        f"{100 * m.accuracy_at_threshold:.1f} | {100 * m.command_precision:.1f} | "
        f"{100 * m.command_recall:.1f} | {m.wrong_commands} |\n"
        for (lo, hi), u, m in by_dist
    )
    dlo, dhi = DISTANCE_RANGE_M
    text = f"""# Gesture classifier (AdaBoost.MH): training report

Written by `{command}` on {datetime.date.today().isoformat()}. Running the same command again
gives the same users and frames (seeded) on the same renderer.

## Summary

{summary}.

## Data

- Users: {n_train_users} training, {n_test_users} held out: different seeded people
  (`draw_users(seed={seed}, split=0 or 1, n)`), each rendered waving the left hand, waving
  the right hand and idling. Distance {dlo:g}-{dhi:g} m, bearing +-10 deg, height
  1.55-1.95 m, random clothes, wave 1-2 Hz and 20-40 deg, light up to 35 deg off
  vertical, head and body sway 0-0.15 m.
- Camera: a simulated Create's laptop camera (0.30 m up, tilted {tilt_deg:.0f} deg up, 60 deg HFOV,
  {params.fps_hz:.0f} fps), rendered at {params.width}x{params.height} (the flow width of
  the feature pipeline).
- Samples: one feature vector at each of {times} after the wave starts (the arm rises in
  0.5 s), window k = {k} frames: {len(train)} training, {len(test)} held out.
- A sample is taken only while the face box lies wholly in the image (at run time no face,
  no decision): {train.out_of_view} training and {test.out_of_view} held-out query times
  were dropped for it, {train.users_without_samples} training and
  {test.users_without_samples} held-out users (standing closest, faces above the frame)
  gave no sample and are not counted above.
- The user rectangle is placed from the ground-truth face box, jittered by
  {100 * params.box_jitter:.0f} % of the face size (position and size), standing in for the
  tracked Haar face.
- {gen}; boosting {rounds} rounds took {fit_s:.1f} s.

## Held-out users

- Accuracy (argmax): **{100 * held.accuracy_argmax:.1f} %**
- At the decision threshold {threshold} (probability of the winning class; below it the
  answer is `none`): accuracy {100 * held.accuracy_at_threshold:.1f} %, command precision
  **{100 * held.command_precision:.1f} %**, command recall
  {100 * held.command_recall:.1f} %, wrong commands {held.wrong_commands}.

Per distance band (held-out users standing at ``lo <= d < hi`` m; accuracies and command
precision/recall in %, at the threshold unless marked argmax):

| distance, m | users | samples | accuracy (argmax) | accuracy | precision | recall | wrong |
|---|---|---|---|---|---|---|---|
{bands}
Confusion matrix, argmax:

{_matrix_md(held.confusion_argmax)}
Confusion matrix at the threshold:

{_matrix_md(held.confusion_at_threshold)}
## Training users (fit)

Accuracy (argmax) {100 * tr.accuracy_argmax:.1f} %, command precision at the threshold
{100 * tr.command_precision:.1f} %.

## Model

{rounds} stumps on {len(used)} distinct features of {model.n_features}. Features used per
channel (Fx+, Fx-, Fy+, Fy-): {chans}.
"""
    report_path = out_dir / REPORT_NAME
    report_path.write_text(text)
    return TrainReport(model, held, tr, summary, report_path, model_path)
