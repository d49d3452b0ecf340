"""Smoke tests: the examples and benchmark scripts run headless to the end (exit 0).

They print figures; nothing here checks a timing, only that each script completes and
prints what it promises.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]


def _run(*argv: str, timeout_s: float = 120) -> str:
    proc = subprocess.run(
        [sys.executable, *argv],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=timeout_s,
    )
    assert proc.returncode == 0, f"{argv}\nstdout:\n{proc.stdout}\nstderr:\n{proc.stderr}"
    return proc.stdout


@pytest.mark.parametrize("backend", ["sim", "hil"])
def test_example_drive_square(backend: str) -> None:
    out = _run("examples/drive_square.py", "--backend", backend, "--side", "0.3")
    assert "finished: True" in out and "truth:" in out


def test_benchmark_oi_stream_runs() -> None:
    # one run per path of the kinds there are (in this process, in a child process, the
    # floors), the default list only: the whole set takes minutes on a loaded machine
    out = _run(
        "benchmarks/oi_stream.py",
        *("--frames", "2000", "--seconds", "0.5", "--repeats", "1", "--default-only"),
        *("--before-rev", "", "--paths", "old,two frames per wake-up,floor blocking read"),
    )
    assert "above the floor" in out
    assert "frames/s" in out or "frames" in out


def test_benchmark_sim_rtf_quick_runs() -> None:
    out = _run("benchmarks/sim_rtf.py", "--quick", timeout_s=240)
    assert "bare" in out
