"""``hwbridge train gesture`` end to end on saved (synthetic) datasets: model, report, bar."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from hwbridge.cli import main
from hwbridge.perception.gesture import GESTURE_CLASSES, GestureClassifier
from hwbridge.perception.gesture_data import GestureDataset


def fake_dataset(
    rng: np.random.Generator, users: list[int], distance_m: float = 2.5, skipped: int = 0
) -> GestureDataset:
    labels, ids, xs = [], [], []
    for u in users:
        for c, name in enumerate(GESTURE_CLASSES):
            for _ in range(4):
                x = rng.random(4800).astype(np.float32) * 0.1
                x[c * 100 : c * 100 + 50] += 1.0  # class c moves in its own cells
                xs.append(x)
                labels.append(name)
                ids.append(u)
    return GestureDataset(
        {30: np.asarray(xs)},
        np.asarray(labels),
        np.asarray(ids),
        np.zeros(len(ids)),
        np.full(len(ids), distance_m),
        out_of_view=6 * skipped,
        users_without_samples=skipped,
    )


def test_train_gesture_from_saved_data(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    rng = np.random.default_rng(0)
    data = tmp_path / "data"
    data.mkdir()
    fake_dataset(rng, [0, 1, 2]).save(str(data / "gesture_train_data.npz"))
    # one held-out user at 1.2 m, one too close to be seen (no rows, but drawn)
    fake_dataset(rng, [100000], distance_m=1.2, skipped=1).save(
        str(data / "gesture_test_data.npz")
    )
    out = tmp_path / "model"
    argv = ["train", "gesture", "--out", str(out), "--data-dir", str(data)]
    rc = main([*argv, "--train-users", "3", "--test-users", "2", "--rounds", "12"])
    assert rc == 0
    cap = capsys.readouterr()
    assert "boosting" in cap.err and "12/12" in cap.err  # the progress bar, on stderr
    assert "accuracy 100.0 %" in cap.out
    clf = GestureClassifier.load(out / "gesture_adaboost.npz")
    assert clf.model.rounds == 12 and clf.threshold == 0.9
    report = (out / "gesture_adaboost_report.md").read_text()
    assert "| wave_left | 4 | 0 | 0 |" in report and "held out" in report
    # the per-distance table has the one band with held-out rows, and the dropped counts
    assert "| 1.0-1.5 | 1 | 12 | 100.0 | 100.0 | 100.0 | 100.0 | 0 |" in report
    assert "| 2.0-3.0 |" not in report
    flat = " ".join(report.split())
    assert "0 training and 6 held-out query times were dropped" in flat
    assert "0 training and 1 held-out users (standing closest" in flat
    bands = clf.model.metadata["training"]["held_out_by_distance"]
    assert [b["band_m"] for b in bands] == [[1.0, 1.5]] and bands[0]["n"] == 12
    # datasets that do not match the arguments are refused
    assert main([*argv, "--train-users", "4", "--test-users", "1"]) == 2
