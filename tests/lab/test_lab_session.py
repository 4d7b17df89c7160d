"""The lab's state and figures, without a browser: parameters as overrides (checked as
overrides), uploads, runs in the background, the comparison with DP, and the component
figures against the components' own data."""
import base64
import socket
import time
import xml.etree.ElementTree as ET

import numpy as np
import pytest

import ems
import models
from ems.lab import check_port, figures
from ems.lab.session import Lab, decode_upload, overrides_for, parameter_values
from ems.lab.sketch import topology_svg


def _wait(job, timeout=120.0):
    t0 = time.perf_counter()
    while not job.done:
        assert time.perf_counter() - t0 < timeout, f"job {job.what} still running after {timeout} s"
        time.sleep(0.01)
    return job


# -- parameters ---------------------------------------------------------------------------------
def test_parameters_become_overrides_relative_to_the_shipped_file():
    prius = models.load_vehicle("prius")
    assert overrides_for(prius, parameter_values(prius)) == {}
    ov = overrides_for(prius, {**parameter_values(prius), "mass_kg": 1500.0, "engine_scale": 1.2,
                               "battery_modules": 30, "final_drive": 4.1})
    assert ov == {"chassis.mass_kg": 1500.0, "engine.power_scale": 1.2, "battery.n_series": 30,
                  "drivetrain.final_drive_ratio": 4.1}
    v = models.load_vehicle("prius", ov)
    assert v.engine.max_power_W == pytest.approx(1.2 * prius.engine.max_power_W, rel=1e-9)
    assert v.battery.nominal_voltage_V == pytest.approx(30 / 40 * prius.battery.nominal_voltage_V, rel=1e-9)
    # the reference car's engine is sized by target power: the scale multiplies it
    ref = models.load_vehicle("reference_car")
    assert overrides_for(ref, {"engine_scale": 0.5}) == {"engine.target_power_kW": 55.0}
    # the Insight's motor is already a scaled map: the lab's scale multiplies the file's
    ins = models.load_vehicle("insight")
    assert overrides_for(ins, {"motor_scale": 2.0}) == {"motor.torque_scale": pytest.approx(0.32)}
    # a series HEV has a reduction gear, not a final drive
    assert overrides_for(models.load_vehicle("series_hev"), {"final_drive": 4.0}) == {"drivetrain.reduction_ratio": 4.0}


def test_parameters_a_vehicle_does_not_have_are_none():
    assert parameter_values(models.load_vehicle("reference_car"))["motor_scale"] is None
    assert parameter_values(models.load_vehicle("reference_car"))["battery_modules"] is None
    assert parameter_values(models.load_vehicle("series_hev"))["battery_modules"] is None  # a table battery


def test_an_impossible_parameter_gets_the_override_message():
    prius = models.load_vehicle("prius")
    ov = overrides_for(prius, {"mass_kg": -5.0})
    with pytest.raises(ValueError) as lab_error:
        Lab().vehicle("prius", ov)
    with pytest.raises(ValueError) as cli_error:
        models.load_vehicle("prius", overrides={"chassis.mass_kg": -5.0})
    assert str(lab_error.value) == str(cli_error.value)
    assert "chassis.mass_kg" in str(lab_error.value) and "-5" in str(lab_error.value)
    with pytest.raises(ValueError, match="whole number"):
        overrides_for(prius, {"battery_modules": 30.5})


# -- uploads ------------------------------------------------------------------------------------
def _data_url(text: str) -> str:
    return "data:text/plain;base64," + base64.b64encode(text.encode()).decode()


def test_uploads_are_checked_by_name_and_content(tmp_path):
    with pytest.raises(ValueError, match=r"upload 'speeds\.txt': expected a \.csv file"):
        decode_upload(_data_url("t,v\n"), "speeds.txt", (".csv",))
    with pytest.raises(ValueError, match="cannot read"):
        decode_upload("data:text/csv;base64,@@@", "bad.csv", (".csv",))
    lab = Lab(upload_dir=tmp_path)
    path = lab.upload(_data_url("this is no drive cycle\n"), "bad.csv", (".csv",))
    with pytest.raises(ValueError) as e:
        lab.cycle(path)
    assert "'bad.csv'" in str(e.value) and path not in str(e.value)  # named as the user named it
    assert not list(tmp_path.glob("*.part")), "an upload is written atomically"
    good = "time [s],speed [km/h]\n" + "\n".join(f"{t},{min(t, 20 - t) * 3.0 if t <= 20 else 0.0}" for t in range(31))
    c = lab.cycle(lab.upload(_data_url(good), "ramp.csv", (".csv",)))
    assert c.duration_s == 30.0
    assert np.max(c.speed_mps) * 3.6 == pytest.approx(30.0)


def test_an_uploaded_vehicle_file_is_loaded_and_checked_as_a_file(tmp_path):
    from pathlib import Path

    text = (Path(models.__file__).parent / "data" / "vehicles" / "prius.toml").read_text()
    mine = text.replace('name = "prius"', 'name = "my_prius"').replace("mass_kg = 1368.0", "mass_kg = 1500.0")
    lab = Lab(upload_dir=tmp_path)
    v = lab.vehicle(lab.upload(_data_url(mine), "my_prius.toml", (".toml",)))
    assert (v.name, v.chassis.mass_kg, v.topology) == ("my_prius", 1500.0, "power_split")
    bad = mine.replace("mass_kg = 1500.0", "mass_kg = 'heavy'")
    with pytest.raises(ValueError, match="chassis.mass_kg = 'heavy' must be a finite number"):
        lab.vehicle(lab.upload(_data_url(bad), "bad_prius.toml", (".toml",)))


# -- runs ---------------------------------------------------------------------------------------
def test_bad_input_is_refused_before_any_job_starts():
    lab = Lab()
    with pytest.raises(ValueError, match="equivalence_factor"):
        lab.start("prius", {}, "ECE", "ecms", {"equivalence_factor": -1.0})
    with pytest.raises(ValueError, match="soc_init"):
        lab.start("prius", {}, "ECE", "ecms", {}, soc_init=0.95)
    with pytest.raises(ValueError, match="NOPE"):
        lab.start("prius", {}, "NOPE", "ecms", {})
    with pytest.raises(ValueError, match="unknown strategy|no strategy|nope"):
        lab.start("prius", {}, "ECE", "nope", {})
    assert lab.jobs == {} and not lab.runs


@pytest.mark.slow
def test_runs_in_the_background_are_kept_and_compared_with_dp():
    lab = Lab()
    jobs = [lab.start("prius", {}, "ECE", "thermostat", {}),
            lab.start("prius", {}, "ECE", "dp", {"soc_points": 101, "control_points": 41}),
            lab.start("prius", {}, "NEDC", "dp", {"soc_points": 101, "control_points": 41}),
            lab.start("prius", {"chassis.mass_kg": 1500.0}, "ECE", "ecms", {"equivalence_factor": 2.5},
                      validate=True)]
    for j in jobs:
        assert _wait(j).error is None, j.error
        assert j.progress() == 1.0
    runs = [lab.runs[j.run_id] for j in jobs]
    therm, dp_ece, dp_nedc, heavy = runs
    # the same numbers as the strategy solved directly
    direct = ems.strategy("thermostat").solve(ems.Problem(vehicle="prius", cycle="ECE"))
    assert therm.kpis()["fuel [L/100km]"] == pytest.approx(direct.fuel_l_per_100km, rel=1e-12)
    table = lab.compare_table([r.id for r in runs]).set_index("run")
    fc = {r.label: r.summary["fuel_soc_corrected [L/100km]"] for r in runs}
    # the thermostat is compared with DP on the same cycle, not with DP on the NEDC
    assert table.loc[therm.label, "above DP [%]"] == pytest.approx(
        100 * (fc[therm.label] - fc[dp_ece.label]) / fc[dp_ece.label], rel=1e-12)
    assert table.loc[dp_nedc.label, "above DP [%]"] == 0.0
    # another vehicle (overrides) has no DP run to compare with
    assert np.isnan(table.loc[heavy.label, "above DP [%]"])
    # a run downloads its backward time series, a validated one its forward one too
    assert heavy.download().equals(heavy.timeseries)
    fwd = heavy.download("forward")
    # both cover the whole cycle: the backward run at its 1 s steps, the forward one at 0.1 s
    assert fwd["time [s]"].iloc[-1] == pytest.approx(heavy.timeseries["time [s]"].iloc[-1] + 0.9)
    assert "reference_speed [m/s]" in fwd and "soc [-]" in fwd
    assert np.isfinite(heavy.kpis()["forward speed error max [km/h]"])
    with pytest.raises(ValueError, match="no forward run"):
        therm.download("forward")


@pytest.mark.slow
def test_energy_flow_bars_close_and_screens_have_units():
    lab = Lab()
    run = lab.runs[_wait(lab.start("parallel_hev", {}, "ECE", "ecms", {"equivalence_factor": 2.5})).run_id]
    fig = figures.energy_flows([run])
    total = {}
    for tr in fig.data:
        for x, y in zip(tr.x, tr.y):
            total[y] = total.get(y, 0.0) + x
    ins, outs = [v for k, v in total.items() if k.endswith(" in")], [v for k, v in total.items() if k.endswith(" out")]
    # the energy books close: what went in is what came out (relative residual of the books)
    assert ins[0] == pytest.approx(outs[0], rel=1e-6)
    fuel_kJ = run.result.energy()["fuel_power_J"] / 1e3
    assert next(tr for tr in fig.data if tr.name == "fuel").x[0] == pytest.approx(fuel_kJ)
    screens = figures.run_screens([run])
    titles = [a.text for a in screens.layout.annotations]
    assert titles == ["speed [km/h]", "SOC [-]", "cumulative fuel [g]", "power split [kW]"]
    assert screens.layout.xaxis4.title.text == "time [s]"


# -- component figures against the components' data ---------------------------------------------
@pytest.mark.parametrize("name", models.vehicle_names())
def test_component_figures_stay_inside_their_data(name):
    v = models.load_vehicle(name)
    fig = figures.bsfc_map(v.engine)
    z = np.asarray(fig.data[0].z, float)
    w = np.asarray(fig.data[0].x, float) / figures.RPM
    t = np.asarray(fig.data[0].y, float)
    W, T = np.meshgrid(w, t)
    eta = np.where(T <= v.engine.max_torque(W), v.engine.efficiency(W, T), np.nan)
    # BSFC [g/kWh] = 3.6e6 / (LHV [J/g] * efficiency): the map's best point in the figure
    assert np.nanmin(z) == pytest.approx(3.6e6 / (v.engine.lhv_J_per_g * np.nanmax(eta)), rel=1e-6)
    for part in (v.motor, v.generator):
        if part is None:
            continue
        m = figures.machine_map(part, "machine")
        # interpolation never exceeds the best measured point of the map
        assert np.nanmax(np.asarray(m.data[0].z, float)) <= np.max(part.efficiency_map.z) + 1e-12
    if v.battery is not None:
        b = v.battery
        fb = figures.battery_curves(b)
        soc = np.asarray(fb.data[0].x, float)
        ocv = np.asarray(fb.data[0].y, float)
        inside = (soc >= b.soc_min) & (soc <= b.soc_max)
        # inside its SOC window the pack's open-circuit voltage lies in its voltage window
        assert np.all((ocv[inside] >= b.min_voltage_V) & (ocv[inside] <= b.max_voltage_V))


@pytest.mark.parametrize("name", models.vehicle_names())
def test_topology_sketch_shows_the_vehicles_parts(name):
    v = models.load_vehicle(name)
    svg = ET.fromstring(topology_svg(v))
    labels = {t.text for t in svg.iter("{http://www.w3.org/2000/svg}text")}
    assert any("engine" == s for s in labels)
    assert ("battery" in labels) == (v.battery is not None)
    assert any(s and s.startswith("generator") for s in labels) == (v.generator is not None)
    assert any(s and s.startswith("motor") for s in labels) == (v.motor is not None)


def test_a_busy_port_is_refused_with_its_number():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        port = s.getsockname()[1]
        with pytest.raises(ValueError, match=f"--port {port}: cannot listen"):
            check_port("127.0.0.1", port)
    with pytest.raises(ValueError, match="--port 70000"):
        check_port("127.0.0.1", 70000)
    assert check_port("127.0.0.1", 0) > 0


def test_the_cli_has_the_lab():
    from ems.cli import build_parser

    args = build_parser().parse_args(["lab", "--port", "8123", "--no-browser"])
    assert (args.port, args.no_browser, args.host) == (8123, True, "127.0.0.1")


def _controls(component, found=None):
    """The settings controls of a Dash layout: ``{type: [(id, value), ...]}``."""
    found = {"set-slider": [], "set-auto": [], "set-bool": [], "set-text": []} if found is None else found
    cid = getattr(component, "id", None)
    if isinstance(cid, dict) and cid.get("type") in found:
        found[cid["type"]].append((cid, component.value))
    children = getattr(component, "children", None)
    for c in children if isinstance(children, (list, tuple)) else [children] if children is not None else []:
        if hasattr(c, "to_plotly_json"):
            _controls(c, found)
    return found


@pytest.mark.parametrize("name", ems.strategy_names())
def test_a_settings_panel_left_alone_asks_for_the_defaults(name):
    from dash import html

    from ems.lab.app import SLIDERS, _read_settings, _settings_panel

    def read(preset):
        found = _controls(html.Div(_settings_panel(name, preset)))
        args = [x for kind in ("set-slider", "set-auto", "set-bool", "set-text")
                for x in ([i for i, _ in found[kind]], [v for _, v in found[kind]])]
        return found, _read_settings(name, *args)

    found, got = read(None)
    assert got == {}
    # every setting has its control
    keys = {i["key"] for kind in found.values() for i, _ in kind}
    assert keys == set(ems.strategy_class(name).defaults)
    # a preset shows its value, and is read back as the setting
    sliders = [i["key"] for i, _ in found["set-slider"]]
    if sliders:
        k = sliders[0]
        lo, hi, step, _ = SLIDERS[k]
        value = lo + step * round((hi - lo) / step / 3)
        assert read({k: value})[1] == {k: pytest.approx(value)}


@pytest.mark.slow
def test_the_electric_button_is_part_of_a_run_and_of_its_comparison():
    lab = Lab()
    with pytest.raises(ValueError, match="start < end"):
        lab.start("prius", {}, "ECE", "thermostat", {}, electric=(100.0, 50.0))
    assert lab.jobs == {}
    dp = {"soc_points": 201, "control_points": 41}
    jobs = [lab.start("prius", {}, "ECE", "dp", dp), lab.start("prius", {}, "ECE", "dp", dp, electric=(40.0, 120.0)),
            lab.start("prius", {}, "ECE", "ecms", {}, electric=(40.0, 120.0))]
    for j in jobs:
        assert _wait(j).error is None, j.error
    runs = [lab.runs[j.run_id] for j in jobs]
    assert [r.electric for r in runs] == [None, (40.0, 120.0), (40.0, 120.0)]
    assert "electric button 40-120 s" in runs[2].label
    table = lab.compare_table([r.id for r in runs]).set_index("run")
    fc = [r.summary["fuel_soc_corrected [L/100km]"] for r in runs]
    # ECMS with the button is compared with DP with the button, not with DP without it
    assert table.loc[runs[2].label, "above DP [%]"] == pytest.approx(100 * (fc[2] - fc[1]) / fc[1], rel=1e-12)
    assert fc[1] >= fc[0] * (1 - 2e-3)  # the button is a constraint: it cannot save fuel
