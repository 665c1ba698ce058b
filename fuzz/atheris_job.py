"""The atheris part of the fuzz job: each harness in its own process, for a set time.

libFuzzer ends its process when it stops, so every harness runs as
``python -m fuzz.<harness>`` with ``-max_total_time``; its corpus lives in
``fuzz/corpus/<name>/`` (seeded from the golden vectors, kept between runs)
and a crashing input is written to ``fuzz/crashes/<name>-crash-<sha1>``.
"""

from __future__ import annotations

import importlib.util
import os
import platform
import re
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

from fuzz import CRASH_DIR, ROOT
from fuzz.seeds import write_corpus

#: Longest input libFuzzer makes: past the decoder's 1024-byte bound, a few frames.
MAX_LEN = 1200
_DONE = re.compile(r"Done (\d+) runs in (\d+) second")
_COV = re.compile(r"cov: (\d+) ft: (\d+) corp: (\d+)")


@dataclass(frozen=True, slots=True)
class Harness:
    """One harness run: ``module`` over ``corpus`` (a name under fuzz/corpus/)."""

    name: str
    module: str
    corpus: str
    env: tuple[tuple[str, str], ...] = ()
    #: Only run the corpus once (``-runs=0``): a re-check, not a search.
    replay_only: bool = False


HARNESSES = (
    Harness("framer", "fuzz.atheris_framer", "framer"),
    # The parser in pure Python, instrumented, guides the search ...
    Harness(
        "decoder",
        "fuzz.atheris_decoder",
        "decoder",
        (("PROTOCOL_BUFFERS_PYTHON_IMPLEMENTATION", "python"),),
    ),
    # ... and everything it found is run again under upb, the robot's backend.
    Harness("decoder-upb", "fuzz.atheris_decoder", "decoder", replay_only=True),
)


@dataclass(frozen=True, slots=True)
class HarnessResult:
    name: str
    seconds: float
    runs: int | None
    coverage: str | None
    crash: Path | None
    error: str | None
    known: tuple[Path, ...] = ()


def unavailable() -> str | None:
    """Why atheris cannot run here, or None."""
    if platform.machine() != "x86_64":
        return f"atheris has wheels for x86_64 only; this is {platform.machine()}"
    if importlib.util.find_spec("atheris") is None:
        return "atheris is not installed (pip install -e '.[fuzz]')"
    return None


def run(harness: Harness, seconds: float, out: object = print) -> HarnessResult:
    """Run one harness for about ``seconds``; its result, the crash file if any."""
    emit = out if callable(out) else print
    corpus, size = write_corpus(harness.corpus)
    CRASH_DIR.mkdir(parents=True, exist_ok=True)
    prefix = f"{CRASH_DIR}/{harness.name}-"
    before = set(CRASH_DIR.iterdir())
    started = time.time()
    cmd = [sys.executable, "-m", harness.module]
    if harness.replay_only:
        cmd += ["-runs=0"]
    else:
        cmd += [f"-max_total_time={max(1, round(seconds))}", f"-max_len={MAX_LEN}"]
    cmd += [f"-artifact_prefix={prefix}", "-timeout=30", "-rss_limit_mb=2048", str(corpus)]
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join(filter(None, [str(ROOT), env.get("PYTHONPATH")]))
    env.pop("PROTOCOL_BUFFERS_PYTHON_IMPLEMENTATION", None)
    env.update(harness.env)
    emit(f"atheris {harness.name}: {' '.join(cmd[2:])}  ({size} inputs in the corpus)")
    began = time.monotonic()
    proc = subprocess.run(
        cmd, env=env, cwd=ROOT, capture_output=True, text=True, timeout=seconds + 300, check=False
    )
    took = time.monotonic() - began
    log = proc.stderr + proc.stdout
    done = _DONE.findall(log)
    cov = _COV.findall(log)
    new = sorted(set(CRASH_DIR.iterdir()) - before)
    crashes = [p for p in new if p.name.startswith(f"{harness.name}-")]
    known = tuple(
        p
        for p in sorted(CRASH_DIR.glob("known-*"))
        if p.stat().st_mtime >= started - 1 and p not in crashes
    )
    if proc.returncode != 0 or crashes:
        tail = "\n".join(log.splitlines()[-60:])
        emit(tail)
        crash = crashes[0] if crashes else None
        if crash is not None:
            emit(f"FAIL atheris {harness.name}: crashing input saved as {crash.relative_to(ROOT)}")
            env_words = "".join(f"{k}={v} " for k, v in harness.env)
            where = crash.relative_to(ROOT)
            emit(f"  reproduce: PYTHONPATH=. {env_words}python -m {harness.module} {where}")
        return HarnessResult(
            harness.name,
            took,
            int(done[-1][0]) if done else None,
            None,
            crash,
            f"exit status {proc.returncode}",
            known,
        )
    coverage = f"cov {cov[-1][0]} ft {cov[-1][1]} corpus {cov[-1][2]}" if cov else None
    return HarnessResult(
        harness.name, took, int(done[-1][0]) if done else None, coverage, None, None, known
    )
