"""``hwbridge train gesture``: render simulated users, train AdaBoost.MH, write the model and
its report.

::

    hwbridge train gesture --out hwbridge/perception/models      # the shipped model
    hwbridge train gesture --train-users 60 --test-users 20 --rounds 300 --out /tmp/g

Training users and held-out users are different seeded people (``draw_users(seed, 0, n)``
and ``draw_users(seed, 1, n)``). Writes ``gesture_adaboost.npz`` and
``gesture_adaboost_report.md`` into ``--out`` (and, with ``--save-data``, the feature
datasets). A progress bar goes to stderr. Exit status 0 on success, 2 on bad arguments.
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any, TextIO

__all__ = ["ProgressBar", "register", "train_gesture_command"]


class ProgressBar:
    """A one-line text progress bar on a stream (stderr by default); ``__call__(done, total)``."""

    def __init__(self, label: str, stream: TextIO | None = None, width: int = 30) -> None:
        self.label = label
        self.stream = stream if stream is not None else sys.stderr
        self.width = width
        self._t0 = time.monotonic()

    def __call__(self, done: int, total: int) -> None:
        frac = done / total if total else 1.0
        n = round(self.width * frac)
        el = time.monotonic() - self._t0
        eta = el / frac - el if frac > 0 else 0.0
        self.stream.write(
            f"\r{self.label} [{'#' * n}{'.' * (self.width - n)}] {done}/{total} "
            f"{el:5.0f} s elapsed, ~{eta:4.0f} s left"
        )
        if done >= total:
            self.stream.write("\n")
        self.stream.flush()


def register(top: Any) -> None:
    """Add ``train`` (with ``gesture``) to the top-level subparsers of ``hwbridge``."""
    train = top.add_parser("train", help="train a perception model from emulated data")
    sub = train.add_subparsers(dest="model", metavar="MODEL", required=True)
    p = sub.add_parser(
        "gesture",
        help="paper 1's wave classifier (AdaBoost.MH on motion features)",
        description="Render seeded simulated users waving left/right and idling through a "
        "simulated Create's camera, train AdaBoost.MH on the motion features, and write the "
        "model (.npz) and a training report (held-out users).",
    )
    p.add_argument("--out", type=Path, default=Path("gesture-model"), help="output folder")
    p.add_argument("--seed", type=int, default=0, help="root seed (default 0)")
    p.add_argument("--train-users", type=int, default=48, help="training users (default 48)")
    p.add_argument("--test-users", type=int, default=40, help="held-out users (default 40)")
    p.add_argument("--rounds", type=int, default=150, help="boosting rounds (default 150)")
    p.add_argument(
        "--threshold",
        type=float,
        default=0.9,
        help="decision threshold on the winner's probability (default 0.9)",
    )
    p.add_argument(
        "--window-frames", type=int, default=30, help="k, frames (default 30 = 1 s at 30 fps)"
    )
    p.add_argument(
        "--learning-rate",
        type=float,
        default=1.0,
        help="AdaBoost.MH shrinkage in (0, 1] (default 1: plain AdaBoost.MH)",
    )
    p.add_argument(
        "--renderer", choices=("auto", "egl", "tiny"), default="auto", help="sim renderer"
    )
    p.add_argument("--save-data", action="store_true", help="also write the feature datasets")
    p.add_argument(
        "--data-dir",
        type=Path,
        default=None,
        help="reuse the datasets a --save-data run wrote there (same users and parameters) "
        "instead of rendering",
    )
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=train_gesture_command)


def _command_line(args: argparse.Namespace) -> str:
    return (
        f"hwbridge train gesture --seed {args.seed} --train-users {args.train_users} "
        f"--test-users {args.test_users} --rounds {args.rounds} --threshold {args.threshold} "
        f"--window-frames {args.window_frames} --renderer {args.renderer}"
        + (f" --learning-rate {args.learning_rate}" if args.learning_rate != 1.0 else "")
    )


def train_gesture_command(args: argparse.Namespace) -> int:
    """Run ``hwbridge train gesture`` (see the module docstring)."""
    from hwbridge.perception.gesture_data import (
        GestureDataParams,
        GestureDataset,
        draw_users,
        generate,
    )
    from hwbridge.perception.gesture_train import train_and_report

    if args.train_users < 2 or args.test_users < 1 or args.rounds < 1:
        sys.stderr.write("need --train-users >= 2, --test-users >= 1, --rounds >= 1\n")
        return 2
    if not (0.0 <= args.threshold < 1.0) or args.window_frames < 1:
        sys.stderr.write("need 0 <= --threshold < 1 and --window-frames >= 1\n")
        return 2
    if not (0.0 < args.learning_rate <= 1.0):
        sys.stderr.write("need 0 < --learning-rate <= 1\n")
        return 2
    out: Path = args.out
    out.mkdir(parents=True, exist_ok=True)
    params = GestureDataParams(window_frames=(args.window_frames,), renderer=args.renderer)

    def bar(label: str) -> Callable[[int, int], None] | None:
        return None if args.quiet else ProgressBar(label)

    t0 = time.monotonic()
    if args.data_dir is not None:
        train = GestureDataset.load(str(args.data_dir / "gesture_train_data.npz"))
        test = GestureDataset.load(str(args.data_dir / "gesture_test_data.npz"))
        want = (args.train_users, args.test_users)
        got = (train.users_drawn, test.users_drawn)
        if got != want or args.window_frames not in train.x:
            sys.stderr.write(f"{args.data_dir}: datasets do not match the arguments\n")
            return 2
        gen_s = float("nan")
    else:
        train_users = draw_users(args.seed, 0, args.train_users)
        test_users = draw_users(args.seed, 1, args.test_users)
        train = generate(train_users, params, seed=args.seed, progress=bar("train users"))
        test = generate(test_users, params, seed=args.seed, progress=bar("test users "))
        gen_s = time.monotonic() - t0
    if args.save_data:
        train.save(str(out / "gesture_train_data.npz"))
        test.save(str(out / "gesture_test_data.npz"))
    report = train_and_report(
        train,
        test,
        params,
        rounds=args.rounds,
        threshold=args.threshold,
        learning_rate=args.learning_rate,
        seed=args.seed,
        out_dir=out,
        generation_s=gen_s,
        command=_command_line(args),
        progress=bar("boosting   "),
    )
    sys.stdout.write(report.summary + "\n")
    return 0
