"""How a study scales with Dask workers: the same 24-run study run as a user runs it, one
fresh ``ems study`` process each, with ``--workers 1`` (in one process, one run after another,
the DP kernels on every core), with ``--workers 1`` and ``NUMBA_NUM_THREADS=1`` (one core: the
reference a cluster of single-threaded workers is to beat), and with ``--workers N``.

    python benchmarks/study_scaling.py [--workers 2] [--validate]

The study: DP and ECMS on the Prius and the parallel HEV over NEDC, WLTC 3b, UDDS, HWFET,
FTP-75 and US06 (2 x 6 x 2 = 24 runs; with ``--validate`` each run also in closed loop).
Each figure is the wall time of the whole command into a fresh folder: the import, the
loading of the cached kernels (an untimed first run compiles them), the cluster's start,
the runs and the report. Prints the times, the ratios (issue 16 asks for ``--workers 2`` at
most 0.6 of ``--workers 1``) and whether every mode gives the same results. Run it alone: two
busy processes on two cores slow each other down.
"""
from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, os.path.join(os.path.dirname(__file__), ".."))

import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402

from ems import study  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent

STUDY = """title = "study scaling benchmark"
vehicles = ["prius", "parallel_hev"]
cycles = ["NEDC", "WLTC3b", "UDDS", "HWFET", "FTP75", "US06"]
validate = {validate}
[[strategies]]
name = "dp"
[[strategies]]
name = "ecms"
"""


def timed(study_file: Path, out: Path, workers: int, threads: int | None = None) -> float:
    """Wall time [s] of ``ems study FILE --out OUT --workers N`` in a fresh process."""
    env = dict(os.environ)
    if threads is not None:
        env["NUMBA_NUM_THREADS"] = str(threads)
    t0 = time.perf_counter()
    subprocess.run([sys.executable, "-m", "ems.cli", "study", str(study_file), "--out", str(out), "--workers",
                    str(workers), "--quiet"], check=True, env=env, cwd=ROOT, stdout=subprocess.DEVNULL)
    return time.perf_counter() - t0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--workers", type=int, default=os.cpu_count() or 2)
    ap.add_argument("--validate", action="store_true", help="validate every run on the forward model too")
    a = ap.parse_args()
    tmp = Path(tempfile.mkdtemp(prefix="study-scaling-"))
    f = tmp / "study.toml"
    f.write_text(STUDY.format(validate=str(a.validate).lower()))
    s = study.load(f)
    print(f"{len(s.runs())} runs ({', '.join(s.vehicles)} x {len(s.cycles)} cycles x dp, ecms"
          f"{', validated on the forward model' if a.validate else ''}); {os.cpu_count()} cores")
    timed(f, tmp / "warm", 1)  # compiles every kernel once (or finds them in the cache), untimed
    modes = {"--workers 1": (1, None), "--workers 1, NUMBA_NUM_THREADS=1": (1, 1),
             f"--workers {a.workers}": (a.workers, None)}
    times, frames = {}, {}
    for name, (n, threads) in modes.items():
        out = tmp / name.replace(" ", "").replace(",", "_").replace("=", "")
        times[name] = timed(f, out, n, threads)
        frames[name] = pd.read_parquet(out / "results.parquet")
        print(f"{name:34s} {times[name]:6.1f} s")
    base, one, many = times["--workers 1"], times["--workers 1, NUMBA_NUM_THREADS=1"], times[f"--workers {a.workers}"]
    print(f"ratio --workers {a.workers} / --workers 1:                  {many / base:.2f}  (issue 16 target: <= 0.6)")
    print(f"ratio --workers {a.workers} / --workers 1 on one core:      {many / one:.2f}")
    ref = frames["--workers 1"]
    same = all(np.array_equal(ref[c].to_numpy(float), fr[c].to_numpy(float), equal_nan=True)
               for fr in frames.values() for c in ("fuel [g]", "soc_final [-]", "fuel_soc_corrected [L/100km]"))
    print(f"same results in every mode: {same}")


if __name__ == "__main__":
    main()
