"""Mutation testing of one module: run mutmut on it, print the score and the survivors.

Usage::

    python scripts/mutate.py MODULE [--jobs N] [--no-run]

MODULE is a module of the package, dotted: ``wire``, ``processing.qa``, or a
sub-package (``engine``), whose modules are scored together. The
configuration (which files are mutated, which tests run) is ``[tool.mutmut]``
in pyproject.toml; mutmut works in ``mutants/`` (git-ignored) and keeps its
results there, so a second run only retests what changed. ``--no-run``
prints the last results without running anything.

The score is killed / (all - equivalent): the equivalent mutants of each
module, which no test can kill because they do not change what the code does,
are listed by name in specs/mutation.md, each with the reason. A listed name
that mutmut no longer produces is reported (the code moved; update the list).

The run is niced and uses ``--jobs`` workers (default 2): it is CPU-heavy.
Hypothesis runs its ``mutation`` profile (tests/conftest.py): derandomized,
so a mutant's verdict does not depend on luck.
"""

from __future__ import annotations

import argparse
import os
import re
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
LEDGER = ROOT / "specs" / "mutation.md"
PACKAGE = "jaiabot_sensors"

#: A mutmut mutant name: ``jaiabot_sensors.wire.xǁFrameDecoderǁfeed__mutmut_12``.
_NAME = re.compile(r"^\s*(?P<name>[\w.ǁ]+__mutmut_\d+): (?P<status>[\w ]+?)\s*$")
#: mutmut statuses of a mutant the tests catch.
_CAUGHT = frozenset(("killed", "timeout"))
#: An equivalent mutant in the ledger: a list item that starts with its name in backquotes.
_EQUIVALENT = re.compile(r"^- `(?P<name>[\w.ǁ]+__mutmut_\d+)`")


def mutmut(*args: str, check: bool = True) -> str:
    exe = Path(sys.executable).with_name("mutmut")
    env = {**os.environ, "HYPOTHESIS_PROFILE": "mutation"}
    result = subprocess.run(
        ["nice", "-n", "10", str(exe), *args],
        cwd=ROOT,
        env=env,
        capture_output=True,
        text=True,
        check=False,
    )
    if check and result.returncode != 0:
        sys.stderr.write(result.stdout[-4000:] + result.stderr[-4000:])
        raise SystemExit(f"mutmut {' '.join(args)} failed ({result.returncode})")
    return result.stdout


def equivalent_mutants() -> set[str]:
    if not LEDGER.exists():
        return set()
    found = set()
    for line in LEDGER.read_text(encoding="utf-8").splitlines():
        m = _EQUIVALENT.match(line)
        if m:
            found.add(m["name"])
    return found


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("module", help="dotted module of the package: wire, processing.qa")
    ap.add_argument("--jobs", type=int, default=2, help="mutmut workers (default 2)")
    ap.add_argument("--no-run", action="store_true", help="only print the last results")
    args = ap.parse_args()
    module = args.module.removeprefix(f"{PACKAGE}.")
    prefix = f"{PACKAGE}.{module}."
    path = ROOT / "src" / PACKAGE / module.replace(".", "/")
    # A package (the engine) counts the mutants of all its modules.
    package = (path / "__init__.py").exists()
    if not package and not path.with_suffix(".py").exists():
        raise SystemExit(f"no module {PACKAGE}.{module}")
    if not args.no_run:
        # The exit status says nothing about survivors; the results below do.
        pattern = f"{prefix}*" if package else f"{prefix}x*"
        mutmut("run", pattern, "--max-children", str(args.jobs), check=False)

    status: dict[str, str] = {}
    for line in mutmut("results", "--all", "true").splitlines():
        m = _NAME.match(line)
        # The function part of a name has no dots: a sub-module's mutants do
        # not count, unless MODULE is their package.
        if m and m["name"].startswith(prefix) and (package or "." not in m["name"][len(prefix) :]):
            status[m["name"]] = m["status"]
    if not status:
        raise SystemExit(f"mutmut has no results for {PACKAGE}.{module}")
    listed = {n for n in equivalent_mutants() if n.startswith(prefix)}
    # A listed name a test kills is no longer that mutant (the code above it
    # moved and renumbered it) or never was equivalent: it does not count.
    equivalent = {n for n in listed & status.keys() if status[n] not in _CAUGHT}
    # A mutant that makes a test hang (mutmut's "timeout") is caught too: the
    # suite does not pass with it.
    killed = sorted(n for n, s in status.items() if s in _CAUGHT)
    timeouts = sum(s == "timeout" for s in status.values())
    survived = sorted(n for n, s in status.items() if s not in _CAUGHT and n not in equivalent)
    counted = len(status) - len(equivalent)
    print(f"{PACKAGE}.{module}: {len(status)} mutants, {len(killed)} killed ({timeouts} by a hang)")
    print(f"  equivalent (specs/mutation.md): {len(equivalent)}")
    print(f"  score: {len(killed)} / {counted} = {100 * len(killed) / counted:.1f} % killed")
    print(f"  raw:   {len(killed)} / {len(status)} = {100 * len(killed) / len(status):.1f} %")
    for name in sorted(listed - status.keys()):
        print(f"  listed as equivalent but not produced any more: {name}")
    for name in sorted(n for n in listed & status.keys() if status[n] in _CAUGHT):
        print(f"  listed as equivalent but killed (renumbered? update the list): {name}")
    if survived:
        print(f"\n{len(survived)} not killed:")
        for name in survived:
            print(f"\n--- {name}: {status[name]}")
            print(mutmut("show", name, check=False).rstrip())
    return 0


if __name__ == "__main__":
    sys.exit(main())
