"""The OCP certification study runs end to end on a short cycle."""
import pandas as pd
import pytest

pytestmark = pytest.mark.slow  # a study: OCP and DP grid refinement


def test_ocp_certification_writes_report(tmp_path, load_study):
    mod = load_study("ocp_certification")
    assert mod.main(["--out", str(tmp_path), "--cycles", "ECE", "--vehicles", "prius", "--quiet"]) == 0
    html = (tmp_path / "report.html").read_text()
    assert html.count("data:image/png;base64,") == 1 and "Convergence" in html and "Smooth fits" in html
    conv = pd.read_csv(tmp_path / "convergence.csv")
    dp = conv[conv["method"] == "dp"]
    assert len(dp) == len(mod.GRIDS) and len(conv) == len(mod.GRIDS) + 2
    # DP at the fine grids within the acceptance band of the OCP; the coarsest grid the farthest
    # (on the ECE the Prius DP at 101 x 51 is 1.9 % above the OCP, at 1601 x 401 within 0.7 %)
    assert (dp["vs ocp [%]"].abs().iloc[-2:] < 1.5).all()
    assert dp["vs ocp [%]"].abs().iloc[0] >= dp["vs ocp [%]"].abs().iloc[-1]
    fits = pd.read_csv(tmp_path / "fits.csv")
    assert {"open-circuit voltage", "fuel rate, half-way between knots"} <= set(fits["quantity"])
