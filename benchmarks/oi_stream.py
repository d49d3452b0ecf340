"""OI stream benchmarks: decoder throughput with corruption, and the driver's reader CPU.

Prints figures, asserts nothing. Run: ``.venv/bin/python benchmarks/oi_stream.py``
(``--frames N``, ``--seconds S`` to change the sizes).

1. **Decoder throughput.** A recorded-style Create 2 stream (libcreate-like 30-packet
   list, 75-byte frames, changing values) of ``--frames`` frames, with about 1 % of the
   bytes corrupted and a line of firmware-style text every ~200 frames, is fed to
   :class:`~hwbridge.create_oi.protocol.StreamDecoder` in 4 KiB chunks. The same bytes go
   through a naive fixed-offset decoder (frame *k* at offset ``k * 75``, checksum checked,
   no resync) as the reference, in the same run; it is also timed on the clean stream,
   where it recovers every frame.
2. **Reader CPU and latency.** :class:`~hwbridge.create_oi.driver.CreateOI` on a real
   pty whose other side (a child process, as a robot is outside the driver's process)
   streams frames every 15 ms, paced at line speed (115200 baud = 11520 bytes/s), in
   8-byte writes (a USB adapter's or pty's bursts) and in whole-frame writes, for the
   default packet list (79-byte frames) and for all 52 single Create 2 packets (135-byte
   frames, 78 % of the line). The reader thread measures its own CPU time
   (``time.thread_time``); the figure is that CPU time over the wall interval. The
   reader paths run in turn, in rotating order (the three of ``oi_reader_legacy.py`` in
   this process, the shipped ones each in a child process of its own); the machine's
   load moves all of them, so compare within one run:

   * ``old``: per-packet decode, an eager SI view of every field merged field by field,
     pyserial reads of the rest of the frame (pyserial's loop wakes per burst);
   * ``pyserial reads``: today's decode (one precompiled ``struct`` per packet list, lazy
     SI view, raw-level merge) with those reads;
   * ``wire-time wait``: today's decode, and after a read that leaves ``k`` bytes of a
     frame missing a sleep of ``k - 1`` byte-times less 0.5 ms, then ``os.read`` (the
     alternative evaluated, not shipped);
   * ``before per-frame cut``, ``before step cut`` and ``previous``: the shipped reader
     as it was before the per-frame work was cut, just before the Python steps per frame
     were cut, and just before the floor was measured and the last look-ups were cut
     (``--before-rev NAME=REV``, default :data:`BEFORE_REVS`): each revision's
     ``hwbridge`` is extracted with ``git archive`` into a temporary directory and
     measured by this script in a child process that imports it (skipped, with a note,
     when git or the revision is not there);
   * ``new``: as shipped (:class:`~hwbridge.create_oi.frame_reader.FrameReader`: the
     terminal's ``VMIN`` set to the bytes the frame still needs, ``poll``, ``os.read``;
     the per-frame work cut: raw wire values into odometry and the mode tracker, no
     per-frame enum-keyed look-ups, the thread's CPU clock read on demand; and fewer
     Python steps per frame: the reads inline, the sample and the pose made without the
     frozen dataclasses' ``__init__``, odometry's results in one call; and last, the
     twist made without its ``__init__`` too, the reader loop's look-ups bound once per
     thread and the counters' lock taken once per read), measured in a child process
     like the earlier revisions;
   * ``two frames per wake-up``: today's reader asking for one whole frame more than the
     next frame needs (``VMIN`` of two frames; ``oi_reader_legacy.py``, in this
     process): evaluated, not shipped, as every other frame (a bump, a cliff) is
     published 15 ms late;
   * ``floor``: no reader at all, the floor under any: a bare thread in a child process
     on the same paced pty that makes only the shipped reader's system calls (``VMIN``
     = the bytes the frame needs, ``poll``, ``os.read`` until the line is drained) and
     no Python work beside (:func:`_measure_floor`). Every run prints each path's CPU
     above it (us/frame): the Python work per frame, since the wake-up is the floor's;
   * ``floor blocking read``: the one-system-call-per-wake-up alternative, bare: a
     blocking ``os.read`` with ``VMIN`` = the bytes the frame still needs, no ``poll``.
     Linux (5.11 on) returns a non-canonical read with ``VMIN`` over 64 once 64 bytes
     are in, as a 64-byte piece (with ``VMIN`` left at 79 the rest of a frame would wait
     for the next frame's bytes), so a 79-byte frame takes two blocking reads, two
     wake-ups and two ``VMIN`` writes (79, then 15); for frames of up to 64 bytes it is
     one read.

   The CPU figures are of ``--repeats`` runs per path without instrumentation; one more
   run per path stamps every published frame (a call per frame on the reader thread,
   its CPU shown beside) for the latency: from the robot side writing a frame's last
   byte to the driver having published its sample (both ``time.monotonic``). Wake-ups
   are the reader's reads (and sleeps) per frame, where the path counts them.

   What the floor showed (one run, default list, 5 s runs, median of 3, load 9.3 -> 7.6 on
   the shared 2-core VM; % of one core, us per frame): old 4.74 % (711), previous 1.13 %
   (169), new 1.23 % (184), two frames per wake-up 0.79 % (119, latency median 13.5 ms),
   floor 0.54 % (81), floor blocking read 0.70 % (105). The wake-up and reads of one frame
   alone cost about half of the 1 % goal; the shipped reader is ~100 us per frame of
   Python above that, and previous and new differ by less than their run-to-run spread.
   The figures move with the machine's state more than with the code: the shipped reader
   read 2.1 % with the machine idle (load 0.2) and 1.1-1.3 % at loads of 7-33. Details
   in ``firmware_notes/create_oi.md``.
"""

from __future__ import annotations

import argparse
import bisect
import contextlib
import dataclasses
import json
import math
import multiprocessing
import os
import pty
import random
import subprocess
import sys
import tempfile
import time
import tty
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from hwbridge.create_oi import protocol as oi

MODEL = oi.OIModel.CREATE_2
#: Earlier shipped readers measured beside today's, (path name, git revision): the commit
#: the per-frame cut started from, the one the cut of the Python steps per frame started
#: from, and the one the floor measurement and the last cuts started from (the reader
#: just before them).
BEFORE_REVS = (
    ("before per-frame cut", "21a1e6b9f7c99e6d84154111c33bcacb4aba95bb"),
    ("before step cut", "30f9f78b14a644ee92c034335e88823134695cf5"),
    ("previous", "309cd082e2969775d993e0da713f12de167643dc"),
)
#: libcreate-like Create 2 list: 30 packets, 42 data bytes, 75-byte frames.
LC_LIKE_IDS = (
    7, 8, 9, 10, 11, 12, 13, 14, 15, 17, 18, 19, 20, 21, 22, 23, 24, 25, 26,
    35, 39, 40, 41, 43, 44, 45, 52, 53, 54, 58,
)  # fmt: skip
ALL_SINGLE_IDS = tuple(
    p for p in oi.packet_ids(MODEL) if 7 <= p <= 58 and not oi.packet_spec(MODEL, p).members
)


def make_stream(n_frames: int, ids: tuple[int, ...], seed: int = 1) -> bytes:
    """``n_frames`` good frames with plausible, changing values."""
    rng = random.Random(seed)
    out = bytearray()
    enc_l = enc_r = 0
    for k in range(n_frames):
        enc_l = (enc_l + rng.randint(0, 14) + 32768) % 65536 - 32768
        enc_r = (enc_r + rng.randint(0, 14) + 32768) % 65536 - 32768
        raw = {
            7: rng.choice((0, 0, 0, 1, 2)),
            19: rng.randint(-8, 8),
            20: rng.randint(-3, 3),
            21: 0,
            22: 16000 + rng.randint(-50, 50),
            23: -400 + rng.randint(-30, 30),
            24: 25,
            25: 2400 - k // 1000,
            26: 2696,
            35: 2,
            # requested speeds: the driver's zero command (its command check compares 41/42
            # with what it sent and faults after re-sends when they differ)
            39: 0,
            40: -32768,
            41: 0,
            42: 0,
            43: enc_l,
            44: enc_r,
            54: rng.randint(0, 300),
        }
        for p in ids:
            raw.setdefault(p, rng.randint(0, 1))
        out += oi.encode_stream_frame(MODEL, ids, raw)
    return bytes(out)


def damage(
    stream: bytes, corrupt_rate: float, text_every: int, frame_len: int
) -> tuple[bytes, int]:
    """XOR ~``corrupt_rate`` of the bytes; insert a text line every ~``text_every`` frames.

    Returns the damaged bytes and the number of frames left intact.
    """
    rng = random.Random(7)
    out = bytearray()
    intact = 0
    texts = (b"processor-sleep\r\n", b"bat:   min 2  sec 41  mV 16231  mA 1411  deg-C 26  \r\n")
    for start in range(0, len(stream), frame_len):
        frame = bytearray(stream[start : start + frame_len])
        hit = False
        for i in range(len(frame)):
            if rng.random() < corrupt_rate:
                frame[i] ^= rng.randint(1, 255)
                hit = True
        intact += not hit
        out += frame
        if rng.random() < 1.0 / text_every:
            out += rng.choice(texts)
    return bytes(out), intact


def naive_decode(data: bytes, ids: tuple[int, ...]) -> tuple[int, int]:
    """Frames at fixed offsets, checksum checked, no resync: (good, bad)."""
    length = oi.stream_frame_length(MODEL, ids)
    layout = []
    off = 2
    for p in ids:
        size = oi.packet_size(MODEL, p)
        layout.append((off + 1, p, size))
        off += 1 + size
    good = bad = 0
    for start in range(0, len(data) - length + 1, length):
        frame = data[start : start + length]
        if frame[0] != oi.STREAM_HEADER or sum(frame) & 0xFF:
            bad += 1
            continue
        raw: dict[int, int] = {}
        for o, p, size in layout:
            raw.update(oi.decode_packet_raw(MODEL, p, frame[o : o + size]))
        good += 1
    return good, bad


def bench_decoder(n_frames: int) -> None:
    ids = LC_LIKE_IDS
    length = oi.stream_frame_length(MODEL, ids)
    clean = make_stream(n_frames, ids)
    dirty, intact = damage(clean, corrupt_rate=0.01, text_every=200, frame_len=length)
    print(f"== decoder: {n_frames} Create 2 frames, {len(ids)} packets, {length} B/frame")
    print(
        f"   damaged stream: {len(dirty)} B ({len(dirty) - len(clean)} B of stray text, "
        f"~1 % of bytes corrupted; {intact} frames left intact)"
    )

    def run_decoder(data: bytes) -> tuple[float, oi.StreamDecoder, int]:
        dec = oi.StreamDecoder(MODEL, ids)
        t0 = time.perf_counter()
        n = 0
        for i in range(0, len(data), 4096):
            n += len(dec.feed(data[i : i + 4096]))
        return time.perf_counter() - t0, dec, n

    results = {}
    for name, data in (("clean", clean), ("damaged", dirty)):
        dt, dec, n = run_decoder(data)
        t_naive = time.perf_counter()
        good_naive, bad_naive = naive_decode(data, ids)
        dt_naive = time.perf_counter() - t_naive
        results[name] = (dt, n, dt_naive, good_naive)
        print(
            f"   {name:8s} StreamDecoder: {n:6d} good, {dec.corrupt_frames:5d} corrupt, "
            f"{dec.skipped_bytes:7d} B skipped; {dt:6.3f} s = {n / dt:9.0f} frames/s, "
            f"{len(data) / dt / 1e6:6.2f} MB/s"
        )
        print(
            f"   {name:8s} naive fixed-offset: {good_naive:6d} good, {bad_naive:5d} bad; "
            f"{dt_naive:6.3f} s = {good_naive / dt_naive:9.0f} good frames/s, "
            f"{len(data) / dt_naive / 1e6:6.2f} MB/s"
        )
    dt_c, _, dtn_c, _ = results["clean"]
    dt_d, n_d, dtn_d, good_naive_d = results["damaged"]
    print(
        f"   time ratio StreamDecoder / naive: clean {dt_c / dtn_c:.2f}x, damaged "
        f"{dt_d / dtn_d:.2f}x; intact frames recovered from the damaged stream: "
        f"{min(n_d, intact) / intact:.1%} vs naive {good_naive_d / intact:.1%}"
    )
    print(
        f"   damaged frames that passed the 8-bit checksum: at least {max(0, n_d - intact)} "
        f"of {n_frames - intact} (a single damaged byte is always caught; more pass ~1/256)"
    )
    print(
        f"   real-time margin: one 115200-baud robot streams 66.7 frames/s; this decoder "
        f"keeps up with {n_d / dt_d / 66.7:.0f} robots"
    )


class PacedRobot:
    """The robot side of a pty: streams frames every 15 ms at line speed; drains input.

    It runs in a child process (as a real robot is outside the driver's process), so its
    own Python work and the GIL do not count in, or disturb, the reader thread measured.
    """

    def __init__(self, ids: tuple[int, ...], baud: int = 115200, chunk: int = 8) -> None:
        self.master, self.slave = pty.openpty()
        tty.setraw(self.master)
        tty.setraw(self.slave)
        self.path = os.ttyname(self.slave)
        # the frames are made here, before the fork: on a loaded machine making them in
        # the child took longer than the driver waits for its first frame
        frames = make_stream(400, ids)
        keys = [_frame_key(f.raw) for f in oi.StreamDecoder(MODEL, ids).feed(frames)]
        ctx = multiprocessing.get_context("fork")
        self._stop = ctx.Event()
        self._results, sender = ctx.Pipe(duplex=False)
        self._proc = ctx.Process(
            target=_stream_frames,
            args=(self.master, ids, frames, keys, chunk, 10.0 / baud, self._stop, sender),
            daemon=True,
        )
        self._proc.start()
        sender.close()
        #: (monotonic time the frame's last byte was written, frame key), after close()
        self.sent: list[tuple[float, tuple[int, ...]]] = []

    def close(self) -> None:
        self._stop.set()
        with contextlib.suppress(EOFError):
            self.sent = self._results.recv()
        self._proc.join()
        os.close(self.master)
        os.close(self.slave)

    def latencies_ms(self, arrivals: list[tuple[float, tuple[int, ...]]]) -> list[float]:
        """Sorted, per arrival (time, frame key): ms since that frame's last byte was
        written (its latest send before the arrival)."""
        sends: dict[tuple[int, ...], list[float]] = {}
        for t, key in self.sent:
            sends.setdefault(key, []).append(t)
        out = []
        for t, key in arrivals:
            times = sends.get(key, [])
            i = bisect.bisect_right(times, t)
            if i:
                out.append(1e3 * (t - times[i - 1]))
        return sorted(out)


def _stream_frames(
    master: int,
    ids: tuple[int, ...],
    frames: bytes,
    keys: list[tuple[int, ...]],
    chunk: int,
    byte_s: float,
    stop: Any,
    results: Any,
) -> None:
    """The robot process: ``frames`` (400, :func:`make_stream`; ``keys``: their
    :func:`_frame_key`) every 15 ms, each in ``chunk``-byte writes at line speed."""
    length = oi.stream_frame_length(MODEL, ids)
    os.set_blocking(master, False)
    sent: list[tuple[float, tuple[int, ...]]] = []
    k = 0
    t_next = time.monotonic()
    while not stop.is_set():
        frame = frames[(k % 400) * length : (k % 400 + 1) * length]
        t_frame = t_next
        for i in range(0, length, chunk):
            part = frame[i : i + chunk]
            delay = t_frame + (i + len(part)) * byte_s - time.monotonic()
            if delay > 0:
                time.sleep(delay)
            with contextlib.suppress(BlockingIOError):
                os.write(master, part)
            with contextlib.suppress(BlockingIOError, OSError):
                os.read(master, 4096)  # drain the driver's commands
        sent.append((time.monotonic(), keys[k % 400]))  # its last byte is out
        k += 1
        t_next += 0.015
        delay = t_next - time.monotonic()
        if delay > 0:
            time.sleep(delay)
        elif delay < -0.1:
            t_next = time.monotonic()
    results.send(sent)


def _frame_key(raw: dict[int, int]) -> tuple[int, ...]:
    """Identifies one of the 400 frames of :func:`make_stream` (encoders, voltage, current)."""
    return tuple(raw.get(p, 0) for p in (43, 44, 22, 23, 19, 20))


@dataclass
class ReaderRun:
    """One measurement of one reader path."""

    cpu: float  # reader thread CPU over wall time, fraction of one core
    us_per_frame: float  # reader CPU per good frame, microseconds
    fps: float  # good frames per second
    corrupt: int
    lat50_ms: float  # median, last byte written -> frame published, ms
    lat95_ms: float  # 95th percentile of the same
    reads_per_frame: float  # counted reads only (reads + waits: wake-ups), else nan
    waits_per_frame: float
    error: str = ""  # the driver's stored error at the end of the run, if any


def _measure_reader(
    driver_cls: type, ids: tuple[int, ...], chunk: int, seconds: float, probe: bool = True
) -> ReaderRun:
    """One run of ``driver_cls`` against a :class:`PacedRobot`; ``probe``: stamp each
    published frame for the latency (a call per frame on the reader thread, which counts
    in its CPU; without it the latencies are NaN)."""
    import serial

    arrivals: list[tuple[float, dict[int, int]]] = []
    readers: list[object] = []

    class Counted(driver_cls):  # type: ignore[misc, valid-type]
        def _stream_reader(self, port: object) -> object:
            reader = super()._stream_reader(port)  # (once per connection)
            readers.append(reader)
            return reader

    on_frame = driver_cls._on_frame

    class Timed(Counted):
        def _on_frame(self, raw: dict[int, int], *args: object, **kwargs: object) -> None:
            on_frame(self, raw, *args, **kwargs)
            # published (the frame's key is taken after the run)
            arrivals.append((time.monotonic(), raw))

    robot = PacedRobot(ids, chunk=chunk)
    port = serial.Serial(robot.path, 115200, timeout=0.05)
    cls = Timed if probe else Counted
    drv = cls(port, MODEL, packet_ids=ids, connect_timeout_s=2.0, cmd_timeout_s=None)
    try:
        time.sleep(0.5)
        reader = readers[-1]
        r0, w0 = getattr(reader, "reads", 0), getattr(reader, "waits", 0)
        cpu0, good0, t0 = drv.reader_cpu_s, drv.counters["good_frames"], time.monotonic()
        n0 = len(arrivals)
        time.sleep(seconds)
        cpu1, good1, t1 = drv.reader_cpu_s, drv.counters["good_frames"], time.monotonic()
        r1, w1 = getattr(reader, "reads", 0), getattr(reader, "waits", 0)
        wall = t1 - t0
        frames = max(1, good1 - good0)
        window = arrivals[n0 : n0 + frames]
        error = "" if drv.error is None else repr(drv.error)
    finally:
        drv.close()
        port.close()
        robot.close()
    lat = robot.latencies_ms([(t, _frame_key(raw)) for t, raw in window]) or [float("nan")]
    paced = hasattr(reader, "reads")
    return ReaderRun(
        cpu=(cpu1 - cpu0) / wall,
        us_per_frame=(cpu1 - cpu0) / frames * 1e6,
        fps=frames / wall,
        corrupt=drv.counters["corrupt_frames"],
        lat50_ms=lat[len(lat) // 2],
        lat95_ms=lat[int(0.95 * (len(lat) - 1))],
        reads_per_frame=(r1 - r0) / frames if paced else math.nan,
        waits_per_frame=(w1 - w0) / frames if paced else math.nan,
        error=error,
    )


#: Floor paths (:func:`_measure_floor`): (path name, how the bare thread waits).
FLOOR_PATHS = (("floor", "poll"), ("floor blocking read", "read"))


def _measure_floor(
    ids: tuple[int, ...], chunk: int, seconds: float, kind: str, probe: bool
) -> ReaderRun:
    """The floor under any reader: a bare thread on the same paced pty (the port opened
    as the driver opens it, pyserial's posix ``Serial``) that only waits and reads, no
    decode, no sample. ``kind``:

    * ``"poll"``: the shipped reader's system calls without its Python: ``VMIN`` set to
      the bytes the frame still needs (written only when that changes), ``poll`` with
      the port's timeout, ``os.read`` until the line is drained (a 79-byte frame comes
      in a 64-byte piece and its rest);
    * ``"read"``: one blocking ``os.read`` per wake-up, ``VMIN`` = the bytes the frame
      still needs (capped at 255), no ``poll`` (the descriptor made blocking). On Linux
      5.11 and later a read with ``VMIN`` over 64 returns a 64-byte piece once 64 bytes
      are in, so a frame over 64 bytes takes two reads (and two ``VMIN`` writes).

    The frame position is tracked by counting bytes after one frame found by a decoder
    (a frame lost on the pty would shift it; none is). Wake-ups: the ``poll`` calls that
    returned ready, or the blocking reads. ``probe``: decode the bytes (for the latency;
    costs CPU, shown beside)."""
    import select
    import termios
    import threading

    import serial

    from hwbridge.thread_cpu import ThreadCpuClock

    robot = PacedRobot(ids, chunk=chunk)
    port = serial.Serial(robot.path, 115200, timeout=0.05)
    fd = port.fd
    length = oi.stream_frame_length(MODEL, ids)
    cpu = ThreadCpuClock()
    stop = threading.Event()
    started = threading.Event()
    counts = {"bytes": 0, "reads": 0, "waits": 0}
    arrivals: list[tuple[float, dict[int, int]]] = []

    def set_vmin(vmin: int) -> None:
        attrs = termios.tcgetattr(fd)
        attrs[6][termios.VMIN] = vmin
        attrs[6][termios.VTIME] = 0
        termios.tcsetattr(fd, termios.TCSANOW, attrs)

    def loop() -> None:
        # find the frame boundary once (a decoder, before the measured loop)
        dec = oi.StreamDecoder(MODEL, ids)
        sync = select.poll()
        sync.register(fd, select.POLLIN)
        set_vmin(1)
        while not stop.is_set():
            if sync.poll(50) and dec.feed_raw(os.read(fd, 256)):
                break
        pos = dec.buffered  # bytes of the next frame already taken
        probe_dec = dec if probe else None
        if kind == "read":
            os.set_blocking(fd, True)
        p = select.poll()
        p.register(fd, select.POLLIN | select.POLLPRI | select.POLLERR | select.POLLHUP)
        vmin = -1
        n_bytes = reads = waits = 0
        cpu.start()
        started.set()
        while not stop.is_set():
            need = min(length - pos, 255)
            if need != vmin:
                set_vmin(need)
                vmin = need
            if kind == "read":
                data = os.read(fd, 256)
                reads += 1
            else:
                if not p.poll(50):
                    continue
                data = os.read(fd, 256)
                reads += 1
                while len(data) % 64 == 0 and data:
                    try:
                        more = os.read(fd, 256)
                    except BlockingIOError:
                        break
                    data += more
                    if len(more) < 64:
                        break
            n_bytes += len(data)
            pos = (pos + len(data)) % length
            counts["bytes"], counts["reads"], counts["waits"] = n_bytes, reads, waits
            if probe_dec is not None:
                t = time.monotonic()
                arrivals.extend((t, raw) for raw in probe_dec.feed_raw(data))
        cpu.stop()

    thread = threading.Thread(target=loop, daemon=True)
    thread.start()
    try:
        if not started.wait(5.0):
            raise RuntimeError("the floor thread found no frame on the pty")
        time.sleep(0.5)
        cpu0, t0, c0 = cpu.seconds, time.monotonic(), dict(counts)
        time.sleep(seconds)
        cpu1, t1, c1 = cpu.seconds, time.monotonic(), dict(counts)
        n0 = len(arrivals)
    finally:
        stop.set()
        thread.join(timeout=2.0)  # (the stream goes on: a blocking read returns)
        port.close()
        robot.close()
    wall = t1 - t0
    frames = max(1, (c1["bytes"] - c0["bytes"]) // length)
    window = arrivals[n0 - frames if n0 >= frames else 0 : n0]
    lat = robot.latencies_ms([(t, _frame_key(raw)) for t, raw in window]) or [float("nan")]
    return ReaderRun(
        cpu=(cpu1 - cpu0) / wall,
        us_per_frame=(cpu1 - cpu0) / frames * 1e6,
        fps=frames / wall,
        corrupt=0,
        lat50_ms=lat[len(lat) // 2],
        lat95_ms=lat[int(0.95 * (len(lat) - 1))],
        reads_per_frame=(c1["reads"] - c0["reads"]) / frames,
        waits_per_frame=(c1["waits"] - c0["waits"]) / frames,
    )


#: The checkout this script is in (its ``hwbridge`` is the "new" path).
_REPO = str(Path(__file__).resolve().parent.parent)


def _extract_tree(rev: str, into: str) -> str | None:
    """``hwbridge`` of git revision ``rev`` extracted under ``into``; None (and a note)
    when git or the revision is not available."""
    repo = _REPO
    try:
        archive = subprocess.run(
            ["git", "-C", str(repo), "archive", rev, "hwbridge"],
            capture_output=True,
            check=True,
        ).stdout
        subprocess.run(["tar", "-x", "-C", into], input=archive, check=True)
    except (OSError, subprocess.CalledProcessError) as err:
        print(f"   (no path for {rev[:12]}: cannot extract it: {err})")
        return None
    return into


def _measure_in_tree(
    tree: str,
    ids: tuple[int, ...],
    chunk: int,
    seconds: float,
    probe: bool = True,
    floor: str = "",
) -> ReaderRun:
    """:func:`_measure_reader` of the ``CreateOI`` of the ``hwbridge`` under ``tree``
    (``floor``: :func:`_measure_floor` of that kind instead), run by this script in a
    child process (``--measure-one``)."""
    env = {**os.environ, "PYTHONPATH": os.pathsep.join((tree, str(Path(__file__).parent)))}
    job = json.dumps(
        {"ids": list(ids), "chunk": chunk, "seconds": seconds, "probe": probe, "floor": floor}
    )
    out = subprocess.run(
        [sys.executable, __file__, "--measure-one", job],
        env=env,
        capture_output=True,
        text=True,
        check=True,
    ).stdout
    result = json.loads(out.strip().splitlines()[-1])
    if not str(result.pop("hwbridge")).startswith(tree):
        raise RuntimeError(f"the child process did not import hwbridge from {tree}")
    return ReaderRun(**result)


def _measure_one(job: str) -> None:
    """Child process of :func:`_measure_in_tree`: one run, printed as JSON."""
    import hwbridge
    from hwbridge.create_oi.driver import CreateOI

    spec = json.loads(job)
    ids = tuple(spec["ids"])
    if spec.get("floor"):
        run = _measure_floor(ids, spec["chunk"], spec["seconds"], spec["floor"], spec["probe"])
    else:
        run = _measure_reader(CreateOI, ids, spec["chunk"], spec["seconds"], spec["probe"])
    print(json.dumps({**dataclasses.asdict(run), "hwbridge": hwbridge.__file__}))


def bench_reader(
    seconds: float,
    repeats: int,
    before: tuple[tuple[str, str], ...],
    default_only: bool,
    only: set[str] | None,
) -> None:
    with tempfile.TemporaryDirectory() as tmp:
        trees: dict[str, str] = {}
        for name, rev in before:
            if only is not None and name not in only:
                continue
            into = os.path.join(tmp, str(len(trees)))
            os.mkdir(into)
            tree = _extract_tree(rev, into)
            if tree is not None:
                trees[name] = tree
        _bench_reader(seconds, repeats, trees, default_only, only)


def _bench_reader(
    seconds: float,
    repeats: int,
    trees: dict[str, str],
    default_only: bool,
    only: set[str] | None,
) -> None:
    from oi_reader_legacy import (
        LegacyReaderCreateOI,
        PyserialReadsCreateOI,
        TwoFrameCreateOI,
        WireWaitCreateOI,
    )

    from hwbridge.create_oi.driver import DEFAULT_STREAM_PACKETS, CreateOI

    floors = dict(FLOOR_PATHS)
    paths: tuple[tuple[str, type | None], ...] = tuple(
        (name, cls)
        for name, cls in (
            ("old", LegacyReaderCreateOI),
            ("pyserial reads", PyserialReadsCreateOI),
            ("wire-time wait", WireWaitCreateOI),
            *((name, None) for name in trees),
            ("new", CreateOI),
            ("two frames per wake-up", TwoFrameCreateOI),
            *((name, None) for name in floors),
        )
        if only is None or name in only or name in ("new", "floor")
    )
    print(
        f"== driver reader thread CPU, real pty, paced at 115200 baud, {seconds:g} s per run, "
        f"{repeats} runs per path, the paths in turn (rotating order; median run shown)"
    )
    print(
        "   paths: old = per-packet decode, eager SI, pyserial reads of the rest of the frame;"
        " pyserial reads = today's decode and conversion with the old reads; wire-time wait ="
        " today's with a sleep for the missing bytes' wire time, then os.read; new = as"
        " shipped (today's, VMIN = bytes the frame needs, poll, os.read); before per-frame"
        " cut, previous = the shipped reader at those revisions (--before-rev); the shipped"
        " ones each in a child process; floor = a bare thread doing only the shipped"
        " reader's poll and reads (no Python work), floor blocking read = blocking"
        " os.read, VMIN = bytes the frame needs, no poll (VMIN over 64 returns a 64-B"
        " piece: two reads per 79-B frame), each in a child process; two frames per"
        " wake-up = today's with VMIN of two frames (not shipped: every other frame 15 ms"
        " late); CPU of runs without"
        " the latency probe"
    )
    cases = (
        ("default list", tuple(DEFAULT_STREAM_PACKETS[MODEL]), 8),
        ("all 52 singles", ALL_SINGLE_IDS, 8),
        ("all 52 singles", ALL_SINGLE_IDS, 1000),
    )
    for label, ids, chunk in cases[:1] if default_only else cases:
        length = oi.stream_frame_length(MODEL, ids)
        runs: dict[str, list[ReaderRun]] = {name: [] for name, _ in paths}
        probed: dict[str, ReaderRun] = {}
        # the CPU runs without the latency probe, then one run per path with it
        for k in range(repeats + 1):
            probe = k == repeats
            order = paths[k % len(paths) :] + paths[: k % len(paths)]
            for name, cls in order:
                if name in floors:
                    run = _measure_in_tree(_REPO, ids, chunk, seconds, probe, floors[name])
                elif cls is None:
                    run = _measure_in_tree(trees[name], ids, chunk, seconds, probe)
                elif name == "new":
                    # in a child process too, as the earlier revisions are: a fresh
                    # interpreter each, not this one after the other paths' runs
                    run = _measure_in_tree(_REPO, ids, chunk, seconds, probe)
                else:
                    run = _measure_reader(cls, ids, chunk, seconds, probe)
                if probe:
                    probed[name] = run
                else:
                    runs[name].append(run)
        writes = "whole-frame" if chunk >= length else f"{chunk}-B"
        print(f"   {label} ({len(ids)} packets, {length} B/frame, {writes} writes):")
        med: dict[str, ReaderRun] = {}
        for name, _ in paths:
            r = sorted(runs[name], key=lambda x: x.cpu)
            m = med[name] = r[len(r) // 2]
            spread = ", ".join(f"{x.cpu:.2%}" for x in runs[name])
            wake = (
                ""
                if math.isnan(m.reads_per_frame)
                else f"; {m.reads_per_frame + m.waits_per_frame:.1f} wake-ups/frame "
                f"({m.reads_per_frame:.1f} reads, {m.waits_per_frame:.1f} waits)"
            )
            lat = probed[name]
            print(
                f"      {name:20s}: CPU {m.cpu:.2%} of a core ({m.us_per_frame:.0f} us/frame, "
                f"{m.fps:.1f} frames/s, corrupt {m.corrupt}){wake}; runs: {spread}; "
                f"probed run: last byte -> published {lat.lat50_ms:.2f} ms median, "
                f"{lat.lat95_ms:.2f} ms p95, CPU {lat.cpu:.2%}"
            )
            for x in (*runs[name], lat):
                if x.error:
                    print(f"      {'':20s}  (a run ended with the driver faulted: {x.error})")
        if "old" in med:
            base = med["old"].cpu
            print(
                "      CPU / old: "
                + ", ".join(f"{name} {med[name].cpu / base:.2f}" for name, _ in paths[1:])
            )
        floor = med["floor"]
        print(
            "      above the floor (the bare poll + reads): "
            + ", ".join(
                f"{name} +{med[name].us_per_frame - floor.us_per_frame:.0f} us/frame "
                f"(+{med[name].cpu - floor.cpu:.2%})"
                for name, _ in paths
                if name not in floors
            )
        )
        for name in trees:
            before = med[name]
            print(
                f"      new / {name}: CPU {med['new'].cpu / before.cpu:.2f}, "
                f"us/frame {med['new'].us_per_frame / before.us_per_frame:.2f}"
            )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=50_000)
    parser.add_argument("--seconds", type=float, default=5.0)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument(
        "--before-rev",
        action="append",
        help="NAME=REV: a git revision whose reader is measured as path NAME (repeatable;"
        " default: " + ", ".join(f"{n}={r[:12]}" for n, r in BEFORE_REVS) + "; '' for none)",
    )
    parser.add_argument(
        "--paths",
        help="comma-separated reader paths to run (default: all; 'new' and 'floor' always)",
    )
    parser.add_argument("--no-decoder", action="store_true", help="skip the decoder part")
    parser.add_argument(
        "--default-only", action="store_true", help="reader: the default packet list only"
    )
    parser.add_argument("--measure-one", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.measure_one:
        _measure_one(args.measure_one)
        return
    if not args.no_decoder:
        bench_decoder(args.frames)
    if args.before_rev is None:
        before: tuple[tuple[str, str], ...] = BEFORE_REVS
    else:
        before = tuple(
            (name, rev) for name, _, rev in (r.rpartition("=") for r in args.before_rev if r)
        )
        before = tuple((name or rev[:12], rev) for name, rev in before)
    only = None if not args.paths else {p.strip() for p in args.paths.split(",")}
    bench_reader(args.seconds, args.repeats, before, args.default_only, only)


if __name__ == "__main__":
    main()
