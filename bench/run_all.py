"""Run every benchmark in bench/, one after the other, each in its own process.

    python bench/run_all.py [--quick] [--only NAME ...]

``--quick`` shortens the long ones (for a smoke run; the README's figures
come from the defaults). Each benchmark prints its own figures and machine.
Exits non-zero if any benchmark did.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent

#: (script, its arguments for --quick). Scripts that are missing are skipped
#: (the pipeline and recovery benchmarks come with their own issues).
BENCHMARKS: tuple[tuple[str, tuple[str, ...]], ...] = (
    ("wire.py", ("--frames", "5000", "--repeat", "3")),
    ("pipeline.py", ("--repeat", "2")),
    ("link_cpu.py", ("--window", "3")),
    ("cpu_table.py", ("--window", "5", "--rounds", "1")),
    ("latency.py", ("--frames", "800")),
    ("flood.py", ("--megabytes", "2", "--noise-megabytes", "0.2")),
    ("recovery.py", ()),
)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true")
    parser.add_argument("--only", action="append", metavar="NAME")
    args = parser.parse_args(argv)
    failed = []
    for script, quick in BENCHMARKS:
        if args.only and not any(o in script for o in args.only):
            continue
        path = HERE / script
        if not path.exists():
            print(f"== {script}: not here, skipped\n")
            continue
        cmd = [sys.executable, str(path), *(quick if args.quick else ())]
        print(f"== python bench/{script} {' '.join(cmd[2:])}".rstrip(), flush=True)
        began = time.monotonic()
        code = subprocess.call(cmd)
        print(f"== {script}: exit {code} after {time.monotonic() - began:.0f} s\n", flush=True)
        if code:
            failed.append(script)
    if failed:
        print(f"failed: {', '.join(failed)}")
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
