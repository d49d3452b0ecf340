"""Measure the wave-onset gate's figures on rendered frames (prints them).

For sim users 1.3-4 m in front of a sim Create's camera (tiny renderer, 640x480, 30 fps,
Haar-tracked face as in the rendered pipeline): the per-frame user-centric motion energy
(:meth:`hwbridge.perception.gesture.MotionFeatures.energy`) of a still user, of a waving
user (1-2 Hz, 20-40 deg), and after the wave stops (the arm lowers). Printed per candidate
threshold: the share of still frames at or above it (rest missed), the longest run of
frames below it inside a wave (a run of ``rest_s`` or more would arm the gate on a wave's
tail), and the time from the stop to the first run of 6 frames at rest (the modelled
``settle_s``). Still-frame figures are per user (one odd user can keep a threshold from
being met: its share is printed as the worst user's).

    PYTHONPATH=. nice -n 10 python benchmarks/gesture_onset_energy.py [--users 3]
"""

from __future__ import annotations

import argparse
import math

import numpy as np

from hwbridge.perception.calibrate_p1_cli import _Rig
from hwbridge.perception.face import FaceScorer
from hwbridge.perception.gesture import GestureClassifier, MotionFeatures

THRESHOLDS = (0.05, 0.08, 0.1, 0.15, 0.2, 0.3)
REST_FRAMES = 6  # the settle time is to the first run of this many frames at rest


def _runs_below(e: list[float], thr: float) -> int:
    best = cur = 0
    for v in e:
        cur = cur + 1 if v < thr else 0
        best = max(best, cur)
    return best


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--users", type=int, default=3, help="users per distance")
    ap.add_argument("--seed", type=int, default=11)
    ap.add_argument("--dump", default="", help="save every frame's 1-frame features (.npz)")
    args = ap.parse_args()
    rng = np.random.default_rng(args.seed)
    params = GestureClassifier.load().feature_params
    rig = _Rig(seed=args.seed)
    still: list[list[float]] = []
    waves: list[list[float]] = []
    after: list[list[float]] = []
    dump: list[tuple[float, float, np.ndarray]] = []
    try:
        for d in (1.3, 2.0, 3.0, 4.0):
            for _ in range(args.users):
                person = rig.person(rng, d, redraws=5)
                if person is None:
                    continue
                person.look_at(*rig.cam.pose()[0])
                scorer, feats = FaceScorer(), MotionFeatures(params)
                trace: list[tuple[float, float]] = []
                t0 = rig.world.now() + 1.0
                t_stop = t0 + 3.0
                person.wave(
                    str(rng.choice(["left", "right"])),  # type: ignore[arg-type]
                    t0,
                    frequency_hz=float(rng.uniform(1.0, 2.0)),
                    amplitude_rad=math.radians(float(rng.uniform(20.0, 40.0))),
                )
                stopped = False
                while rig.world.now() < t_stop + 1.5:
                    img = rig.frame()
                    now = rig.world.now()
                    if not stopped and now >= t_stop:
                        person.stop_waving(now)
                        stopped = True
                    obs = scorer.update(img, img.stamp_s)
                    feats.update(img)
                    e = None if obs.face is None else feats.energy(obs.face)
                    if e is not None:
                        trace.append((now, e))
                        if args.dump:
                            v = feats.features(obs.face, k=1)
                            dump.append((d, now - t0, np.asarray(v, dtype=np.float32)))
                person.remove()
                still.append([e for t, e in trace if t - (t0 - 1.0) > 0.2 and t < t0])
                waves.append([e for t, e in trace if t0 + 0.5 <= t < t_stop])
                after.append([e for t, e in trace if t >= t_stop])
    finally:
        rig.close()
    if args.dump:
        np.savez_compressed(
            args.dump,
            distance_m=np.asarray([x[0] for x in dump]),
            t_s=np.asarray([x[1] for x in dump]),
            features=np.stack([x[2] for x in dump]),
        )
    s = np.concatenate([np.asarray(x) for x in still])
    w = np.concatenate([np.asarray(x) for x in waves])
    print(f"still frames {s.size}: energy max {s.max():.4f} p99 {np.percentile(s, 99):.4f}")
    print(
        f"wave frames {w.size}: energy min {w.min():.4f} p5 {np.percentile(w, 5):.4f} "
        f"median {np.median(w):.4f}"
    )
    print(
        "thr     still>=thr (all / worst user)  longest wave run <thr (frames)  "
        "settle after stop (s, max/median)"
    )
    for thr in THRESHOLDS:
        miss = float(np.mean(s >= thr))
        worst = max(float(np.mean(np.asarray(x) >= thr)) for x in still if x)
        run = max(_runs_below(x, thr) for x in waves)
        settle = []
        for x in after:
            below = [i for i in range(len(x)) if all(v < thr for v in x[i : i + REST_FRAMES])]
            settle.append(below[0] / 30.0 if below else math.inf)
        print(
            f"{thr:<7} {miss:10.3f} / {worst:.3f}  {run:30d}  "
            f"{max(settle):.2f} / {np.median(settle):.2f}"
        )


if __name__ == "__main__":
    main()
