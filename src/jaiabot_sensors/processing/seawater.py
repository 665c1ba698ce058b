"""Seawater quantities through gsw (TEOS-10), never a hand-written PSS-78.

The original host's PSS-78 rounded the conductivity ratio to two decimals,
added atmospheric pressure, skipped the ITS-90 -> IPTS-68 step and the
low-salinity extension (§3.6, §6.2 #13). ``gsw.SP_from_C`` does PSS-78 with
the t68 = 1.00024 t90 conversion built in and the Hill et al. (1986)
extension below SP = 2 (IOC, SCOR and IAPSO 2010, TEOS-10 manual; McDougall
and Barker 2011, the GSW toolbox).

gsw does not raise on bad input: it returns NaN, and for some inputs NumPy
also emits a ``RuntimeWarning`` (overflow, invalid value) that would reach
the application's warning filters. Wrapping every call in ``np.errstate``
costs about 2 µs, more than the call itself, so instead each function here
is called only inside a domain where gsw is quiet (:data:`SALINITY_DOMAIN`,
:data:`DEPTH_DOMAIN`; a property test checks it), and returns None outside.
The domains are far wider than natural waters, so they cut nothing real.

Per-call cost: a sample is one value, and batching would hold readings back,
so the calls are scalar. gsw's public functions wrap each ufunc in
``match_args_return``, which inspects every argument for arrays, masked
arrays and duck arrays, and costs more than the computation (2 µs against
0.9 µs for ``SP_from_C``, specs/libraries.md §8). Plain floats need none of it, so
the EC chain calls the function it wraps, reached through ``__wrapped__``
(the ``functools.wraps`` convention gsw's decorator follows), which is the
same ufunc on the same numbers; if a gsw release drops the attribute, the
public function is used. A test checks both give identical results.
``z_from_p`` sits behind one more layer (a plain function that fills in its
two optional arguments with 0, around the decorated one): depth calls the
innermost function with those zeros, 1 µs instead of 2.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import gsw

__all__ = [
    "DEPTH_DOMAIN",
    "SALINITY_DOMAIN",
    "SP_DOMAIN",
    "depth",
    "practical_salinity",
    "sound_speed",
    "teos10",
]

#: (low, high) of conductivity (mS/cm), temperature (°C, ITS-90), sea pressure (dbar).
SALINITY_DOMAIN = ((0.0, 150.0), (-5.0, 50.0), (-20.0, 12000.0))

#: (low, high) of sea pressure (dbar) and latitude (°N) for depth.
DEPTH_DOMAIN = ((-100.0, 12000.0), (-90.0, 90.0))

#: Practical salinity accepted for sound speed.
SP_DOMAIN = (0.0, 120.0)

# The same limits as plain floats, for the comparisons on the hot path.
(_C_LO, _C_HI), (_T_LO, _T_HI), (_P_LO, _P_HI) = SALINITY_DOMAIN
(_DP_LO, _DP_HI), (_LAT_LO, _LAT_HI) = DEPTH_DOMAIN
_SP_LO, _SP_HI = SP_DOMAIN


def _unwrapped(f: Callable[..., Any]) -> Callable[..., Any]:
    inner: Callable[..., Any] = getattr(f, "__wrapped__", f)
    return inner


_SP_from_C = _unwrapped(gsw.SP_from_C)
_SA_from_SP = _unwrapped(gsw.SA_from_SP)
_CT_from_t = _unwrapped(gsw.CT_from_t)
_sigma0 = _unwrapped(gsw.sigma0)
_sound_speed = _unwrapped(gsw.sound_speed)


def _unwrapped_z_from_p() -> Callable[..., Any]:
    # (p, lat, geo_strf_dyn_height, sea_surface_geopotential), as the public one.
    decorated = getattr(gsw.z_from_p, "__globals__", {}).get("_z_from_p")
    inner: Callable[..., Any] = getattr(decorated, "__wrapped__", gsw.z_from_p)
    return inner


_z_from_p = _unwrapped_z_from_p()


def practical_salinity(c_ms_cm: float, t90: float, p_dbar: float) -> float | None:
    """PSS-78 practical salinity from in-situ C (mS/cm), T (°C ITS-90), sea pressure (dbar).

    None outside :data:`SALINITY_DOMAIN`; may be NaN inside it (gsw's answer
    for C = 0, for instance).
    """
    if not (_C_LO <= c_ms_cm <= _C_HI and _T_LO <= t90 <= _T_HI and _P_LO <= p_dbar <= _P_HI):
        return None
    return float(_SP_from_C(c_ms_cm, t90, p_dbar))


def sound_speed(sp: float, t90: float, p_dbar: float, lon: float, lat: float) -> float | None:
    """Speed of sound (m/s) from SP, in-situ T (°C ITS-90), sea pressure (dbar).

    TEOS-10: SA = SA_from_SP(SP, p, lon, lat) (the absolute salinity anomaly
    depends on the place), CT = CT_from_t(SA, t, p), then sound_speed(SA, CT, p)
    (the 75-term expression for specific volume). None outside the domain
    (``sp`` within :data:`SP_DOMAIN`, T and p as :data:`SALINITY_DOMAIN`).
    """
    if not (_SP_LO <= sp <= _SP_HI and _T_LO <= t90 <= _T_HI and _P_LO <= p_dbar <= _P_HI):
        return None
    sa = _SA_from_SP(sp, p_dbar, lon, lat)
    ct = _CT_from_t(sa, t90, p_dbar)
    return float(_sound_speed(sa, ct, p_dbar))


def teos10(
    c_ms_cm: float | None,
    t90: float | None,
    p_dbar: float | None,
    lon: float,
    lat: float,
) -> tuple[float | None, ...]:
    """The merged record's chain: (depth, SP, SA, CT, sigma0, sound speed).

    Depth is ``-z_from_p(p, lat)``; SP is PSS-78 from C (mS/cm, >= 0), T
    and p; SA, CT, sigma0 and the sound speed follow (TEOS-10). Each value
    is None when an input is missing or gsw's answer is not finite, and so
    is every value computed from it. Unlike the drivers' functions there is
    no domain: gsw decides (its NaN is None), as for the public functions.
    """
    d = sp = sa = ct = sigma0 = speed = None
    if p_dbar is not None:
        d = _finite(-_z_from_p(p_dbar, lat, 0.0, 0.0))
        if c_ms_cm is not None and t90 is not None and c_ms_cm >= 0:
            sp = _finite(_SP_from_C(c_ms_cm, t90, p_dbar))
            if sp is not None:
                sa = _finite(_SA_from_SP(sp, p_dbar, lon, lat))
            if sa is not None:
                ct = _finite(_CT_from_t(sa, t90, p_dbar))
            if sa is not None and ct is not None:
                sigma0 = _finite(_sigma0(sa, ct))
                speed = _finite(_sound_speed(sa, ct, p_dbar))
    return d, sp, sa, ct, sigma0, speed


def _finite(v: Any) -> float | None:
    f = float(v)
    return f if math.isfinite(f) else None


def depth(p_dbar: float, lat: float) -> float | None:
    """Depth (m, positive down) from sea pressure (dbar): -gsw.z_from_p(p, lat).

    None outside :data:`DEPTH_DOMAIN`.
    """
    if not (_DP_LO <= p_dbar <= _DP_HI and _LAT_LO <= lat <= _LAT_HI):
        return None
    return -float(_z_from_p(p_dbar, lat, 0.0, 0.0))
