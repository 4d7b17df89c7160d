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
    # the OCP at the finest DP's engine pattern certifies that DP: never above it, and DP within
    # 1.5 % (on the ECE the Prius DP at 1601 x 401 is 0.4 % above it); the coarsest grid is the
    # farthest from the OCP at the 401 x 101 pattern ("vs ocp", 4.2 % at 101 x 51). (The
    # finest grid may find a better pattern than 401 x 101: 2.6 % below that OCP, measured.)
    ocp_fine = conv[conv["method"] == "ocp (pattern of dp 1601 x 401)"]["fuel [g]"].iloc[0]
    assert 0.0 <= dp["fuel [g]"].iloc[-1] / ocp_fine - 1 < 0.015
    assert dp["vs ocp [%]"].abs().iloc[0] >= dp["vs ocp [%]"].abs().iloc[-1]
    fits = pd.read_csv(tmp_path / "fits.csv")
    assert {"open-circuit voltage", "fuel rate, half-way between knots"} <= set(fits["quantity"])
