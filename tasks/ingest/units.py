"""Speed units of forecast velocities: the factor to m/s of a unit string.

Its own module because both the readers (``tasks.ingest.adapters.base``: do the file's units
agree with ``forecast.units``?) and quality control (``tasks.ingest.qc``: convert to m/s) need
it, and QC also uses the readers' error type; here it depends on neither.
"""

from __future__ import annotations

from tasks.ingest.errors import ForecastError

_UNIT_FACTORS = {
    "m s-1": 1.0, "m/s": 1.0, "m s^-1": 1.0, "m.s-1": 1.0, "ms-1": 1.0, "m s**-1": 1.0,
    "meter second-1": 1.0, "meters second-1": 1.0, "metre second-1": 1.0,
    "metres second-1": 1.0, "meter/second": 1.0, "meters/second": 1.0,
    "meters per second": 1.0, "metres per second": 1.0, "m sec-1": 1.0, "mps": 1.0,
    "cm s-1": 0.01, "cm/s": 0.01, "cm s^-1": 0.01, "cm.s-1": 0.01, "cms-1": 0.01,
    "centimeter second-1": 0.01, "centimeters per second": 0.01,
    "mm s-1": 0.001, "mm/s": 0.001,
    "knot": 1852.0 / 3600.0, "knots": 1852.0 / 3600.0, "kt": 1852.0 / 3600.0,
    "kn": 1852.0 / 3600.0,
}


def speed_unit_factor(units) -> float:
    """Factor to m/s for a speed unit string. A closed table instead of udunits (cf_units is
    not a dependency, and forecasts use a handful of spellings); ForecastError otherwise."""
    if units is None:
        raise ForecastError("velocity has no 'units' attribute and none is configured: set "
                            "forecast.units in the region config (e.g. 'm s-1')")
    key = " ".join(str(units).strip().lower().split())
    if key not in _UNIT_FACTORS:
        raise ForecastError(f"velocity units {units!r} are not a speed convertible to m/s "
                            f"(accepted e.g. 'm s-1', 'm/s', 'cm/s', 'knots'; forecast.units)")
    return _UNIT_FACTORS[key]
