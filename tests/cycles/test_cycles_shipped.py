"""Shipped cycles against regulatory / published values (UN ECE R83, UN GTR 15, US EPA)."""

from __future__ import annotations

import hashlib
import re

import numpy as np
import pytest

import cycles

# name: (duration s, distance km, distance tolerance km, max speed km/h)
REFERENCE = {
    "NEDC": (1180, 11.01, 0.01, 120.0),
    # R83: 1.013 km theoretical per elementary urban cycle. The R83 breakpoints give
    # exactly 3652.5 km/h*s = 1.01458 km; ADVISOR's 0.994 km trace skips the gear-change holds.
    "ECE": (195, 1.013, 0.005, 50.0),
    "EUDC": (400, 6.955, 0.001, 120.0),
    "WLTC1": (1611, 11.43, 0.05, 64.4),
    "WLTC2": (1800, 22.65, 0.01, 123.1),
    "WLTC3a": (1800, 23.19, 0.01, 131.3),
    "WLTC3b": (1800, 23.27, 0.02, 131.3),
    "UDDS": (1369, 11.99, 0.01, 91.25),
    "HWFET": (765, 16.51, 0.01, 96.4),
    "US06": (600, 12.89, 0.01, 129.2),
    "FTP75": (1874, 17.77, 0.02, 91.25),
}


@pytest.fixture(scope="module")
def loaded() -> dict[str, cycles.Cycle]:
    return {n: cycles.load(n) for n in cycles.names()}


def test_names_are_the_shipped_files() -> None:
    assert cycles.names() == list(REFERENCE)
    files = sorted(p.stem for p in cycles.DATA_DIR.glob("*.csv"))
    assert files == sorted(REFERENCE)


@pytest.mark.parametrize("name", list(REFERENCE))
def test_reference_values(loaded: dict[str, cycles.Cycle], name: str) -> None:
    dur, km, tol, vmax = REFERENCE[name]
    c = loaded[name]
    assert c.name == name
    assert c.duration_s == dur
    assert len(c) == dur + 1
    np.testing.assert_array_equal(c.dt_s, 1.0)
    assert c.time_s[0] == 0.0
    assert abs(c.distance_km - km) <= tol
    assert c.max_speed_kmh == pytest.approx(vmax, abs=0.05)
    assert c.speed_mps[0] == 0.0 and c.speed_mps[-1] == 0.0


def test_ece_distance_is_exact_r83_value(loaded: dict[str, cycles.Cycle]) -> None:
    assert loaded["ECE"].distance_km == pytest.approx(3652.5 / 3600, abs=1e-4)


def test_wltc1_is_low_medium_low(loaded: dict[str, cycles.Cycle]) -> None:
    c = loaded["WLTC1"]
    v = c.speed_mps
    np.testing.assert_array_equal(v[1023:1612], v[1:590])  # repeated Low1
    low = cycles.Cycle("low", c.time_s[:590], v[:590])
    med = cycles.Cycle("med", c.time_s[589:1023], v[589:1023])
    assert c.distance_km == pytest.approx(2 * low.distance_km + med.distance_km, abs=1e-12)
    assert c.distance_km == pytest.approx(11.4, abs=0.05)  # GTR 15


def test_ftp75_is_udds_plus_hot_start(loaded: dict[str, cycles.Cycle]) -> None:
    u, f = loaded["UDDS"], loaded["FTP75"]
    np.testing.assert_array_equal(f.speed_mps[:1370], u.speed_mps)
    np.testing.assert_array_equal(f.speed_mps[1370:], u.speed_mps[1:506])
    bag1 = cycles.Cycle("bag1", u.time_s[:506], u.speed_mps[:506])
    assert f.distance_km == pytest.approx(u.distance_km + bag1.distance_km, abs=1e-12)


def test_nedc_is_4_ece_plus_eudc(loaded: dict[str, cycles.Cycle]) -> None:
    nedc, ece, eudc = loaded["NEDC"], loaded["ECE"], loaded["EUDC"]
    assert nedc.distance_km == pytest.approx(4 * ece.distance_km + eudc.distance_km, abs=1e-9)
    for k in range(4):
        np.testing.assert_array_equal(nedc.speed_mps[195 * k: 195 * k + 196], ece.speed_mps)
        np.testing.assert_array_equal(nedc.gear[195 * k: 195 * k + 195], ece.gear[:-1])
    np.testing.assert_array_equal(nedc.speed_mps[780:], eudc.speed_mps)
    np.testing.assert_array_equal(nedc.gear[780:], eudc.gear)


def test_nedc_gear_schedule(loaded: dict[str, cycles.Cycle]) -> None:
    c = loaded["NEDC"]
    assert c.gear is not None and len(c.gear) == 1181
    counts = np.bincount(c.gear, minlength=6)
    assert counts.tolist() == [365, 101, 221, 172, 99, 223]
    v = c.speed_mps
    idle = (v[:-1] == 0) & (v[1:] == 0)
    assert np.all(c.gear[:-1][idle] == 0)
    assert c.gear[-1] == 0
    # forward-difference convention: accelerating from standstill at t = 11 s in 1st
    assert v[11] == 0 and v[12] > 0 and c.gear[11] == 1
    # every interval with a positive acceleration has a gear engaged
    assert np.all(c.gear[:-1][c.acceleration_mps2 > 0] > 0)
    for name in ("ECE", "EUDC"):
        assert loaded[name].gear is not None
    for name in ("WLTC3b", "UDDS"):
        assert loaded[name].gear is None


def test_provenance_lists_every_file_with_its_sha() -> None:
    text = (cycles.DATA_DIR / "PROVENANCE.md").read_text(encoding="utf-8")
    for name in cycles.names():
        sha = hashlib.sha256((cycles.DATA_DIR / f"{name}.csv").read_bytes()).hexdigest()[:12]
        assert re.search(rf"\| `{name}\.csv` \|.*`{sha}` \|", text), name
