"""The :class:`Cycle` container: a speed trace over time, with optional grade and gear.

Discretisation convention
-------------------------
A cycle is a list of samples ``(t_k, v_k)``, ``k = 0..N-1``. The quasi-static
(backward) models work per **interval** ``[t_k, t_{k+1}]``, ``k = 0..N-2``
(``n_steps = N - 1`` intervals). Over each interval they use

* the mean speed ``(v_k + v_{k+1}) / 2`` (:attr:`Cycle.mean_speed_mps_per_step`),
* the forward-difference acceleration ``(v_{k+1} - v_k) / (t_{k+1} - t_k)``
  (:attr:`Cycle.acceleration_mps2`),
* the grade and the gear of the sample at the start of the interval, ``grade[k]`` and
  ``gear[k]`` (zero-order hold; the shipped R83 gear schedule is defined that way).

With this convention the distance is the trapezoidal integral of the speed
(:attr:`Cycle.distance_m`), and the kinetic energy change over the cycle is exactly the
sum of ``m * a_k * vmean_k * dt_k``.

Units are SI inside a :class:`Cycle` (s, m/s, rise/run); km/h appears only in the
properties whose names say so.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from .errors import CycleError

__all__ = ["Cycle", "CycleError", "KMH_PER_MPS", "STANDSTILL_SPEED_MPS"]

#: km/h per m/s.
KMH_PER_MPS = 3.6
#: Speeds at or below this value (m/s) count as standstill in :meth:`Cycle.stats`.
STANDSTILL_SPEED_MPS = 1e-3


def _readonly(a: np.ndarray) -> np.ndarray:
    a.setflags(write=False)
    return a


@dataclass(frozen=True, eq=False, repr=False)
class Cycle:
    """A drive cycle: vehicle speed (and optionally road grade and gear) over time.

    Instances are immutable: the dataclass is frozen and the arrays are copied and made
    read-only on construction.

    Parameters
    ----------
    name : str
        Name of the cycle, e.g. ``"NEDC"``.
    time_s : numpy.ndarray
        Sample times in s, strictly increasing, length N >= 2 (need not start at 0 or be
        uniform).
    speed_mps : numpy.ndarray
        Vehicle speed at the sample times in m/s, finite and >= 0, length N.
    grade : numpy.ndarray or None, optional
        Road grade at the sample times as rise/run (dimensionless, positive uphill),
        finite, length N. ``None`` means flat road.
    gear : numpy.ndarray or None, optional
        Prescribed gear at the sample times, integers >= 0, length N; 0 = neutral or
        clutch disengaged. Sample k holds the gear over ``[t_k, t_{k+1})``. ``None`` means
        no gear schedule.
    source : str, optional
        Free-text description of where the data comes from.

    Raises
    ------
    CycleError
        If the arrays have different lengths, fewer than 2 samples, time is not strictly
        increasing or not finite, speed is negative or not finite, grade is not finite, or
        gear is not a non-negative integer.
    """

    name: str
    time_s: np.ndarray
    speed_mps: np.ndarray
    grade: np.ndarray | None = None
    gear: np.ndarray | None = None
    source: str = ""

    def __post_init__(self) -> None:
        name = str(self.name)
        object.__setattr__(self, "name", name)
        object.__setattr__(self, "source", str(self.source))
        where = f"cycle {name!r}"
        t = self._as_float_1d(self.time_s, "time_s", where)
        v = self._as_float_1d(self.speed_mps, "speed_mps", where)
        n = len(t)
        if len(v) != n:
            raise CycleError(f"{where}: speed_mps has {len(v)} samples but time_s has {n} (lengths must match)")
        if n < 2:
            raise CycleError(f"{where}: {n} sample(s); at least 2 are needed")
        bad = np.flatnonzero(~np.isfinite(t))
        if bad.size:
            k = int(bad[0])
            raise CycleError(f"{where}: time_s[{k}] = {float(t[k])!r} s is not finite")
        dt = np.diff(t)
        bad = np.flatnonzero(dt <= 0)
        if bad.size:
            k = int(bad[0]) + 1
            raise CycleError(
                f"{where}: time_s[{k}] = {float(t[k])!r} s is not after time_s[{k - 1}] = {float(t[k - 1])!r} s "
                "(time must increase strictly)"
            )
        bad = np.flatnonzero(~np.isfinite(v))
        if bad.size:
            k = int(bad[0])
            raise CycleError(f"{where}: speed_mps[{k}] = {float(v[k])!r} m/s is not finite")
        bad = np.flatnonzero(v < 0)
        if bad.size:
            k = int(bad[0])
            raise CycleError(f"{where}: speed_mps[{k}] = {float(v[k])!r} m/s is negative (speed must be >= 0)")
        object.__setattr__(self, "time_s", _readonly(t))
        object.__setattr__(self, "speed_mps", _readonly(v))

        if self.grade is not None:
            g = self._as_float_1d(self.grade, "grade", where)
            if len(g) != n:
                raise CycleError(f"{where}: grade has {len(g)} samples but time_s has {n} (lengths must match)")
            bad = np.flatnonzero(~np.isfinite(g))
            if bad.size:
                k = int(bad[0])
                raise CycleError(f"{where}: grade[{k}] = {float(g[k])!r} is not finite")
            object.__setattr__(self, "grade", _readonly(g))

        if self.gear is not None:
            raw = np.asarray(self.gear)
            if raw.ndim != 1:
                raise CycleError(f"{where}: gear must be a 1-D array, got shape {raw.shape}")
            if len(raw) != n:
                raise CycleError(f"{where}: gear has {len(raw)} samples but time_s has {n} (lengths must match)")
            if raw.dtype.kind in "iu":
                gi = raw.astype(np.int64)
                ok = gi >= 0
            elif raw.dtype.kind in "fb":
                gf = raw.astype(float)
                ok = np.isfinite(gf) & (gf >= 0) & (gf == np.round(gf))
                gi = np.where(ok, gf, 0).astype(np.int64)
            else:
                raise CycleError(f"{where}: gear must be an integer array, got dtype {raw.dtype}")
            bad = np.flatnonzero(~ok)
            if bad.size:
                k = int(bad[0])
                raise CycleError(f"{where}: gear[{k}] = {raw[k].item()!r} is not an integer >= 0 (0 = neutral)")
            object.__setattr__(self, "gear", _readonly(gi.copy()))

    @staticmethod
    def _as_float_1d(x: Any, label: str, where: str) -> np.ndarray:
        try:
            a = np.array(x, dtype=float)  # always a copy
        except (TypeError, ValueError) as exc:
            raise CycleError(f"{where}: {label} is not numeric ({exc})") from None
        if a.ndim != 1:
            raise CycleError(f"{where}: {label} must be a 1-D array, got shape {a.shape}")
        return a

    # ------------------------------------------------------------------ dunder
    def __len__(self) -> int:
        """Number of samples N."""
        return len(self.time_s)

    def __repr__(self) -> str:
        extra = "".join(f", {f}" for f in ("grade", "gear") if getattr(self, f) is not None)
        return (
            f"Cycle(name={self.name!r}, samples={len(self)}, duration={self.duration_s:g} s, "
            f"distance={self.distance_km:.4f} km, max={self.max_speed_kmh:.2f} km/h{extra})"
        )

    def __eq__(self, other: object) -> bool:
        """Value equality: same name, source and arrays (element-wise, exactly)."""
        if not isinstance(other, Cycle):
            return NotImplemented

        def same(a: np.ndarray | None, b: np.ndarray | None) -> bool:
            return (a is None and b is None) or (a is not None and b is not None and np.array_equal(a, b))

        return (
            self.name == other.name
            and self.source == other.source
            and same(self.time_s, other.time_s)
            and same(self.speed_mps, other.speed_mps)
            and same(self.grade, other.grade)
            and same(self.gear, other.gear)
        )

    __hash__ = None  # type: ignore[assignment]  # mutable-looking arrays: not hashable

    # ------------------------------------------------------------------ per-interval quantities
    @property
    def n_steps(self) -> int:
        """Number of intervals, ``N - 1``.

        Returns
        -------
        int
        """
        return len(self.time_s) - 1

    @property
    def dt_s(self) -> np.ndarray:
        """Interval lengths ``t_{k+1} - t_k`` in s, length ``N - 1``.

        Returns
        -------
        numpy.ndarray
        """
        return np.diff(self.time_s)

    @property
    def acceleration_mps2(self) -> np.ndarray:
        """Forward-difference acceleration per interval in m/s², length ``N - 1``.

        ``a_k = (v_{k+1} - v_k) / (t_{k+1} - t_k)``.

        Returns
        -------
        numpy.ndarray
        """
        return np.diff(self.speed_mps) / self.dt_s

    @property
    def mean_speed_mps_per_step(self) -> np.ndarray:
        """Mean speed per interval ``(v_k + v_{k+1}) / 2`` in m/s, length ``N - 1``.

        Returns
        -------
        numpy.ndarray
        """
        v = self.speed_mps
        return 0.5 * (v[:-1] + v[1:])

    # ------------------------------------------------------------------ totals
    @property
    def duration_s(self) -> float:
        """Duration ``t_{N-1} - t_0`` in s.

        Returns
        -------
        float
        """
        return float(self.time_s[-1] - self.time_s[0])

    @property
    def distance_m(self) -> float:
        """Distance in m: sum of interval mean speed times interval length (trapezoidal rule).

        Returns
        -------
        float
        """
        return float(np.sum(self.mean_speed_mps_per_step * self.dt_s))

    @property
    def distance_km(self) -> float:
        """Distance in km (see :attr:`distance_m`).

        Returns
        -------
        float
        """
        return self.distance_m / 1000.0

    @property
    def max_speed_kmh(self) -> float:
        """Maximum sample speed in km/h.

        Returns
        -------
        float
        """
        return float(np.max(self.speed_mps)) * KMH_PER_MPS

    @property
    def mean_speed_kmh(self) -> float:
        """Mean speed over the whole cycle, distance / duration, in km/h (stops included).

        Returns
        -------
        float
        """
        return self.distance_m / self.duration_s * KMH_PER_MPS

    def stats(self) -> dict[str, float]:
        """Summary statistics of the cycle.

        Standstill means a speed <= :data:`STANDSTILL_SPEED_MPS`; an interval is idle
        when the speed at both of its ends is standstill.

        Returns
        -------
        dict of str to float
            ``duration [s]``; ``distance [km]``; ``max speed [km/h]``;
            ``mean speed [km/h]`` (distance / duration); ``mean moving speed [km/h]``
            (distance / time of the non-idle intervals; 0 if never moving);
            ``idle fraction [-]`` (time share of idle intervals);
            ``max acceleration [m/s2]`` (largest forward-difference acceleration, 0 if
            none is positive); ``max deceleration [m/s2]`` (largest deceleration as a
            **positive** number, 0 if the speed never falls); ``stops [-]`` (number of
            standstill periods entered after moving, a final stop included).
        """
        v = self.speed_mps
        dt = self.dt_s
        a = self.acceleration_mps2
        still = v <= STANDSTILL_SPEED_MPS
        idle = still[:-1] & still[1:]
        moving_time = float(np.sum(dt[~idle]))
        stops = int(np.sum(~still[:-1] & still[1:]))
        return {
            "duration [s]": self.duration_s,
            "distance [km]": self.distance_km,
            "max speed [km/h]": self.max_speed_kmh,
            "mean speed [km/h]": self.mean_speed_kmh,
            "mean moving speed [km/h]": (self.distance_m / moving_time * KMH_PER_MPS) if moving_time > 0 else 0.0,
            "idle fraction [-]": float(np.sum(dt[idle])) / self.duration_s,
            "max acceleration [m/s2]": max(float(np.max(a)), 0.0),
            "max deceleration [m/s2]": max(float(-np.min(a)), 0.0),
            "stops [-]": float(stops),
        }

    # ------------------------------------------------------------------ transforms
    def resample(self, dt_s: float) -> Cycle:
        """Resample onto a uniform time grid.

        The grid is ``t_0, t_0 + dt_s, t_0 + 2 dt_s, ...`` up to the end time; if the
        duration is not a multiple of ``dt_s`` the end time ``t_{N-1}`` is appended, so
        the last interval is shorter and the cycle keeps its duration. Speed and grade
        are interpolated linearly; the gear is held (zero-order hold): each new sample
        takes the gear of the original interval that contains it, i.e. the value at the
        start of that interval.

        Parameters
        ----------
        dt_s : float
            New sample interval in s, ``0 < dt_s <= duration_s``.

        Returns
        -------
        Cycle
            A new cycle with the same name and a source noting the resampling.

        Raises
        ------
        CycleError
            If ``dt_s`` is not finite, <= 0 or > :attr:`duration_s`.
        """
        dt = float(dt_s)
        if not np.isfinite(dt) or dt <= 0:
            raise CycleError(f"cycle {self.name!r}: resample step dt_s = {dt_s!r} s must be > 0")
        if dt > self.duration_s:
            raise CycleError(
                f"cycle {self.name!r}: resample step dt_s = {dt_s!r} s is longer than the duration "
                f"{self.duration_s:g} s"
            )
        t0, t1 = float(self.time_s[0]), float(self.time_s[-1])
        n = int(np.floor(self.duration_s / dt + 1e-9))
        t = t0 + dt * np.arange(n + 1)
        if t1 - t[-1] > 1e-9 * max(dt, 1.0):
            t = np.append(t, t1)
        else:
            t[-1] = t1
        v = np.interp(t, self.time_s, self.speed_mps)
        g = None if self.grade is None else np.interp(t, self.time_s, self.grade)
        gear = None
        if self.gear is not None:
            k = np.searchsorted(self.time_s, t, side="right") - 1
            gear = self.gear[np.clip(k, 0, len(self) - 1)]
        src = f"{self.source} (resampled to dt = {dt:g} s)" if self.source else f"resampled to dt = {dt:g} s"
        return Cycle(self.name, t, v, grade=g, gear=gear, source=src)

    def to_frame(self) -> Any:
        """The cycle as a :class:`pandas.DataFrame`.

        Returns
        -------
        pandas.DataFrame
            Columns ``time [s]``, ``speed [m/s]``, ``speed [km/h]``, and ``grade [-]``
            (rise/run) and ``gear [-]`` where present.
        """
        import pandas as pd

        data: dict[str, np.ndarray] = {
            "time [s]": np.array(self.time_s),
            "speed [m/s]": np.array(self.speed_mps),
            "speed [km/h]": self.speed_mps * KMH_PER_MPS,
        }
        if self.grade is not None:
            data["grade [-]"] = np.array(self.grade)
        if self.gear is not None:
            data["gear [-]"] = np.array(self.gear)
        return pd.DataFrame(data)
