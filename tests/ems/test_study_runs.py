"""Studies that scale (ems.study with ems.executor, ems.runstore, ems.sweep): sizing sweeps
checked before anything runs, run identities, resume after a SIGKILL, the same results in
this process and on a two-worker Dask cluster, failed runs recorded, the Parquet outputs."""
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

import ems
import models
from ems import executor, runstore, study, sweep
from ems.cli import main

ROOT = Path(__file__).resolve().parents[2]

BASE = """title = "t"
vehicles = ["prius"]
cycles = ["ECE"]
[[strategies]]
name = "thermostat"
"""


# -- sweeps ----------------------------------------------------------------------------------

@pytest.mark.parametrize("table, words", [
    ('"battery.n_seris" = [30, 40]', ["[vehicle_sweep]", "design 'n_seris=30'", "unknown field 'n_seris'",
                                      "did you mean 'n_series'"]),
    ('"battery.n_series" = [30, 40.5]', ["design 'n_series=40.5'", "whole numbers"]),
    ('"motor.torque_scale" = [1.0, -1.0]', ["design 'torque_scale=-1'", "torque_scale", "> 0"]),
    ('"battery.n_series" = []', ["battery.n_series = []", "non-empty list"]),
    ('"battery.n_series" = 40', ["battery.n_series = 40", "non-empty list"]),
    ('mode = "zip"\n"battery.n_series" = [30, 40]\n"motor.torque_scale" = [1.0]',
     ["mode = \"zip\"", "lengths differ", "'battery.n_series': 2", "'motor.torque_scale': 1"]),
    ('mode = "lhs"\n"battery.n_series" = [30, 40]', ["needs samples", "got None"]),
    ('mode = "lhs"\nsamples = 4\n"battery.n_series" = [40, 30]', ["range [low, high]", "low < high"]),
    ('mode = "lsh"\n"battery.n_series" = [30]', ["mode = 'lsh'", "did you mean 'lhs'"]),
    ('samples = 3\n"battery.n_series" = [30]', ["samples is for mode = \"lhs\" only"]),
    ('"battery.n_series" = [30, 30]', ["same design twice"]),
    ('mode = "product"', ["sweeps nothing"]),
    ('n_series = [30]', ["'n_series' is not a 'section.field' path"]),
])
def test_a_bad_sweep_is_named_before_anything_runs(tmp_path, table, words, study_file):
    f = study_file(BASE + "[vehicle_sweep]\n" + table + "\n")
    with pytest.raises(study.StudyError) as e:
        study.run(f, tmp_path / "out")
    for w in words:
        assert w in str(e.value), (w, str(e.value))
    assert not (tmp_path / "out").exists()


def test_product_and_zip_designs_and_the_mass_that_follows_the_components(study_file):
    f = study_file(BASE + '[vehicle_sweep]\nbattery.n_series = [30, 40]\n"motor.torque_scale" = [1.0, 1.2]\n')
    s = study.load(f)  # an unquoted dotted key (a TOML table) is read as the path too
    runs = s.runs()
    assert [r.design for r in runs] == ["n_series=30 torque_scale=1", "n_series=30 torque_scale=1.2",
                                        "n_series=40 torque_scale=1", "n_series=40 torque_scale=1.2"]
    base = models.load_vehicle("prius")
    # hand: 10 modules fewer at 0.998 kg (ESS_NIMH6), MG2 56.75 kg x 0.2 more (MC_PRIUS_JPN)
    assert runs[1].overrides["chassis.mass_kg"] == pytest.approx(base.chassis.mass_kg - 10 * 0.998 + 0.2 * 56.75)
    assert runs[2].overrides["chassis.mass_kg"] == pytest.approx(base.chassis.mass_kg)
    z = study.load(study_file(BASE + '[vehicle_sweep]\nmode = "zip"\nmass_follows_components = false\n'
                                          '"battery.n_series" = [30, 40]\n"motor.torque_scale" = [1.0, 1.2]\n'))
    assert [r.overrides for r in z.runs()] == [{"battery.n_series": 30, "motor.torque_scale": 1.0},
                                               {"battery.n_series": 40, "motor.torque_scale": 1.2}]


def test_latin_hypercube_designs_fill_each_stratum_once(study_file):
    text = (BASE + '[vehicle_sweep]\nmode = "lhs"\nsamples = 8\nseed = 3\n"battery.n_series" = [20, 60]\n'
            '"motor.torque_scale" = [0.6, 1.4]\n')
    s = study.load(study_file(text))
    vals = [r.overrides for r in s.runs()]
    assert len(vals) == 8
    n = np.array([v["battery.n_series"] for v in vals])
    k = np.array([v["motor.torque_scale"] for v in vals])
    assert n.dtype.kind == "i" and n.min() >= 20 and n.max() <= 60  # whole modules from a whole range
    # the Latin hypercube's defining property: one sample in each of the 8 equal strata
    assert sorted(np.floor((k - 0.6) / 0.8 * 8).astype(int)) == list(range(8))
    assert [r.overrides for r in study.load(study_file(text, "again.toml")).runs()] == vals  # the seed


def test_pareto_front_against_brute_force():
    rng = np.random.default_rng(1)
    cost, size = rng.random(60), rng.random(60)
    cost[5], size[5] = cost[4], size[4]  # a tie is kept
    keep = sweep.pareto_front(cost, size)
    for i in range(60):
        dominated = any(cost[j] <= cost[i] and size[j] <= size[i] and (cost[j] < cost[i] or size[j] < size[i])
                        for j in range(60))
        assert keep[i] == (not dominated)
    assert keep[4] == keep[5]


# -- identity and storage --------------------------------------------------------------------

def test_a_list_override_has_an_identity_too(study_file):
    s = study.load(study_file('overrides = {"drivetrain.gear_ratios" = [3.4, 1.8, 1.1, 0.86, 0.71]}\n'
                                   + BASE.replace('"prius"', '"insight"')))
    spec = s.spec(s.runs()[0])
    assert spec["vehicle_data"]["drivetrain"]["gear_ratios"] == [3.4, 1.8, 1.1, 0.86, 0.71]
    assert len(runstore.run_id(spec)) == 20


def test_a_run_identity_follows_its_specification(study_file):
    s = study.load(study_file(BASE.replace('name = "thermostat"', 'name = "ecms"\nsweep = {equivalence_factor '
                                                                       '= [2.5, 2.6]}')))
    a, b = (s.spec(r) for r in s.runs())
    assert runstore.run_id(a) != runstore.run_id(b)  # another setting
    assert runstore.run_id(a) == runstore.run_id(dict(reversed(list(a.items()))))  # order does not matter
    heavier = study.load(study_file('overrides = {"chassis.mass_kg" = 1400.0}\n' + BASE, "h.toml"))
    c = heavier.spec(heavier.runs()[0])
    base = study.load(study_file(BASE, "b.toml"))
    d = base.spec(base.runs()[0])
    assert c["vehicle_data"]["chassis"]["mass_kg"] == 1400.0 and d["vehicle_data"]["chassis"]["mass_kg"] == 1368.0
    assert runstore.run_id(c) != runstore.run_id(d)


def test_atomic_write_leaves_the_old_file_when_the_writer_fails(tmp_path):
    f = tmp_path / "x.csv"
    f.write_text("old")

    def broken(path):
        path.write_text("half")
        raise OSError("disk full")

    with pytest.raises(OSError):
        runstore.atomic_write(f, broken)
    assert f.read_text() == "old" and [p.name for p in tmp_path.iterdir()] == ["x.csv"]


def test_execute_records_a_run_that_raises():
    task = {"id": "x", "vehicle": "prius", "overrides": {}, "cycle": "ECE", "problem": {"soc_init": 0.6},
            "strategy": "ecms", "settings": {"equivalence_factor": "two"}, "validate": False, "forward": {},
            "timeseries": True}
    out = executor.execute(task)
    assert out["row"]["status"] == "error" and "equivalence_factor" in out["row"]["message"] and not out["series"]


SMALL = """title = "small"
vehicles = ["prius", "insight"]
cycles = ["ECE"]
validate = true
[[strategies]]
name = "dp"
settings = {soc_points = 201, control_points = 21}
[[strategies]]
name = "ecms"
"""

_VOLATILE = ("computation_time [s]", "forward_time [s]", "reused")


def _same_results(a: pd.DataFrame, b: pd.DataFrame):
    cols = [c for c in a if c not in _VOLATILE]
    pd.testing.assert_frame_equal(a[cols].reset_index(drop=True), b[cols].reset_index(drop=True), check_exact=True)


@pytest.mark.slow
def test_two_dask_workers_and_an_existing_cluster_give_the_results_of_one_process(tmp_path, study_file):
    f = study_file(SMALL)
    one, _ = study.run(f, tmp_path / "one", workers=1)
    two, _ = study.run(f, tmp_path / "two", workers=2)
    _same_results(one, two)
    for name in one["timeseries"].str.split(";").explode():
        pd.testing.assert_frame_equal(pd.read_parquet(tmp_path / "one" / "timeseries" / name),
                                      pd.read_parquet(tmp_path / "two" / "timeseries" / name), check_exact=True)
    from distributed import LocalCluster  # a cluster started elsewhere, given by its address

    with LocalCluster(n_workers=1, threads_per_worker=1, dashboard_address=None) as cluster:
        there, _ = study.run(f, tmp_path / "there", scheduler=cluster.scheduler_address)
    _same_results(one, there)


@pytest.mark.slow
def test_parquet_outputs_and_a_changed_study_computes_only_its_new_runs(tmp_path, study_file):
    f = study_file(SMALL)
    out = tmp_path / "out"
    df, report = study.run(f, out)
    assert df.attrs["computed"] == 4 and not df["reused"].any()
    p = pd.read_parquet(out / "results.parquet")
    assert len(p) == 4 and {"vehicle", "cycle", "strategy", "status", "fuel [L/100km]", "fuel_soc_corrected [L/100km]",
                            "vehicle_mass [kg]", "battery_capacity [kWh]", "forward_passed", "run_id", "settings",
                            "overrides", "version", "code", "vehicle_data", "timeseries"} <= set(p)
    assert p["fuel [L/100km]"].dtype.kind == "f" and p["forward_passed"].dtype == "boolean"
    assert json.loads(p["vehicle_data"].iloc[0])["name"] == "prius"
    assert json.loads(p["settings"].iloc[0]) == {"soc_points": 201, "control_points": 21}
    assert json.loads(p["problem"].iloc[0]) == {"soc_init": 0.6} and p["cycle_source"].iloc[0] == "ECE"
    assert p["version"].iloc[0] == ems.__version__ and len(p["cycle_data"].iloc[0]) == 16
    module = pd.read_csv(ROOT / "models" / "data" / "maps" / "ESS_NIMH6_module.csv", comment="#")
    v_half = np.interp(0.5, module["soc [-]"], module["ocv [V]"])  # hand: 40 modules x 6.0 Ah x V_oc(0.5)
    assert p["battery_capacity [kWh]"].iloc[0] == pytest.approx(40 * 6.0 * v_half / 1e3, rel=1e-12)
    ts = pd.read_parquet(out / "timeseries" / p["timeseries"].iloc[0].split(";")[0])
    assert len(ts) > 100 and "soc [-]" in ts
    csv = pd.read_csv(out / "results.csv")
    assert list(csv["fuel [g]"]) == list(df["fuel [g]"])
    # a changed study (one more setting) computes its new runs only and keeps the rest
    study_file(SMALL + "sweep = {equivalence_factor = [2.5, 2.7]}\n")
    again, _ = study.run(f, out)
    assert again.attrs["computed"] == 4 and len(again) == 6
    assert list(again["reused"]) == [True, False, False, True, False, False]
    assert "2 of 6 runs reused" in (out / "report.html").read_text()
    assert not list(out.glob(runstore.TMP_PREFIX + "*"))


KILL = """title = "killed"
vehicles = ["prius"]
cycles = ["NEDC"]
timeseries = true
[[strategies]]
name = "dp"
sweep = {soc_points = [201, 251, 301, 351, 401, 451, 501, 551]}
"""


@pytest.mark.slow
def test_a_study_killed_midway_resumes_to_the_results_of_an_uninterrupted_one(tmp_path, study_file):
    f = study_file(KILL)
    out = tmp_path / "out"
    proc = subprocess.Popen([sys.executable, "-m", "ems.cli", "study", str(f), "--out", str(out), "--workers", "1",
                             "--quiet"], cwd=ROOT, start_new_session=True, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)
    t0 = time.monotonic()
    while len(list((out / "runs").glob("*.json"))) < 3 and time.monotonic() - t0 < 240 and proc.poll() is None:
        time.sleep(0.01)
    os.killpg(proc.pid, signal.SIGKILL)  # the whole process group, mid-run
    proc.wait()
    done = list((out / "runs").glob("*.json"))
    assert 3 <= len(done) < 8, "the study finished before it could be killed"
    assert not (out / "report.html").exists() and not (out / "results.parquet").exists()
    for r in done:  # every file that is there is complete
        rec = json.loads(r.read_text())
        for name in rec["timeseries"]:
            assert len(pd.read_parquet(out / "timeseries" / name)) > 100
    for ts in (out / "timeseries").glob("[!.]*"):  # a run killed while writing left at most a hidden temporary file
        assert len(pd.read_parquet(ts)) > 100
    resumed, _ = study.run(f, out)
    assert resumed.attrs["computed"] == 8 - len(done) and int(resumed["reused"].sum()) == len(done)
    fresh, _ = study.run(f, tmp_path / "fresh")
    _same_results(resumed, fresh)
    assert not list(out.glob(runstore.TMP_PREFIX + "*")) and not list((out / "timeseries").glob(".*"))


def test_cli_workers_must_be_a_whole_number(capsys, study_file):
    f = study_file(BASE)
    with pytest.raises(SystemExit) as e:
        main(["study", str(f), "--workers", "0"])
    assert e.value.code == 2 and "--workers '0'" in capsys.readouterr().err
    assert main(["study", str(f), "--workers", "2", "--scheduler", "tcp://localhost:1"]) == 2
    assert "either --workers or --scheduler" in capsys.readouterr().err


@pytest.mark.slow
def test_an_unreachable_scheduler_is_one_line_and_writes_nothing(tmp_path, capsys, monkeypatch, study_file):
    monkeypatch.setattr(executor, "CONNECT_TIMEOUT", "2s")
    f = study_file(BASE)
    assert main(["study", str(f), "--out", str(tmp_path / "out"), "--scheduler", "tcp://127.0.0.1:9"]) == 2
    err = capsys.readouterr().err
    assert "--scheduler 'tcp://127.0.0.1:9': no Dask scheduler answers there" in err and "dask scheduler" in err
    assert not (tmp_path / "out").exists()


def _numba_threads():
    import numba

    return numba.config.NUMBA_NUM_THREADS


@pytest.mark.slow
def test_local_workers_run_the_kernels_on_one_thread_each(monkeypatch):
    """Two worker processes on two cores: one numba thread each (two each would put four
    busy threads on two cores). Set in the environment the workers are spawned with, so it
    holds even where a worker imports the toolbox (and numba) before its nanny's env applies."""
    monkeypatch.delenv("NUMBA_NUM_THREADS", raising=False)
    with executor._client(2, None, 2) as client:
        assert set(client.run(_numba_threads).values()) == {1}
    assert "NUMBA_NUM_THREADS" not in os.environ  # this process's environment is as it was


def test_the_design_map_marks_a_design_without_a_result():
    import matplotlib

    matplotlib.use("Agg")
    from ems.report import sizing

    rows = [{"vehicle": "prius", "cycle": "UDDS", "strategy": "dp", "battery.n_series": n, "motor.torque_scale": k,
             "status": "cycle_infeasible" if (n, k) == (20, 0.7) else "ok",
             "fuel_soc_corrected [L/100km]": np.nan if (n, k) == (20, 0.7) else 4.0 - n / 100 + k / 10,
             "battery_capacity [kWh]": n * 0.046, "vehicle_mass [kg]": 1330 + n}
            for n in (20, 40) for k in (0.7, 1.0)]
    df = pd.DataFrame(rows)
    fig = sizing.grid_figure(df, ["battery.n_series", "motor.torque_scale"], "prius", "UDDS")
    texts = sorted(t.get_text() for t in fig.axes[0].texts)
    assert texts == sorted(["3.90", "3.67", "3.70", "no result"])  # 4.0 - n/100 + k/10, and the infeasible one
    front = sizing.pareto_table(df, ["battery.n_series", "motor.torque_scale"])
    # feasible designs: (20, 1.0) 3.90 at 0.92 kWh; (40, 0.7) 3.67 and (40, 1.0) 3.70 at 1.84 kWh
    assert list(zip(front["battery.n_series"], front["motor.torque_scale"])) == [(20, 1.0), (40, 0.7)]
