"""The Hypothesis part of the fuzz job: the suite's properties and ours, for longer.

Targets, by group:

- ``framer``: every property of ``tests/test_wire.py``, and
  ``fuzz/properties.py``'s framer property (random bounds);
- ``decoder``: every property of ``tests/test_messages.py``, and the mutation
  and engine properties of ``fuzz/properties.py``;
- ``stateful``: ``EngineAgainstBoard`` of ``tests/test_engine_stateful.py`` with
  ``ALL_FAULTS`` on (every fault kind on the board's line);
- ``replay``: a faulty session with a random schedule, captured, replays exactly.

Each target runs in rounds under the project's ``fuzz`` profile (from
``tests/conftest.py``), with the example database in ``fuzz/.hypothesis/``,
``derandomize`` off and ``print_blob`` on: whatever CI profile is active, the
fuzz job looks for new cases, keeps them, and prints a failing example's blob.
The first round is small; the next ones are sized to the target's time
budget from the time the previous took. A test module is executed afresh
for each round, so that its ``@given`` tests take that round's settings (a
test's settings are fixed when it is decorated).
"""

from __future__ import annotations

import contextlib
import importlib.util
import inspect
import sys
import time
import traceback
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from types import ModuleType

from hypothesis import HealthCheck, is_hypothesis_test, settings
from hypothesis.database import DirectoryBasedExampleDatabase
from hypothesis.stateful import RuleBasedStateMachine, run_state_machine_as_test

from fuzz import DATABASE_DIR, FUZZ_DIR, TESTS_DIR

#: The state machine the fuzz job needs, and its switch for every fault.
STATE_MACHINE = "EngineAgainstBoard"
ALL_FAULTS = "ALL_FAULTS"
_ROUND_PROFILE = "_fuzz_job_round"
_MAX_EXAMPLES_CAP = 20_000


class SetupError(RuntimeError):
    """A target the job must run is missing (fails the job loudly)."""


@dataclass(frozen=True, slots=True)
class Target:
    """One Hypothesis test, run by rounds of ``run_round(settings)``."""

    name: str
    group: str
    run_round: Callable[[settings], None]
    first_round: int = 20


@dataclass(frozen=True, slots=True)
class TargetResult:
    name: str
    group: str
    rounds: int
    examples: int
    seconds: float
    error: str | None = None


def round_settings(max_examples: int) -> settings:
    """The ``fuzz`` profile, with this job's database and a round's example count."""
    return settings(
        settings.get_profile("fuzz"),
        max_examples=max_examples,
        database=DirectoryBasedExampleDatabase(DATABASE_DIR),
        derandomize=False,
        print_blob=True,
        deadline=None,
        suppress_health_check=[
            HealthCheck.too_slow,
            HealthCheck.data_too_large,
            HealthCheck.large_base_example,
        ],
    )


def prepare() -> None:
    """Put ``tests/`` on the path and register the project's profiles (conftest)."""
    if str(TESTS_DIR) not in sys.path:
        sys.path.insert(0, str(TESTS_DIR))
    load_file(TESTS_DIR / "conftest.py", "_fuzz_conftest")
    settings.get_profile("fuzz")  # raises InvalidArgument if conftest no longer has it


def load_file(path: Path, name: str) -> ModuleType:
    """Execute ``path`` as a fresh module ``name`` (replacing an earlier one)."""
    if not path.exists():
        raise SetupError(f"{path} does not exist")
    spec = importlib.util.spec_from_file_location(name, path)
    if spec is None or spec.loader is None:  # pragma: no cover
        raise SetupError(f"cannot load {path}")
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module  # dataclasses look their module up while decorating
    try:
        spec.loader.exec_module(module)
    except BaseException:
        sys.modules.pop(name, None)
        raise
    return module


def _load_under(path: Path, name: str, s: settings) -> ModuleType:
    settings.register_profile(_ROUND_PROFILE, s)
    settings.load_profile(_ROUND_PROFILE)
    return load_file(path, name)


def _given_tests(module: ModuleType) -> list[str]:
    # Tests whose every argument comes from @given (no pytest fixtures).
    return [
        name
        for name, obj in vars(module).items()
        if name.startswith("test")
        and is_hypothesis_test(obj)
        and not inspect.signature(obj).parameters
    ]


def module_targets(path: Path, group: str) -> list[Target]:
    """One target per fixture-free ``@given`` test in ``path``."""
    stem = path.stem
    module = load_file(path, f"_fuzz_{stem}")
    names = _given_tests(module)
    if not names:
        raise SetupError(f"{path} has no property the fuzz job can run")

    def runner(test: str) -> Callable[[settings], None]:
        def run_round(s: settings) -> None:
            getattr(_load_under(path, f"_fuzz_{stem}", s), test)()

        return run_round

    try:
        label = path.relative_to(FUZZ_DIR.parent)
    except ValueError:  # pragma: no cover
        label = path
    return [Target(f"{label}::{n}", group, runner(n)) for n in names]


def stateful_target() -> Target:
    """``EngineAgainstBoard`` with every fault on; a loud error if it is not there."""
    path = TESTS_DIR / "test_engine_stateful.py"
    module = load_file(path, "_fuzz_test_engine_stateful")
    base = getattr(module, STATE_MACHINE, None)
    if not (isinstance(base, type) and issubclass(base, RuleBasedStateMachine)):
        raise SetupError(f"{path} has no RuleBasedStateMachine {STATE_MACHINE}")
    if not hasattr(base, ALL_FAULTS):
        raise SetupError(f"{path}: {STATE_MACHINE} has no {ALL_FAULTS} switch")
    # A named subclass, made once: the database keys the machine by its name.
    machine = type(f"{STATE_MACHINE}AllFaults", (base,), {ALL_FAULTS: True})

    def run_round(s: settings) -> None:
        run_state_machine_as_test(machine, settings=s)

    return Target(
        f"tests/test_engine_stateful.py::{STATE_MACHINE}[{ALL_FAULTS}]", "stateful", run_round, 2
    )


def targets() -> list[Target]:
    """Every target of the job, in run order.

    Raises:
        SetupError: if a module or the state machine the job needs is missing.
    """
    prepare()
    own = {t.name.rsplit("::", 1)[1]: t for t in module_targets(FUZZ_DIR / "properties.py", "")}
    groups = {
        "test_framer_any_stream_any_bounds_any_chunking": "framer",
        "test_decoders_take_any_mutation_of_a_valid_payload": "decoder",
        "test_engine_takes_any_message_with_a_good_crc": "decoder",
        "test_a_capture_replays_to_the_live_events": "replay",
    }
    if set(own) != set(groups):
        raise SetupError(f"fuzz/properties.py has {sorted(own)}; assign each a group here")
    mine = [
        Target(t.name, groups[n], t.run_round, 5 if groups[n] == "replay" else 20)
        for n, t in own.items()
    ]

    def of(group: str) -> list[Target]:
        return [t for t in mine if t.group == group]

    return [
        *module_targets(TESTS_DIR / "test_wire.py", "framer"),
        *of("framer"),
        *module_targets(TESTS_DIR / "test_messages.py", "decoder"),
        *of("decoder"),
        stateful_target(),
        *of("replay"),
    ]


def run_target(target: Target, budget: float, out: Callable[[str], None] = print) -> TargetResult:
    """Run ``target`` in rounds for about ``budget`` seconds (at least one round)."""
    start = time.monotonic()
    n = target.first_round
    rounds = examples = 0
    while True:
        began = time.monotonic()
        try:
            with contextlib.redirect_stderr(sys.stdout):
                target.run_round(round_settings(n))
        except Exception as exc:
            traceback.print_exc(file=sys.stdout)
            out(
                f"FAIL {target.name}: {type(exc).__name__}. The failing example is in "
                f"fuzz/.hypothesis/ and replays first on: fuzz/run --only '{target.name}'"
            )
            return TargetResult(
                target.name,
                target.group,
                rounds + 1,
                examples + n,
                time.monotonic() - start,
                f"{type(exc).__name__}: {exc}",
            )
        rounds += 1
        examples += n
        took = max(time.monotonic() - began, 1e-3)
        remaining = budget - (time.monotonic() - start)
        per_example = took / n
        if remaining < per_example * max(2, target.first_round // 4):
            break
        n = max(2, min(_MAX_EXAMPLES_CAP, int(remaining * 0.9 / per_example)))
    return TargetResult(target.name, target.group, rounds, examples, time.monotonic() - start)
