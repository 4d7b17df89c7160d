"""One look for every report: a fixed colour per strategy and number formats by unit.

Colours: every figure of every report draws a strategy in the same colour
(:func:`strategy_color`), looked up by the strategy's registry name, the first word of a
run's label (``"ecms equivalence_factor=2.4"`` is drawn as ECMS); a label that is no
registered strategy gets a colour of its own, the same for the same label.

Numbers: :func:`column_format` picks the format of a table column from the unit in its name
(``fuel [L/100km]`` three decimals, ``CO2 [g/km]`` one, a SOC four, a percentage two with a
sign, times in seconds two, counts none). A value that does not apply (NaN) is shown as a
dash, and a value that is zero but for rounding noise (``|x| < 1e-9`` of the column's
scale) as 0.
"""
from __future__ import annotations

import math
import zlib

#: matplotlib's tab10, fixed per strategy
STRATEGY_COLORS = {
    "dp": "#1f77b4",          # blue
    "ecms": "#ff7f0e",        # orange
    "aecms": "#2ca02c",       # green
    "thermostat": "#d62728",  # red
    "rules": "#9467bd",       # purple
    "ocp": "#17becf",         # cyan
}
_OTHER = ("#e377c2", "#7f7f7f", "#bcbd22", "#8c564b", "#aec7e8", "#ffbb78", "#98df8a", "#ff9896")


def strategy_color(label: str) -> str:
    """The colour of a strategy (module docstring)."""
    base = str(label).split()[0].lower() if str(label).strip() else ""
    if base in STRATEGY_COLORS:
        return STRATEGY_COLORS[base]
    return _OTHER[zlib.crc32(str(label).encode()) % len(_OTHER)]


#: (unit as written in a column name, format)
_UNIT_FORMATS = (
    ("[L/100km]", "{:.3f}"), ("[g/km]", "{:.1f}"), ("[%]", "{:+.2f}"), ("[g]", "{:.1f}"), ("[kJ]", "{:.0f}"),
    ("[s]", "{:.2f}"), ("[km/h]", "{:.2f}"), ("[km]", "{:.2f}"), ("[kW]", "{:.1f}"), ("[W]", "{:.0f}"),
    ("[g/MJ]", "{:.2f}"), ("[A]", "{:.1f}"), ("[V]", "{:.1f}"),
)
_COUNT_WORDS = ("starts", "points", "cells", "steps", "runs", "iterations", "gear_changes")


def column_format(name: str, values=None) -> str:
    """The format of the table column ``name`` (module docstring)."""
    n = str(name)
    if "soc" in n.lower() and "[-]" in n:
        return "{:.4f}"
    for unit, fmt in _UNIT_FORMATS:
        if unit in n:
            return fmt
    if any(w in n.lower() for w in _COUNT_WORDS):
        return "{:.0f}"
    return "{:.4g}"


def format_value(x, fmt: str, scale: float = 1.0) -> str:
    """``x`` in ``fmt``; a dash for NaN or None, 0 for rounding noise around zero."""
    if x is None or (isinstance(x, float) and math.isnan(x)):
        return "–"
    if isinstance(x, bool):
        return "yes" if x else "no"
    if isinstance(x, (int, float)) and not isinstance(x, bool):
        if x == 0 or abs(x) < 1e-9 * max(scale, 1e-300):
            return "0"
        return fmt.format(x) if fmt else f"{x:.4g}"
    return str(x)
