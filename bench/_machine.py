"""What every benchmark of link_cpu, latency and flood prints about the machine, and helpers.

Not a benchmark itself; imported by its siblings (``python bench/x.py`` puts
``bench/`` on the path).
"""

from __future__ import annotations

import os
import platform
import resource
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
_CLK_TCK = os.sysconf("SC_CLK_TCK") if hasattr(os, "sysconf") else 100
_PAGE = os.sysconf("SC_PAGE_SIZE") if hasattr(os, "sysconf") else 4096


def cpu_model() -> str:
    """The CPU model from /proc/cpuinfo (``model name`` on x86, ``Model`` on a Pi)."""
    try:
        with open("/proc/cpuinfo", encoding="utf-8") as f:
            for line in f:
                if line.startswith(("model name", "Model")):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown CPU"


def machine() -> str:
    """One line: platform, CPU, cores, Python, cobs C extension or not, protobuf backend."""
    from cobs import cobs
    from google.protobuf import __version__ as protobuf_version
    from google.protobuf.internal import api_implementation

    usable = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    return (
        f"machine: {platform.platform()}; {cpu_model()}; {os.cpu_count()} cores "
        f"({usable} usable); {platform.python_implementation()} {platform.python_version()}; "
        f"cobs C extension: {'yes' if cobs._using_extension else 'NO (pure Python)'}; "
        f"protobuf {protobuf_version} backend {api_implementation.Type()}"
    )


def proc_cpu(pid: int) -> float:
    """User + system CPU seconds of process ``pid`` (all its threads), from /proc."""
    with open(f"/proc/{pid}/stat", encoding="ascii") as f:
        fields = f.read().rsplit(")", 1)[1].split()
    # Fields after the command: state is [0]; utime and stime are fields 14 and 15.
    return (int(fields[11]) + int(fields[12])) / _CLK_TCK


def rss_now() -> int:
    """Resident set size of this process now, bytes."""
    with open("/proc/self/statm", encoding="ascii") as f:
        return int(f.read().split()[1]) * _PAGE


def rss_peak() -> int:
    """Peak resident set size of this process so far, bytes (ru_maxrss is KiB on Linux)."""
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024


def mib(n: float) -> str:
    return f"{n / 2**20:.1f} MiB"


class Board:
    """A simulated board in its own process (``bench/_board.py``), so its CPU is its own."""

    def __init__(self, *args: str) -> None:
        self.proc = subprocess.Popen(
            [sys.executable, str(ROOT / "bench" / "_board.py"), *args],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            text=True,
        )
        assert self.proc.stdout is not None
        self.path = self.proc.stdout.readline().strip()
        if not self.path:
            raise RuntimeError(f"the board process did not start (exit {self.proc.poll()})")

    def cpu(self) -> float:
        return proc_cpu(self.proc.pid)

    def close(self) -> None:
        if self.proc.stdin is not None:
            self.proc.stdin.close()  # its signal to stop
        try:
            self.proc.wait(10)
        except subprocess.TimeoutExpired:  # pragma: no cover
            self.proc.kill()
            self.proc.wait()

    def __enter__(self) -> Board:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def wait(predicate: object, timeout: float, what: str) -> None:
    """Poll ``predicate()`` every 50 ms until it holds; SystemExit after ``timeout``."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if predicate():  # type: ignore[operator]
            return
        time.sleep(0.05)
    raise SystemExit(f"timed out after {timeout:.0f} s waiting for {what}")
