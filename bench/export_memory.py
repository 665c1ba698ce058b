"""Export and plot memory on a long capture: the maximum RSS of each command.

    .venv/bin/python bench/export_memory.py [--hours 6] [--keep DIR]

Makes a capture of a simulated P3 board diving for ``--hours`` (the board
and the engine in virtual time, recorded as the runtime records, with the
tests' :class:`RecordedSession`: a 6 h capture takes a few minutes of CPU,
not 6 h), then runs ``jaiabot-sensors export`` (NetCDF and CSV) and ``plot``
on it under GNU time (``/usr/bin/time -v``) and prints each one's maximum
resident set size. The capture is kept in ``--keep`` (reused if it is there).
"""

from __future__ import annotations

import argparse
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def make_capture(path: Path, hours: float) -> None:
    # Imported here: with an existing capture the script only runs commands,
    # so another checkout's interpreter (the code before a change) can run it.
    sys.path.insert(0, str(ROOT / "tests"))
    from test_replay import RecordedSession

    from jaiabot_sensors.capture import CaptureWriter
    from jaiabot_sensors.sim import Scenario, SimConfig, SimulatedBoard

    board = SimulatedBoard(SimConfig(profile="p3", scenario=Scenario(kind="dive")), now=81_230.0)
    # One file, as a 6 h --record with a larger --record-max-mb would be.
    with CaptureWriter(path, max_bytes=1 << 30) as rec:
        session = RecordedSession(board, rec)
        session.open()
        left = hours * 3600.0
        while left > 0:  # in minutes, dropping the live events: the bench needs only the file
            session.run(min(60.0, left))
            session.live.clear()
            left -= 60.0
        session.close()


def max_rss_mb(cmd: list[str]) -> tuple[float, float, int]:
    """(max RSS MB, wall s, exit code) of ``cmd`` under /usr/bin/time -v."""
    start = time.monotonic()
    done = subprocess.run(
        ["/usr/bin/time", "-v", *cmd], capture_output=True, text=True, check=False
    )
    wall = time.monotonic() - start
    m = re.search(r"Maximum resident set size \(kbytes\): (\d+)", done.stderr)
    if m is None:
        raise SystemExit(f"no /usr/bin/time report: {done.stderr[-2000:]}")
    return int(m.group(1)) / 1024.0, wall, done.returncode


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--hours", type=float, default=6.0)
    p.add_argument("--keep", type=Path, default=None, help="directory for the capture")
    args = p.parse_args(argv)
    work = args.keep or Path(tempfile.mkdtemp(prefix="export-memory-"))
    work.mkdir(parents=True, exist_ok=True)
    capture = work / f"dive-{args.hours:g}h.jsc"
    if not capture.exists():
        t0 = time.monotonic()
        make_capture(capture, args.hours)
        print(f"made {capture} in {time.monotonic() - t0:.0f} s")
    print(f"capture: {capture} ({capture.stat().st_size / 1e6:.1f} MB, {args.hours:g} h)")
    cli = [sys.executable, "-m", "jaiabot_sensors"]
    for what, extra in (
        ("export .nc", ["export", str(capture), "-o", str(work / "out.nc")]),
        ("export .csv", ["export", str(capture), "-o", str(work / "out.csv")]),
        ("plot .png", ["plot", str(capture), "-o", str(work / "out.png")]),
    ):
        rss, wall, rc = max_rss_mb([*cli, *extra])
        print(f"{what:12s} max RSS {rss:7.1f} MB  wall {wall:6.1f} s  exit {rc}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
