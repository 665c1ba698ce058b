"""The dive scenario of the simulated board: depth, water column, spikes, a stuck sensor."""

from __future__ import annotations

import pytest
from click.testing import CliRunner

from jaiabot_sensors.catalog import SensorKey
from jaiabot_sensors.cli import main
from jaiabot_sensors.sim.values import (
    DIVE_CYCLE_S,
    Environment,
    Scenario,
    dive_depth,
    water_column,
)

EC = SensorKey.parse("ATLAS_SCIENTIFIC__OEM_EC")
DO = SensorKey.parse("ATLAS_SCIENTIFIC__OEM_DO")
BAR30 = SensorKey.parse("BLUE_ROBOTICS__BAR30")


def read(env: Environment, key: SensorKey, t: float) -> dict[str, float]:
    return env.read(key, t, connected=True, bar30_zero=0.0, boot_id=0, ms_since_boot=int(t * 1000))


def test_the_dive_descends_at_half_a_metre_a_second_holds_and_ascends() -> None:
    assert dive_depth(10.0) == 0.3  # at the surface
    assert dive_depth(30.0) - dive_depth(28.0) == pytest.approx(1.0)  # 0.5 m/s down
    assert dive_depth(65.0) == 20.0  # holding
    assert dive_depth(100.0) - dive_depth(98.0) == pytest.approx(-1.0)  # 0.5 m/s up
    assert dive_depth(DIVE_CYCLE_S + 10.0) == 0.3  # and again
    assert max(dive_depth(0.5 * i) for i in range(400)) == 20.0


def test_the_water_column_is_stratified() -> None:
    top, bottom = water_column(0.0), water_column(20.0)
    assert top.temperature - bottom.temperature == pytest.approx(8.0, abs=0.01)
    assert bottom.salinity - top.salinity == pytest.approx(1.5, abs=0.01)
    assert top.oxygen - bottom.oxygen == pytest.approx(3.0, abs=0.05)
    assert water_column(4.0).temperature > 17.9  # the mixed layer
    assert water_column(9.0).fluorescence > 1.9 > water_column(0.0).fluorescence + 1.0
    temps = [water_column(z / 2).temperature for z in range(41)]
    assert temps == sorted(temps, reverse=True)


def test_sensors_read_the_water_at_their_depth() -> None:
    env = Environment(1, scenario=Scenario(kind="dive"))
    surface, deep = read(env, BAR30, 10.0), read(env, BAR30, 65.0)
    assert deep["pressure"] - surface["pressure"] == pytest.approx(100 * 19.7 * 1.005, rel=0.01)
    c_top, c_deep = read(env, EC, 10.0), read(env, EC, 65.0)
    assert c_top["conductivity_raw"] > c_deep["conductivity_raw"] + 5000  # colder below
    assert read(env, DO, 10.0)["do_raw"] > read(env, DO, 65.0)["do_raw"] + 2.5


def test_the_default_scenario_is_the_drift_it_always_was() -> None:
    a, b = Environment(5), Environment(5, scenario=Scenario())
    for i in range(50):
        assert read(a, EC, i * 0.1) == read(b, EC, i * 0.1)


def test_spikes_and_a_stuck_sensor() -> None:
    spiky = Environment(2, scenario=Scenario(kind="dive", spike_rate=0.05))
    plain = Environment(2, scenario=Scenario(kind="dive"))
    jumps = sum(
        abs(
            read(spiky, EC, i * 0.1)["conductivity_raw"]
            - read(plain, EC, i * 0.1)["conductivity_raw"]
        )
        > 2000
        for i in range(2000)
    )
    assert 60 < jumps < 140  # 5 % of 2000, spikes of 3000 µS/cm
    stuck = Environment(3, scenario=Scenario(kind="dive", flatline=frozenset({DO}), flatline_at=30))
    before = read(stuck, DO, 29.9)
    during = [read(stuck, DO, 30.0 + 0.1 * i) for i in range(300)]
    assert all(d == before for d in during)  # exactly the last sample, 30 s long
    assert read(stuck, DO, 75.0) != before
    with pytest.raises(ValueError, match="scenario"):
        Scenario(kind="sink")  # type: ignore[arg-type]


def test_simulate_refuses_a_bad_flatline_sensor() -> None:
    result = CliRunner().invoke(main, ["simulate", "--scenario", "dive", "--flatline", "NOPE"])
    assert result.exit_code == 2
    assert "--flatline" in result.output
