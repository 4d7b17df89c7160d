"""Drive cycles for backward (quasi-static) HEV energy-management studies.

Shipped cycles (1 Hz, in ``cycles/data``; sources and checks in
``cycles/data/PROVENANCE.md``, rebuilt by ``tools/build_cycles.py``):

* ``NEDC`` -- UN ECE R83 piecewise-linear definition with R83 timing (t = 0..1180 s) and
  the R83 Annex 4a manual-gearbox gear schedule; ``ECE`` (first elementary urban cycle,
  0..195 s) and ``EUDC`` (extra-urban part, 400 s) are slices of it.
* ``WLTC1``, ``WLTC2``, ``WLTC3a``, ``WLTC3b`` -- UN GTR 15 classes, from the ``wltp``
  0.1.2a0 package (JRC, EUPL-1.1); class 1 completed with the repeated Low1 phase.
* ``UDDS``, ``HWFET`` -- from FASTSim 3.1.0 (NREL, Apache-2.0); ``US06`` from FASTSim
  2.1.5; ``FTP75`` = UDDS + the first 505 s of UDDS (hot start; the 10-min soak is not
  included).

Examples
--------
>>> import cycles
>>> c = cycles.load("WLTC3b")
>>> round(c.distance_km, 2)
23.27

Nothing is read at import time; :func:`load` reads the file when called.
"""

from __future__ import annotations

import difflib
import os
import re
from functools import cache
from pathlib import Path

from .cycle import Cycle
from .errors import CycleError
from .io import read_csv, write_csv

__all__ = ["Cycle", "CycleError", "load", "names", "read_csv", "write_csv", "DATA_DIR"]

#: Folder of the shipped cycle files.
DATA_DIR = Path(__file__).resolve().parent / "data"

#: Shipped cycles, in display order: name -> description (the file is ``<name>.csv``).
_SHIPPED: dict[str, str] = {
    "NEDC": "NEDC, UN ECE R83 definition and timing, R83 Annex 4a manual gear schedule",
    "ECE": "ECE-15 elementary urban cycle (R83 NEDC t = 0..195 s), R83 gear schedule",
    "EUDC": "EUDC extra-urban cycle (R83 NEDC t = 780..1180 s), R83 gear schedule",
    "WLTC1": "WLTC class 1 (UN GTR 15: Low1 + Medium1 + Low1), from wltp 0.1.2a0",
    "WLTC2": "WLTC class 2 (UN GTR 15), from wltp 0.1.2a0",
    "WLTC3a": "WLTC class 3a (UN GTR 15), from wltp 0.1.2a0",
    "WLTC3b": "WLTC class 3b (UN GTR 15), from wltp 0.1.2a0",
    "UDDS": "US EPA UDDS (FTP-72, LA-4), from FASTSim 3.1.0",
    "HWFET": "US EPA Highway Fuel Economy Test, from FASTSim 3.1.0",
    "US06": "US EPA US06 supplemental FTP, from FASTSim 2.1.5",
    "FTP75": "US EPA FTP-75 driven part: UDDS + first 505 s of UDDS (10-min soak not included), "
    "from FASTSim 3.1.0",
}

# Aliases, written in normalised form (upper case, only letters and digits).
_ALIASES: dict[str, str] = {
    "NEDC": "NEDC", "NEDC1181": "NEDC", "MVEG": "NEDC", "MVEGB": "NEDC", "ECEEUDC": "NEDC",
    "ECE": "ECE", "ECE15": "ECE", "ECER15": "ECE", "UDC": "ECE", "UDC1": "ECE",
    "EUDC": "EUDC", "EXTRAURBAN": "EUDC",
    "WLTC": "WLTC3b", "WLTP": "WLTC3b", "WLTC3": "WLTC3b", "WLTP3": "WLTC3b",
    "UDDS": "UDDS", "FTP72": "UDDS", "LA4": "UDDS", "FUDS": "UDDS",
    "HWFET": "HWFET", "HWY": "HWFET", "HFET": "HWFET", "HIGHWAY": "HWFET", "HWFE": "HWFET",
    "US06": "US06", "SFTPUS06": "US06",
    "FTP75": "FTP75", "FTP": "FTP75",
}
for _c in ("1", "2", "3A", "3B"):
    _canon = "WLTC" + _c[0] + _c[1:].lower()
    for _p in ("WLTC", "WLTP", "WLTCCLASS", "WLTPCLASS", "CLASS"):
        _ALIASES[_p + _c] = _canon
del _c, _p, _canon


def _key(name: str) -> str:
    return re.sub(r"[^0-9A-Za-z]", "", name).upper()


def names() -> list[str]:
    """Names of the shipped cycles, European then US, in a fixed order.

    Returns
    -------
    list of str
        ``['NEDC', 'ECE', 'EUDC', 'WLTC1', 'WLTC2', 'WLTC3a', 'WLTC3b', 'UDDS', 'HWFET',
        'US06', 'FTP75']``.
    """
    return list(_SHIPPED)


@cache
def _load_shipped(name: str) -> Cycle:
    c = read_csv(DATA_DIR / f"{name}.csv", name=name)
    return Cycle(name, c.time_s, c.speed_mps, grade=c.grade, gear=c.gear,
                 source=f"{_SHIPPED[name]} (cycles/data/{name}.csv)")


def load(name_or_path: str | os.PathLike[str]) -> Cycle:
    """Load a shipped cycle by name, or a cycle CSV file by path.

    Parameters
    ----------
    name_or_path : str or os.PathLike
        A shipped name (case-insensitive; punctuation ignored; aliases such as
        ``"WLTC_class3b"``, ``"WLTP3b"``, ``"WLTC"`` (= class 3b), ``"FTP-75"``,
        ``"HWY"``, ``"LA4"``), or the path of a CSV file in the format of
        :func:`cycles.read_csv` (a :class:`os.PathLike`, a string ending in ``.csv``,
        containing a path separator, or naming an existing file).

    Returns
    -------
    Cycle
        Shipped cycles are cached; cycles are immutable, so sharing is safe.

    Raises
    ------
    CycleError
        Unknown name (the message lists the shipped names and suggests the closest), or
        any error of :func:`cycles.read_csv` for a path.
    """
    if isinstance(name_or_path, os.PathLike):
        return read_csv(name_or_path)
    if not isinstance(name_or_path, str):
        raise CycleError(f"load: expected a cycle name or a path, got {type(name_or_path).__name__}")
    s = name_or_path.strip()
    k = _key(s)
    if k in _ALIASES:
        return _load_shipped(_ALIASES[k])
    if s.lower().endswith(".csv") or os.sep in s or "/" in s or Path(s).is_file():
        return read_csv(s)
    close = difflib.get_close_matches(k, list(_ALIASES), n=3, cutoff=0.5)
    hint = ""
    if close:
        sugg = list(dict.fromkeys(_ALIASES[c] for c in close))
        hint = " Did you mean " + " or ".join(repr(x) for x in sugg) + "?"
    raise CycleError(
        f"unknown cycle {name_or_path!r}; shipped cycles: {', '.join(names())} "
        f"(or give the path of a CSV file).{hint}"
    )
