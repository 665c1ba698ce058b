"""Check values from the standards for every formula of the processing layer.

Two kinds of test: check values published with a standard (to the precision
the standard states), and equality with a reference computation written here
directly from the formula in specs/reference.md §3.6 (to 1e-9).
"""

from __future__ import annotations

import math
import warnings

import gsw
import pytest

from jaiabot_sensors.processing import formulas, seawater

# --------------------------------------------------------------------------- PSS-78 via gsw

#: IPTS-68 / ITS-90: t68 = 1.00024 t90 (Rusby 1991); PSS-78 is defined on t68.
T68_PER_T90 = 1.00024
#: C(35, 15 °C IPTS-68, 0) in mS/cm, the PSS-78 reference conductivity (UNESCO 1981).
C_35_15_0 = 42.914


def test_sp_from_c_reference_conductivity_is_35() -> None:
    # specs/libraries.md §8: 15 °C on IPTS-68 is 14.9964 °C on ITS-90.
    assert seawater.practical_salinity(C_35_15_0, 14.9964, 0.0) == pytest.approx(35.0, abs=1e-4)
    assert seawater.practical_salinity(C_35_15_0, 15 / T68_PER_T90, 0.0) == pytest.approx(
        35.0, abs=1e-6
    )


@pytest.mark.parametrize(
    ("ratio", "t68", "p", "salinity"),
    [
        # UNESCO (1983), Tech. Pap. Mar. Sci. 44, PSS-78 check values (R, t, p, S),
        # the ones the original host's unit test used (§3.6).
        (1.0, 15.0, 0.0, 35.0),
        (1.2, 20.0, 2000.0, 37.245628),
        (0.65, 5.0, 1500.0, 27.995347),
    ],
)
def test_pss78_unesco_check_values(ratio: float, t68: float, p: float, salinity: float) -> None:
    c = ratio * C_35_15_0
    t90 = t68 / T68_PER_T90
    # The check values are printed to 6 decimals.
    assert seawater.practical_salinity(c, t90, p) == pytest.approx(salinity, abs=1e-6)
    # And back: gsw's inverse gives the conductivity ratio.
    assert gsw.C_from_SP(salinity, t90, p) / C_35_15_0 == pytest.approx(ratio, abs=1e-7)


@pytest.mark.parametrize("sp", [0.5, 1.5, 2.0, 5.0, 20.0, 35.0, 40.0])
@pytest.mark.parametrize(("t", "p"), [(0.0, 0.0), (10.0, 500.0), (25.0, 0.0), (30.0, 3000.0)])
def test_salinity_round_trips_through_c_from_sp(sp: float, t: float, p: float) -> None:
    # Includes SP < 2 (Hill et al. 1986 extension) and the PSS-78 range.
    c = float(gsw.C_from_SP(sp, t, p))
    assert seawater.practical_salinity(c, t, p) == pytest.approx(sp, abs=1e-6)


def test_teos10_chain_check_values() -> None:
    # specs/libraries.md §8: C = 45 mS/cm, t = 18 °C, p = 10 dbar, 41.5 N 70.7 W.
    sp = seawater.practical_salinity(45.0, 18.0, 10.0)
    assert sp == pytest.approx(34.2297, abs=1e-4)
    assert sp is not None
    assert seawater.sound_speed(sp, 18.0, 10.0, -70.7, 41.5) == pytest.approx(1515.028, abs=1e-3)
    assert seawater.depth(10.0, 41.5) == pytest.approx(9.9218, abs=1e-4)


def test_unwrapped_gsw_calls_equal_the_public_functions() -> None:
    # seawater.py calls the functions gsw's argument wrapper wraps; on plain
    # floats they must be the public functions' numbers exactly.
    for c, t, p in [(45.0, 18.0, 10.0), (1.0, 2.0, 0.0), (60.0, 30.0, 4000.0)]:
        sp = seawater.practical_salinity(c, t, p)
        assert sp == float(gsw.SP_from_C(c, t, p))
        assert sp is not None
        sa = gsw.SA_from_SP(sp, p, -30.0, 45.0)
        expected = float(gsw.sound_speed(sa, gsw.CT_from_t(sa, t, p), p))
        assert seawater.sound_speed(sp, t, p, -30.0, 45.0) == expected
    for p, lat in [(10.0, 41.5), (0.0, 0.0), (-100.0, -90.0), (12000.0, 90.0), (1234.5, -33.3)]:
        assert seawater.depth(p, lat) == -float(gsw.z_from_p(p, lat))


def test_the_records_teos10_chain_equals_the_public_functions() -> None:
    # record.py derives its variables with seawater.teos10 (the
    # unwrapped ufuncs): the numbers of gsw's public functions, exactly.
    lon, lat = -70.7, 41.5
    for c, t, p in [(45.0, 18.0, 10.0), (1.0, 2.0, 0.0), (60.0, 30.0, 4000.0)]:
        sp = float(gsw.SP_from_C(c, t, p))
        sa = float(gsw.SA_from_SP(sp, p, lon, lat))
        ct = float(gsw.CT_from_t(sa, t, p))
        expected = (
            -float(gsw.z_from_p(p, lat)),
            sp,
            sa,
            ct,
            float(gsw.sigma0(sa, ct)),
            float(gsw.sound_speed(sa, ct, p)),
        )
        assert seawater.teos10(c, t, p, lon, lat) == expected
    # A missing input: nothing computed from it; depth needs only p.
    assert seawater.teos10(None, 18.0, 10.0, lon, lat)[1:] == (None,) * 5
    assert seawater.teos10(45.0, None, 10.0, lon, lat)[1:] == (None,) * 5
    assert seawater.teos10(-1.0, 18.0, 10.0, lon, lat)[1:] == (None,) * 5
    assert seawater.teos10(45.0, 18.0, None, lon, lat) == (None,) * 6


def test_outside_the_domain_there_is_no_value_and_no_warning() -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert seawater.practical_salinity(1e300, 15.0, 0.0) is None
        assert seawater.practical_salinity(42.0, math.nan, 0.0) is None
        assert seawater.practical_salinity(-1.0, 15.0, 0.0) is None
        assert seawater.sound_speed(35.0, 15.0, math.inf, 0.0, 45.0) is None
        assert seawater.depth(1e300, 45.0) is None
        assert seawater.depth(10.0, 100.0) is None


# --------------------------------------------------------------------------- specific conductance


def reference_specific_conductance(ec: float, t: float) -> float:
    """§3.6, written out again from the protocol reference."""
    if ec < 8000.0:
        return ec / (1.0 + 0.0191 * (t - 25.0))
    e, tau = ec / 100000.0, t / 50.0
    b = (
        0.67132
        + 2.93970 * e
        - 0.90973 * tau
        - 11.85994 * e**2
        + 13.66141 * e * tau
        - 2.06555 * tau**2
        + 12.93730 * e**3
        - 26.03585 * e**2 * tau
        + 14.13775 * e * tau**2
        - 1.48252 * tau**3
    )
    b = min(0.88, max(0.68, b))
    ratio = 10 ** ((1.1278 * (25.0 - t) - 0.001895 * (25.0 - t) ** 2) / (t + 88.93))
    return float(ec * ratio**b)


@pytest.mark.parametrize("ec", [0.0, 50.0, 1413.0, 7999.0, 8000.0, 12880.0, 53065.0, 150000.0])
@pytest.mark.parametrize("t", [-2.0, 0.0, 10.0, 25.0, 35.0, 50.0])
def test_specific_conductance_equals_reference(ec: float, t: float) -> None:
    assert formulas.specific_conductance(ec, t) == pytest.approx(
        reference_specific_conductance(ec, t), rel=1e-9, abs=1e-9
    )


def test_specific_conductance_is_identity_at_25c_on_both_branches() -> None:
    assert formulas.specific_conductance(1000.0, 25.0) == 1000.0
    assert formulas.specific_conductance(50000.0, 25.0) == 50000.0


def test_linear_branch_kcl_standard() -> None:
    # 0.01 mol/L KCl: 1278 µS/cm at 20 °C, 1413 µS/cm at 25 °C (the classic
    # conductivity standard, e.g. ASTM D1125 / IUPAC tables).
    assert formulas.specific_conductance(1278.0, 20.0) == pytest.approx(1413.0, rel=0.005)


def test_viscosity_branch_standard_seawater() -> None:
    # SP = 35 seawater: C = 42.914 mS/cm at 15 °C (t68) and C_from_SP(35, 25, 0)
    # at 25 °C. The model's stated target is 2 % (§3.6).
    ec25 = formulas.specific_conductance(42914.0, 14.9964)
    assert ec25 == pytest.approx(float(gsw.C_from_SP(35.0, 25.0, 0.0)) * 1000.0, rel=0.02)


def test_viscosity_exponent_is_clamped() -> None:
    values = [formulas.viscosity_exponent(ec, t) for ec in (8e3, 5e4, 2e5) for t in (0, 25, 50)]
    assert all(0.68 <= b <= 0.88 for b in values)
    assert formulas.viscosity_exponent(8000.0, 50.0) == 0.68  # the fit dips below: clamped


# --------------------------------------------------------------------------- pH


@pytest.mark.parametrize("ph_raw", [2.0, 4.0, 7.0, 8.1, 10.0, 12.5])
@pytest.mark.parametrize("t", [0.0, 10.0, 25.0, 40.0])
def test_ph_at_25_equals_reference(ph_raw: float, t: float) -> None:
    expected = 7.0 + (ph_raw - 7.0) * 59.16 / (0.1984 * (t + 273.15))
    assert formulas.ph_at_25(ph_raw, t) == pytest.approx(expected, rel=1e-9, abs=1e-12)


def test_ph_scaling_is_the_nernst_slope_ratio() -> None:
    # pH 7 is the isopotential point: unchanged at any temperature.
    assert formulas.ph_at_25(7.0, 0.0) == 7.0
    # Nernst slope 0.1984 mV/(pH K) x 298.15 K = 59.15 mV/pH, the 59.16 of 25 °C.
    assert formulas.ph_at_25(8.0, 25.0) == pytest.approx(8.0, abs=2e-4)
    # At 0 °C a one-unit offset from 7 scales by 59.16 / (0.1984 x 273.15).
    assert formulas.ph_at_25(8.0, 0.0) - 7.0 == pytest.approx(1.0916, abs=1e-4)


# --------------------------------------------------------------------------- dissolved oxygen


def reference_do_solubility(t: float, s: float, pressure_ratio: float = 1.0) -> float:
    """§3.6: Weiss (1970) fresh water x salinity factor x P/P0, written out again."""
    tk = t + 273.15
    fresh = 1.42905 * math.exp(
        -173.4292 + 249.6339 * (100.0 / tk) + 143.3483 * math.log(tk / 100.0) - 21.8492 * tk / 100.0
    )
    return fresh * math.exp(-s * (0.017674 - 10.754 / tk + 2140.7 / tk**2)) * pressure_ratio


@pytest.mark.parametrize("t", [-1.0, 0.0, 10.0, 20.0, 30.0, 40.0])
@pytest.mark.parametrize("s", [0.0, 5.0, 35.0, 40.0])
def test_do_solubility_equals_reference(t: float, s: float) -> None:
    assert formulas.do_solubility(t, s, 0.98) == pytest.approx(
        reference_do_solubility(t, s, 0.98), rel=1e-9
    )


@pytest.mark.parametrize(
    ("t", "mg_l"),
    # Fresh water, 760 mmHg: USGS DOTABLES / APHA Standard Methods 4500-O
    # (Benson and Krause 1984). Weiss (1970) in mL/L x 1.42905 lies within
    # 0.3 % of them over 0-30 °C.
    [(0.0, 14.62), (10.0, 11.29), (20.0, 9.09), (30.0, 7.56)],
)
def test_do_solubility_fresh_water_table(t: float, mg_l: float) -> None:
    assert formulas.do_solubility(t, 0.0) == pytest.approx(mg_l, rel=0.003)


def test_do_solubility_garcia_gordon_check_value() -> None:
    # Garcia and Gordon (1992), Limnol. Oceanogr. 37, 1307-1312: check value
    # 274.610 µmol/kg at T = 10 °C, S = 35 (1 atm, moist air). In mg/L with the
    # TEOS-10 density of that water.
    sa = gsw.SA_from_SP(35.0, 0.0, 0.0, 0.0)
    rho = float(gsw.rho(sa, gsw.CT_from_t(sa, 10.0, 0.0), 0.0))
    mg_l = 274.610e-6 * 31.9988 * rho
    assert formulas.do_solubility(10.0, 35.0) == pytest.approx(mg_l, rel=0.002)
