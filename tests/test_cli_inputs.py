"""Bad input to the command line: a usage or config error naming the option, never a traceback.

Issue 15.4 and its low items. The checks run the CLI in this process (click's
CliRunner): no board is needed to refuse an option, and the property test
below replaces the run, the dry run and the board commands' link with stubs,
so that an accepted combination returns at once instead of waiting for a board.
"""

from __future__ import annotations

import contextlib
import logging
import math
import os
import signal
import string
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import click
import pytest
from click.testing import CliRunner
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from jaiabot_sensors import cli as cli_module
from jaiabot_sensors.capture import CaptureWriter
from jaiabot_sensors.cli import main
from jaiabot_sensors.config import ConfigError, parse_config
from jaiabot_sensors.sim import PtyBoard, SimConfig, SimulatedBoard


@pytest.fixture
def runner() -> Iterator[CliRunner]:
    """CliRunner, with the logging setup the CLI installs undone after."""
    logger = logging.getLogger("jaiabot_sensors")
    saved = (logger.handlers[:], logger.level, logger.propagate)
    yield CliRunner()
    logger.handlers[:], logger.level, logger.propagate = saved


def invoke(runner: CliRunner, *args: str) -> tuple[int, str]:
    result = runner.invoke(main, list(args))
    assert result.exception is None or isinstance(result.exception, SystemExit), (
        f"{type(result.exception).__name__}: {result.exception}\n{result.output}"
    )
    assert "Traceback" not in result.output
    return result.exit_code, result.output


@pytest.mark.parametrize(
    ("args", "option"),
    [
        (["--baud", "1000000000000", "--dry-run"], "--baud"),  # OverflowError in the reader
        (["simulate", "--unplug-at", "1", "--unplug-for", "-3"], "--unplug-for"),
        (["simulate", "--unplug-at", "1", "--unplug-for", "nan"], "--unplug-for"),
        (["simulate", "--unplug-at", "1", "--unplug-for", "inf"], "--unplug-for"),
        (["simulate", "--reset-at", "nan"], "--reset-at"),
        (["simulate", "--flatline-at", "-1"], "--flatline-at"),
        (["simulate", "--duration", "nan"], "--duration"),  # exited 0 at once
        (["simulate", "--link", "/nonexistent-dir/bio-payload"], "--link"),
        (["simulate", "--link", "/etc/passwd"], "--link"),
        (["--dry-run", "simulate"], "--dry-run"),  # silently ignored
        (["--port", "/dev/x", "simulate"], "--port"),
        (["--duration", "5", "simulate"], "--duration"),
        (["--profile", "p2", "simulate"], "--profile"),
        (["--dry-run", "replay", "x.jsc"], "--dry-run"),
        # Publishing names the bot in its topics: no bot id, no publishing.
        (["--port", "/dev/x", "--publish", "mqtt://127.0.0.1"], "--bot-id"),
        (["--port", "/dev/x", "--bot-id", "1", "--publish", "tcp://hub:1883"], "--publish"),
        (["--port", "/dev/x", "--bot-id", "1", "--publish", "mqtt://hub:99999"], "--publish"),
        (["--port", "/dev/x", "--bot-id", "-1"], "--bot-id"),
        (["--dry-run", "--bot-id", "1", "--publish", "mqtt://hub"], "--publish"),
        (["--bot-id", "3", "replay", "x.jsc"], "--bot-id"),  # the run's options only
        (["--publish", "mqtt://hub", "simulate"], "--publish"),
        (["--outbox", "/tmp/o", "export", "x.jsonl"], "--outbox"),
        (["--port", "/dev/x", "--outbox", " "], "--outbox"),
    ],
)
def test_a_bad_option_is_a_usage_error_naming_it(
    runner: CliRunner, args: list[str], option: str
) -> None:
    before = Path("/etc/passwd").stat()
    code, output = invoke(runner, *args)
    assert code == 2, output
    assert option in output
    after = Path("/etc/passwd").stat()
    assert (after.st_ino, after.st_mtime_ns) == (before.st_ino, before.st_mtime_ns)


def test_simulate_never_replaces_a_symlink_to_something_else(
    runner: CliRunner, tmp_path: Path
) -> None:
    target = tmp_path / "notes.txt"
    target.write_text("mine")
    link = tmp_path / "bio-payload"
    link.symlink_to(target)
    code, output = invoke(runner, "simulate", "--link", str(link), "--duration", "0")
    assert code == 2, output
    assert "--link" in output
    assert os.readlink(link) == str(target)
    # A symlink an earlier run left (to a pty that is gone) is replaced, then removed.
    link.unlink()
    link.symlink_to("/dev/pts/999999")
    code, output = invoke(runner, "simulate", "--link", str(link), "--duration", "0")
    assert code == 0, output
    assert not link.is_symlink()


def test_failed_names_the_sensors_not_protobufs_enum_text(runner: CliRunner) -> None:
    code, output = invoke(runner, "simulate", "--failed", "FOO")
    assert code == 2
    assert "Enum Sensor" not in output
    assert "BLUE_ROBOTICS__BAR30" in output
    assert "TSYS01__SENSOR" in output


def test_a_deeply_nested_config_is_a_config_error(runner: CliRunner, tmp_path: Path) -> None:
    cfg = tmp_path / "deep.toml"
    cfg.write_text("x = " + "[" * 5000 + "]" * 5000)  # RecursionError out of tomllib
    code, output = invoke(runner, "--config", str(cfg), "--dry-run")
    assert code == 2
    assert "--config" in output
    assert "nested too deeply" in output


@pytest.fixture(scope="module")
def dive_jsonl(tmp_path_factory: pytest.TempPathFactory) -> Path:
    from science_dive import dive_readings, write_jsonl

    d = tmp_path_factory.mktemp("inputs")
    return write_jsonl(dive_readings(spike_rate=0.0, flatline=False), d / "dive.jsonl")


NOT_UTF8 = os.fsdecode(b"dive\xff")  # the surrogate str Python gives such a name


def test_a_file_name_that_is_not_utf8_exports_and_plots(
    runner: CliRunner, dive_jsonl: Path, tmp_path: Path
) -> None:
    pytest.importorskip("netCDF4")
    source = tmp_path / f"{NOT_UTF8}.jsonl"
    source.write_bytes(dive_jsonl.read_bytes())
    # Was a UnicodeEncodeError from netCDF4 (the source attribute) and from
    # matplotlib (the title).
    code, output = invoke(runner, "export", str(source), "-o", str(tmp_path / "out.nc"))
    assert code == 0, output
    code, output = invoke(runner, "export", str(source), "-o", str(tmp_path / f"{NOT_UTF8}.csv"))
    assert code == 0, output
    pytest.importorskip("matplotlib")
    code, output = invoke(runner, "plot", str(source), "-o", str(tmp_path / "out.png"))
    assert code == 0, output


def test_a_netcdf_name_that_is_not_utf8_is_a_usage_error(
    runner: CliRunner, dive_jsonl: Path, tmp_path: Path
) -> None:
    out = tmp_path / f"{NOT_UTF8}.nc"
    code, output = invoke(runner, "export", str(dive_jsonl), "-o", str(out))
    assert code == 2, output
    assert "-o/--output" in output
    assert "UTF-8" in output
    assert not out.exists()


@pytest.mark.pty
def test_a_dry_run_timeout_too_short_is_said(runner: CliRunner) -> None:
    code, output = invoke(runner, "--dry-run", "--timeout", "0.001")
    assert code == 1
    assert "--timeout 0.001 s is too short" in output


@pytest.mark.pty
def test_a_human_run_ends_with_a_summary(runner: CliRunner) -> None:
    config = SimConfig(profile="p3", constant_values=True)
    with PtyBoard(SimulatedBoard(config, now=time.monotonic())) as board:
        code, output = invoke(runner, "--port", board.path, "--duration", "4")
    assert code == 0, output[-2000:]
    last = output.strip().splitlines()[-1]
    assert last.startswith("summary: ")
    for word in ("readings", "samples lost", "board reset", "reconnect"):
        assert word in last


@pytest.mark.pty
def test_simulate_removes_its_symlink_on_sighup(tmp_path: Path) -> None:
    from test_cli import finish, popen_cli

    link = tmp_path / "bio-payload"
    sim = popen_cli("simulate", "--link", str(link), "--duration", "600")
    try:
        assert sim.stdout is not None
        assert sim.stdout.readline().strip() == str(link)
        assert link.is_symlink()
    finally:
        sim.send_signal(signal.SIGHUP)  # the terminal closed
        _, err = finish(sim, 30)
    assert sim.returncode == 0, err
    assert not link.is_symlink()  # was left behind, pointing at a pty that is gone


# --------------------------------------------------------------------------- properties

_SAFE_NAME = st.text(string.ascii_letters + string.digits + "_-", min_size=1, max_size=12)

_NUMBERS = st.one_of(
    st.integers(-(10**15), 10**15).map(str),
    st.floats(allow_nan=True, allow_infinity=True).map(repr),
    st.sampled_from(["nan", "inf", "-inf", "1e309", "-0", "0", "1e-300", "0x10", ""]),
)
_TEXT = st.one_of(
    _NUMBERS,
    st.text(max_size=20),
    st.sampled_from(["BLUE_ROBOTICS__BAR30", "TSYS01__SENSOR/1", "X/3", "low=4", "=", NOT_UTF8]),
)


def _value(option: str) -> st.SearchStrategy[str]:
    """A value for ``option``: file options get names inside the test's directory."""
    if option in ("--output", "--record", "-o"):
        return st.tuples(_SAFE_NAME, st.sampled_from([".csv", ".jsonl", ".nc", ".png", ""])).map(
            "".join
        )
    if option in ("--link", "--outbox"):
        return _SAFE_NAME
    if option == "--publish":
        return st.one_of(_TEXT, st.sampled_from(["mqtt://127.0.0.1", "mqtt://h:1884", "tcp://h"]))
    if option == "--config":
        return st.sampled_from(["good.toml", "deep.toml", "bad.toml", "missing.toml"])
    return _TEXT


_MAIN = [
    "--port", "--baud", "--duration", "--profile", "--timeout", "--config", "--output",
    "--record", "--record-max-mb", "--batch-window", "--bot-id", "--publish", "--outbox",
]  # fmt: skip
_FLAGS = ["--dry-run", "--json"]
_SIMULATE = [
    "--profile", "--link", "--seed", "--corrupt", "--drop", "--duplicate", "--delay",
    "--garbage", "--reset-at", "--unplug-at", "--unplug-for", "--failed", "--absent",
    "--duration", "--scenario", "--spikes", "--flatline", "--flatline-at", "--flatline-for",
]  # fmt: skip
_COMMANDS: dict[str, tuple[list[str], list[str]]] = {
    # command -> (options taking a value, positional arguments' kinds)
    "simulate": (_SIMULATE, []),
    "calibrate": (["--value", "--timeout", "--port", "--record", "--record-max-mb"], ["proc"]),
    "compensate": (["--timeout", "--port"], ["comp", "number"]),
    "replay": (["--config"], ["file"]),
    "export": (["-o"], ["file"]),
    "plot": (["-o"], ["file"]),
}


@st.composite
def command_lines(draw: st.DrawFn) -> list[str]:
    argv: list[str] = []
    for option in draw(st.lists(st.sampled_from(_MAIN), max_size=3)):
        argv += [option, draw(_value(option))]
    argv += draw(st.lists(st.sampled_from(_FLAGS), max_size=2, unique=True))
    command = draw(st.sampled_from([None, *_COMMANDS]))
    if command is None:
        return argv
    options, positional = _COMMANDS[command]
    argv.append(command)
    for kind in positional:
        if kind == "proc":
            argv.append(draw(st.sampled_from(["ec", "do", "ph", "xx"])))
        elif kind == "comp":
            argv.append(draw(st.sampled_from(["ec_temperature", "do_salinity", "nope"])))
        elif kind == "number":
            argv.append(draw(_NUMBERS))
        else:
            argv.append(draw(st.sampled_from(["readings.jsonl", "missing.jsc", NOT_UTF8])))
    for option in draw(st.lists(st.sampled_from(options), max_size=4)):
        argv += [option, draw(_value(option))]
    if command == "simulate":
        argv += ["--duration", "0"]  # the last one wins: serve the board, then end at once
    return argv


class _NoBoard(Exception):
    pass


@pytest.fixture(scope="module")
def stubbed(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Path]:
    """The directory the property runs in, with the run, the dry run and the
    board commands' link stubbed: what the options decide is all that runs."""
    d = tmp_path_factory.mktemp("fuzz")
    (d / "good.toml").write_text("[processing]\nlatitude = 41.5\n")
    (d / "deep.toml").write_text("x = " + "[" * 3000 + "]" * 3000)
    (d / "bad.toml").write_text("[qc.salinity.qartod.rate_of_change_test]\nthreshold = -1\n")
    (d / "readings.jsonl").write_text('{"event": "health"}\n')

    def no_link(ctx: Any, settings: Any = None) -> Any:
        raise click.UsageError("no board in this test")

    def passes(*args: Any, **kwargs: Any) -> int:
        for arg in args:
            if isinstance(arg, CaptureWriter):
                arg.close()  # the link would have
        return cli_module.EXIT_PASS

    patch = pytest.MonkeyPatch()
    patch.setattr(cli_module, "_run", passes)
    patch.setattr(cli_module, "_dry_run", passes)
    patch.setattr(cli_module, "_link_for_command", no_link)
    logger = logging.getLogger("jaiabot_sensors")
    saved = (logger.handlers[:], logger.level, logger.propagate)
    old = Path.cwd()
    os.chdir(d)
    try:
        yield d
    finally:
        os.chdir(old)
        patch.undo()
        logger.handlers[:], logger.level, logger.propagate = saved


@settings(
    max_examples=150,
    deadline=None,
    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
)
@given(argv=command_lines())
def test_any_command_line_exits_0_1_or_2_without_a_traceback(
    stubbed: Path, argv: list[str]
) -> None:
    result = CliRunner().invoke(main, argv)
    assert result.exception is None or isinstance(result.exception, SystemExit), (
        argv,
        result.output,
        result.exception,
    )
    assert result.exit_code in (0, 1, 2), (argv, result.output)
    assert "Traceback" not in result.output
    # Nothing the run made stays outside the test's directory.
    for p in stubbed.iterdir():
        if p.is_symlink():
            p.unlink()


_TOML_ATOMS = st.sampled_from(
    [
        "[", "]", "{", "}", "=", ",", ".", '"', "'", "\n", " ", "nan", "inf", "-", "1", "0.5",
        "1e999", "true", "x", "qc", "salinity", "qartod", "spike_test", "processing",
        "latitude", "sensors", '"TURNER__C_FLUOR/1"', "analyte_name", "link", "[[", "]]",
        "\\u0000", "#",
    ]
)  # fmt: skip


@settings(max_examples=300, deadline=None)
@given(text=st.one_of(st.lists(_TOML_ATOMS, max_size=40).map("".join), st.text(max_size=200)))
def test_any_text_gives_a_config_or_a_config_error(text: str) -> None:
    with contextlib.suppress(ConfigError):  # anything else fails the test
        parse_config(text)


def _escape(c: str) -> str:
    # \\uXXXX holds four hex digits; a character beyond U+FFFF needs \\UXXXXXXXX
    # (U+D8000 as \\ud8000 read back as the surrogate U+D800, then a "0").
    return f"\\u{ord(c):04x}" if ord(c) <= 0xFFFF else f"\\U{ord(c):08x}"


def _toml(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        if math.isnan(value):
            return "nan"
        return ("inf" if value > 0 else "-inf") if math.isinf(value) else repr(value)
    if isinstance(value, int):
        return str(value)
    if isinstance(value, str):
        escaped = (c if c.isalnum() or c in " _/-." else _escape(c) for c in value)
        return '"' + "".join(escaped) + '"'
    if isinstance(value, list):
        return "[" + ", ".join(_toml(v) for v in value) + "]"
    return "{" + ", ".join(f'"{k}" = {_toml(v)}' for k, v in value.items()) + "}"


_QC_TESTS = {
    "gross_range_test": ["fail_span", "suspect_span"],
    "spike_test": ["suspect_threshold", "fail_threshold"],
    "rate_of_change_test": ["threshold", "fail_threshold"],
    "flat_line_test": ["suspect_threshold", "fail_threshold", "tolerance"],
}
_QC_VALUES = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.integers(-(10**6), 10**6),
    st.lists(st.floats(-1e6, 1e6), min_size=0, max_size=3),
    st.text(st.characters(exclude_categories=["Cs"]), max_size=5),  # TOML has no surrogates
)


@st.composite
def qc_documents(draw: st.DrawFn) -> str:
    lines = []
    for test in draw(st.lists(st.sampled_from(list(_QC_TESTS)), max_size=3, unique=True)):
        variable = draw(st.sampled_from(["salinity", "temperature", "ph", "nope"]))
        lines.append(f"[qc.{variable}.qartod.{test}]")
        for arg in draw(st.lists(st.sampled_from(_QC_TESTS[test]), max_size=3, unique=True)):
            lines.append(f"{arg} = {_toml(draw(_QC_VALUES))}")
    return "\n".join(lines) + "\n"


@settings(max_examples=300, deadline=None)
@given(text=qc_documents())
def test_any_qc_table_gives_a_config_or_a_config_error(text: str) -> None:
    try:
        parse_config(text)
    except ConfigError as exc:
        message = str(exc)
    else:
        return
    assert message.startswith("qc."), message
    assert "expected expected" not in message


def test_the_fleet_table_is_checked_with_the_command_line_over_it(
    runner: CliRunner, tmp_path: Path
) -> None:
    cfg = tmp_path / "fleet.toml"
    cfg.write_text('[fleet]\npublish = "mqtt://127.0.0.1"\n')
    code, output = invoke(runner, "--port", "/dev/x", "--config", str(cfg))
    assert code == 2, output
    assert "--bot-id" in output  # the file's publish needs a bot id too
    cfg.write_text('[fleet]\nbot_id = 2\npublish = "udp://127.0.0.1"\n')
    code, output = invoke(runner, "--port", "/dev/x", "--config", str(cfg))
    assert code == 2, output
    assert "fleet.publish" in output
