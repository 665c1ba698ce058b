"""The empirical formulas of §3.6 that are not seawater thermodynamics.

Pure scalar functions on floats, no NumPy: each is a few multiplications,
cheaper in plain Python than a NumPy call. Each takes values inside its
domain (the drivers check :data:`DOMAINS` first) and returns a float; none
raises for finite input inside the domain.

Seawater quantities (salinity, sound speed, depth) are TEOS-10 through gsw,
in :mod:`jaiabot_sensors.processing.seawater`.
"""

from __future__ import annotations

import math

__all__ = [
    "LINEAR_MODEL_LIMIT",
    "O2_ML_TO_MG",
    "do_solubility",
    "ph_at_25",
    "specific_conductance",
    "viscosity_exponent",
]

# --------------------------------------------------------------------------- specific conductance

#: µS/cm. Below it the linear 1.91 %/°C model, from it the viscosity model,
#: as the original host (specific_conductivity.h, PR #1165, §3.6).
LINEAR_MODEL_LIMIT = 8000.0

#: Linear temperature coefficient, 1/°C, referenced to 25 °C (USGS Water-Supply
#: Paper 2311; Hayashi 2004, Environ. Monit. Assess. 96, 119-128).
LINEAR_ALPHA = 0.0191

#: The viscosity-model exponent is clamped to the range it was fitted on (§3.6).
EXPONENT_MIN = 0.68
EXPONENT_MAX = 0.88


def viscosity_exponent(ec: float, t: float) -> float:
    """The fitted exponent b(EC, T) of the viscosity model, clamped (§3.6).

    A cubic in e = EC/1e5 (EC in µS/cm) and tau = T/50 (°C), trained by the
    original host's authors on Hamilton/Atlas standards (target < 2 % for
    about 13-100 mS/cm, 5-50 °C), clamped to [0.68, 0.88].
    """
    e = ec / 100000.0
    tau = t / 50.0
    b = (
        0.67132
        + 2.93970 * e
        - 0.90973 * tau
        - 11.85994 * e * e
        + 13.66141 * e * tau
        - 2.06555 * tau * tau
        + 12.93730 * e * e * e
        - 26.03585 * e * e * tau
        + 14.13775 * e * tau * tau
        - 1.48252 * tau * tau * tau
    )
    return min(EXPONENT_MAX, max(EXPONENT_MIN, b))


def specific_conductance(ec: float, t: float) -> float:
    """Specific conductance at 25 °C (µS/cm) from in-situ conductivity (µS/cm) and T (°C).

    Below 8000 µS/cm: EC25 = EC / (1 + 0.0191 (T - 25)). From 8000 µS/cm:
    EC25 = EC (mu_T / mu_25)^b, with the viscosity ratio of water
    log10(mu_T / mu_25) = [1.1278 (25 - T) - 0.001895 (25 - T)^2] / (T + 88.93)
    (the form quoted by aqion.de and used by the original host, §3.6) and b
    from :func:`viscosity_exponent`. Domain: EC >= 0, -10 <= T <= 60 °C.
    """
    if ec < LINEAR_MODEL_LIMIT:
        return ec / (1.0 + LINEAR_ALPHA * (t - 25.0))
    d = 25.0 - t
    ratio = 10.0 ** ((1.1278 * d - 0.001895 * d * d) / (t + 88.93))
    return float(ec * ratio ** viscosity_exponent(ec, t))


# --------------------------------------------------------------------------- pH


def ph_at_25(ph_raw: float, t: float) -> float:
    """pH referenced to 25 °C by the Nernst slope (§3.6).

    pH25 = 7 + (pH - 7) * 59.16 / (0.1984 (T + 273.15)): 59.16 mV/pH is the
    Nernst slope at 25 °C and 0.1984 mV/(pH K) its temperature coefficient
    (R ln10 / F). Whether the Atlas chip already compensated depends on its
    temperature-compensation register (default 25 °C, §3.6). Domain: T > -273.15.
    """
    return 7.0 + (ph_raw - 7.0) * 59.16 / (0.1984 * (t + 273.15))


# --------------------------------------------------------------------------- dissolved oxygen

#: mg of O2 per mL at STP (the density of O2 at 0 °C, 1 atm, 1.42905 g/L).
O2_ML_TO_MG = 1.42905


def do_solubility(t: float, salinity: float, pressure_ratio: float = 1.0) -> float:
    """Oxygen solubility (mg/L) in water in equilibrium with moist air (§3.6).

    The fresh-water solubility is Weiss (1970), "The solubility of nitrogen,
    oxygen and argon in water and seawater", Deep-Sea Research 17, 721-735,
    eq. 4 with the O2 constants of his Table 1 (mL/L at 1 atm total pressure
    of water-saturated air):
    ln C = -173.4292 + 249.6339 (100/T) + 143.3483 ln(T/100) - 21.8492 (T/100),
    T in K, converted to mg/L with :data:`O2_ML_TO_MG`. The salinity factor is
    exp(-S (0.017674 - 10.754/T + 2140.7/T^2)), from Benson and Krause (1984)
    as used in APHA Standard Methods 4500-O and USGS Office of Water Quality
    Technical Memorandum 2011.03 (both exactly as the original host, §3.6).
    ``pressure_ratio`` = barometric pressure / 1 atm scales it, the simple
    P/760 mmHg form the original used (it ignores the water vapour
    correction, < 0.5 % for 950-1050 hPa at 20 °C).

    Domain: -5 <= t <= 50 °C, 0 <= salinity <= 42.
    """
    tk = t + 273.15
    tk100 = tk / 100.0
    ln_c = -173.4292 + 249.6339 / tk100 + 143.3483 * math.log(tk100) - 21.8492 * tk100
    ln_c -= salinity * (0.017674 - 10.754 / tk + 2140.7 / (tk * tk))
    return O2_ML_TO_MG * math.exp(ln_c) * pressure_ratio
