"""fleet/settings.py: the [fleet] table, bound by the one binder, with its checks."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from jaiabot_sensors.binding import SettingsError
from jaiabot_sensors.config import parse_config
from jaiabot_sensors.fleet.settings import FleetSettings, default_outbox, parse_mqtt_url


def test_the_defaults_are_the_contracts() -> None:
    f = parse_config("").fleet
    assert f == FleetSettings()
    assert (f.bot_id, f.publish, f.outbox, f.broker) == (None, None, None, None)
    assert (f.outbox_max_mb, f.outbox_sync) == (512, "normal")
    assert (f.health_every, f.resend_after, f.status_every) == (5.0, 30.0, 5.0)


def test_every_key_is_read() -> None:
    f = parse_config(
        """
        [fleet]
        bot_id = 12
        publish = "mqtt://hub.local:1884"
        outbox = "/var/lib/js"
        outbox_max_mb = 64
        outbox_sync = "full"
        health_every = 2.5
        resend_after = 10
        status_every = 1
        """
    ).fleet
    assert f == FleetSettings(12, "mqtt://hub.local:1884", "/var/lib/js", 64, "full", 2.5, 10, 1)
    assert f.broker == ("hub.local", 1884)
    assert f.outbox_dir == Path("/var/lib/js")


@pytest.mark.parametrize(
    ("url", "broker"),
    [
        ("mqtt://127.0.0.1", ("127.0.0.1", 1883)),
        ("mqtt://127.0.0.1:1", ("127.0.0.1", 1)),
        ("mqtt://[::1]:18830", ("::1", 18830)),
        ("mqtt://hub/", ("hub", 1883)),
    ],
)
def test_a_broker_url_gives_its_host_and_port(url: str, broker: tuple[str, int]) -> None:
    assert parse_mqtt_url(url) == broker


@pytest.mark.parametrize(
    ("table", "key"),
    [
        ("bot_id = -1", "fleet.bot_id"),
        ('bot_id = "3"', "fleet.bot_id"),
        ("bot_id = 1.5", "fleet.bot_id"),
        ('publish = "tcp://hub:1883"', "fleet.publish"),
        ('publish = "mqtts://hub"', "fleet.publish"),
        ('publish = "hub:1883"', "fleet.publish"),
        ('publish = "mqtt://"', "fleet.publish"),
        ('publish = "mqtt://hub:0"', "fleet.publish"),
        ('publish = "mqtt://hub:70000"', "fleet.publish"),
        ('publish = "mqtt://hub:"', "fleet.publish"),
        ('publish = "mqtt://hub/topic"', "fleet.publish"),
        ('publish = "mqtt://u:p@hub"', "fleet.publish"),
        ('outbox = " "', "fleet.outbox"),
        ("outbox_max_mb = 0", "fleet.outbox_max_mb"),
        ('outbox_sync = "off"', "fleet.outbox_sync"),
        ("health_every = 0", "fleet.health_every"),
        ("resend_after = -1", "fleet.resend_after"),
        ("status_every = nan", "fleet.status_every"),
        ("speed = 1", "fleet.speed"),
    ],
)
def test_a_bad_value_names_its_key(table: str, key: str) -> None:
    with pytest.raises(SettingsError) as info:
        parse_config(f"[fleet]\n{table}\n")
    assert info.value.key == key, info.value


def test_the_default_outbox_follows_xdg_state_home(
    monkeypatch: pytest.MonkeyPatch, tmp_path: Path
) -> None:
    monkeypatch.setenv("XDG_STATE_HOME", str(tmp_path))
    assert default_outbox() == tmp_path / "jaiabot-sensors" / "outbox"
    assert FleetSettings().outbox_dir == default_outbox()
    monkeypatch.setenv("XDG_STATE_HOME", "relative")  # not absolute: ignored (XDG's rule)
    assert default_outbox() == Path.home() / ".local" / "state" / "jaiabot-sensors" / "outbox"


@pytest.mark.parametrize(
    ("url", "ok"),
    [
        ("mqtt://hub:65535", ("hub", 65535)),
        ("mqtt://hub:65536", None),
        ("mqtt://hub?q=1", None),
        ("mqtt://hub#f", None),
        ("mqtt://@hub", None),
        ("mqtt://hub:x", None),
        ("", None),
    ],
)
def test_a_broker_url_is_read_or_refused_with_its_form(
    url: str, ok: tuple[str, int] | None
) -> None:
    if ok is not None:
        assert parse_mqtt_url(url) == ok
        return
    with pytest.raises(
        ValueError, match=f"^{re.escape(f'expected mqtt://HOST[:PORT], got {url!r}')}$"
    ):
        parse_mqtt_url(url)


def test_each_refusal_says_what_is_allowed() -> None:
    cases = [
        ({"bot_id": -1}, "bot_id must be an integer >= 0, got -1"),
        ({"bot_id": True}, "bot_id must be an integer >= 0, got True"),
        (
            {"publish": "tcp://h"},
            "publish must be mqtt://HOST[:PORT]: expected mqtt://HOST[:PORT], got 'tcp://h'",
        ),
        ({"outbox": ""}, "outbox must be a directory, got an empty path"),
        ({"outbox_max_mb": 0}, "outbox_max_mb must be >= 1, got 0"),
        ({"outbox_max_mb": True}, "outbox_max_mb must be >= 1, got True"),
        ({"outbox_sync": "FULL"}, "outbox_sync must be normal or full, got 'FULL'"),
        ({"health_every": float("inf")}, "health_every must be > 0, got inf"),
        ({"resend_after": 0.0}, "resend_after must be > 0, got 0.0"),
        ({"status_every": -2}, "status_every must be > 0, got -2"),
    ]
    for change, message in cases:
        with pytest.raises(ValueError, match=f"^{re.escape(message)}$"):
            FleetSettings(**change)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match=r"^expected a URL string, got 1883$"):
        parse_mqtt_url(1883)  # type: ignore[arg-type]
    # The edges that are allowed.
    edge = FleetSettings(bot_id=0, outbox_max_mb=1, outbox_sync="full", status_every=1e-3)
    assert (edge.bot_id, edge.outbox_max_mb, edge.broker) == (0, 1, None)


def test_the_outbox_setting_expands_the_home_directory() -> None:
    assert FleetSettings(outbox="~/box").outbox_dir == Path.home() / "box"
    assert FleetSettings(publish="mqtt://h:2").broker == ("h", 2)


def test_an_unset_xdg_state_home_is_under_local_state(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv("XDG_STATE_HOME", raising=False)
    assert default_outbox() == Path.home() / ".local" / "state" / "jaiabot-sensors" / "outbox"
    monkeypatch.setenv("XDG_STATE_HOME", "")
    assert default_outbox() == Path.home() / ".local" / "state" / "jaiabot-sensors" / "outbox"
