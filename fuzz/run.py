"""The fuzz job: ``fuzz/run [--minutes N] [--only NAME ...] [--list] [--no-atheris]``.

Also ``python -m fuzz.run`` and ``python fuzz/run.py``. Runs, for about N
minutes in all (default 5):

1. Hypothesis (:mod:`fuzz.hypothesis_job`) under the long ``fuzz`` profile with
   a persistent database in ``fuzz/.hypothesis/``: the framer, the message
   decoders, the engine against the simulated board with every fault on, and
   capture/replay;
2. atheris (:mod:`fuzz.atheris_job`, x86_64 only: skipped with a message
   elsewhere), coverage-guided, over the framer and, separately, the message
   decoders, seeded from ``specs/vectors/*.json``.

The budget is split: half each when atheris runs (all to Hypothesis when it
does not), then by group (the stateful test, slowest and richest, gets the
biggest share) and evenly within a group. On a failure the job prints a
reproducible example (Hypothesis: the falsifying example and its
``@reproduce_failure`` blob, kept in the database; atheris: the input, saved
under ``fuzz/crashes/``) and exits 1. It exits 2 when a target it must run is
missing (e.g. the stateful test), 0 when everything ran clean.
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
import time
from pathlib import Path

EXIT_CLEAN = 0
EXIT_FAILED = 1
EXIT_SETUP = 2

#: Shares of the whole budget (scaled up to 1 for Hypothesis without atheris).
HYPOTHESIS_SHARES = {"framer": 0.12, "decoder": 0.10, "stateful": 0.22, "replay": 0.06}
ATHERIS_SHARES = {"framer": 0.25, "decoder": 0.25}


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="fuzz/run", description="The fuzz job (Hypothesis, and atheris on x86_64)."
    )
    p.add_argument("--minutes", type=float, default=5.0, help="about how long in all (default 5)")
    p.add_argument(
        "--only",
        action="append",
        metavar="NAME",
        help="run only targets whose name or group contains NAME (repeatable); "
        "groups: framer, decoder, stateful, replay, atheris",
    )
    p.add_argument("--list", action="store_true", help="list the targets and exit")
    p.add_argument("--no-atheris", action="store_true", help="Hypothesis only")
    return p


def _selected(name: str, group: str, only: list[str] | None) -> bool:
    return only is None or any(o in name or o == group for o in only)


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    from fuzz import CRASH_DIR, ROOT, atheris_job, hypothesis_job
    from fuzz.atheris_decoder import KNOWN

    if args.minutes <= 0:
        print("--minutes must be > 0", file=sys.stderr)
        return EXIT_SETUP
    os.chdir(ROOT)
    try:
        targets = hypothesis_job.targets()
    except hypothesis_job.SetupError as exc:
        print(f"fuzz job setup failed: {exc}", file=sys.stderr)
        return EXIT_SETUP
    harnesses = list(atheris_job.HARNESSES)
    no_atheris = atheris_job.unavailable() if not args.no_atheris else "--no-atheris"
    if args.list:
        for t in targets:
            print(f"{t.group:9} {t.name}")
        for h in harnesses:
            print(f"{'atheris':9} atheris:{h.name}")
        return EXIT_CLEAN

    targets = [t for t in targets if _selected(t.name, t.group, args.only)]
    harnesses = [h for h in harnesses if _selected(f"atheris:{h.name}", "atheris", args.only)]
    if no_atheris is not None:
        if harnesses:
            print(f"atheris skipped: {no_atheris}")
        harnesses = []
    if not targets and not harnesses:
        print(f"nothing matches --only {args.only}", file=sys.stderr)
        return EXIT_SETUP

    total = args.minutes * 60.0
    h_groups = {t.group for t in targets}
    a_groups = {h.corpus for h in harnesses if not h.replay_only}
    shares = {f"h:{g}": HYPOTHESIS_SHARES[g] for g in h_groups}
    shares |= {f"a:{g}": ATHERIS_SHARES[g] for g in a_groups}
    scale = total / sum(shares.values())
    budget = {k: v * scale for k, v in shares.items()}

    start = time.monotonic()
    print(_machine(total, no_atheris))
    failures: list[str] = []
    for group in ("framer", "decoder", "stateful", "replay"):
        mine = [t for t in targets if t.group == group]
        for t in mine:
            result = hypothesis_job.run_target(t, budget[f"h:{group}"] / len(mine))
            status = "ok" if result.error is None else "FAILED"
            print(
                f"hypothesis {status:6} {result.seconds:7.1f} s  {result.rounds:3} round(s) "
                f"{result.examples:7} example(s) max  {t.name}",
                flush=True,
            )
            if result.error is not None:
                failures.append(f"hypothesis {t.name}: {result.error}")
    known: set[Path] = set()
    for h in harnesses:
        seconds = 0.0 if h.replay_only else budget[f"a:{h.corpus}"]
        r = atheris_job.run(h, seconds)
        known.update(r.known)
        status = "ok" if r.error is None else "FAILED"
        runs = f"{r.runs:8} run(s)" if r.runs is not None else "       ? runs"
        print(f"atheris    {status:6} {r.seconds:7.1f} s  {runs}  {r.coverage or ''}  {h.name}")
        if r.error is not None:
            failures.append(
                f"atheris {h.name}: {r.error}" + (f", input {r.crash}" if r.crash else "")
            )
            break  # the next harness shares nothing that would help

    for path in sorted(known):
        name = path.name.removeprefix("known-")
        print(f"KNOWN (reported, not fixed; not a failure): {KNOWN.get(name, name)}")
        print(f"      example input: {path.relative_to(ROOT)} ({path.read_bytes().hex(' ')})")
    elapsed = time.monotonic() - start
    if failures:
        print(f"fuzz job FAILED after {elapsed:.0f} s:")
        for f in failures:
            print(f"  {f}")
        print(f"  (crash inputs in {CRASH_DIR.relative_to(ROOT)}/, examples in fuzz/.hypothesis/)")
        return EXIT_FAILED
    print(f"fuzz job clean after {elapsed:.0f} s")
    return EXIT_CLEAN


def _machine(total: float, no_atheris: str | None) -> str:
    import hypothesis

    atheris = "off" if no_atheris is not None else "on"
    return (
        f"fuzz job: {total / 60:.2f} min budget; {platform.platform()}; "
        f"{platform.python_implementation()} {platform.python_version()}; "
        f"hypothesis {hypothesis.__version__}; atheris {atheris}"
    )


if __name__ == "__main__":
    if not __package__:
        sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
    sys.exit(main())
