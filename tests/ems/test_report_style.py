"""The reports' common look: one colour per strategy, numbers formatted by unit, the gap to DP."""
import matplotlib

matplotlib.use("Agg")
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402
import pytest  # noqa: E402

from ems.report import HtmlReport, compare  # noqa: E402
from ems.report.style import STRATEGY_COLORS, column_format, format_value, strategy_color  # noqa: E402


def test_one_colour_per_strategy_whatever_the_label():
    assert strategy_color("dp") == strategy_color("dp soc_final=0.600") == STRATEGY_COLORS["dp"]
    assert strategy_color("ecms equivalence_factor=2.4") == STRATEGY_COLORS["ecms"]
    assert len(set(STRATEGY_COLORS.values())) == len(STRATEGY_COLORS)
    assert strategy_color("my rule") == strategy_color("my rule")  # an unregistered label: stable


@pytest.mark.parametrize("name, x, text", [
    ("fuel [L/100km]", 3.63912, "3.639"), ("CO2 [g/km]", 86.4123, "86.4"), ("soc_final [-]", 0.59991, "0.5999"),
    ("above DP [%]", 1.2345, "+1.23"), ("above DP [%]", -2.013e-13, "0"), ("engine_starts [-]", 12.0, "12"),
    ("fuel [L/100km]", float("nan"), "–"), ("slope [g/MJ]", -66.2234, "-66.22"),
])
def test_numbers_are_formatted_by_their_unit(name, x, text):
    assert format_value(x, column_format(name), scale=1.0) == text


def test_report_text_sets_bold_and_escapes_the_rest():
    r = HtmlReport("t")
    r.text("**dp_same_soc** is <DP>")
    assert "<p><b>dp_same_soc</b> is &lt;DP&gt;</p>" in r.render()


def frame():
    rows = []
    for v, fuels in (("a", {"dp": 4.0, "ecms": 4.04, "rules": 4.4}), ("b", {"dp": 3.0, "ecms": 3.03, "rules": 3.6}),
                     ("car", {"dp": 7.0, "ecms": 7.0, "rules": 7.0})):
        for s, f in fuels.items():
            rows.append({"vehicle": v, "cycle": "C", "strategy": s, "status": "ok",
                         "fuel_soc_corrected [L/100km]": f})
    rows.append({"vehicle": "d", "cycle": "C", "strategy": "dp", "status": "cycle_infeasible",
                 "fuel_soc_corrected [L/100km]": np.nan})
    for s, status, f in (("dp", "ok", 2.0), ("rules", "infeasible", np.nan)):  # one strategy fails
        rows.append({"vehicle": "e", "cycle": "C", "strategy": s, "status": status, "fuel_soc_corrected [L/100km]": f})
    return pd.DataFrame(rows)


def test_the_gap_to_dp_and_the_headline():
    g = compare.with_gap(frame()).set_index(["vehicle", "strategy"])["above DP [%]"]
    assert g["a", "ecms"] == pytest.approx(1.0) and g["b", "rules"] == pytest.approx(20.0)
    assert g["a", "dp"] == 0.0 and np.isnan(g["d", "dp"])
    text = compare.headline(frame())
    assert "ecms +1.0 to +1.0 % (mean +1.0 %); rules +10.0 to +20.0 % (mean +15.0 %)" in text
    assert "Every strategy burns the same in car (no battery to manage)" in text
    assert "No result (cycle not drivable or infeasible): d on C, e on C (rules)." in text


def test_the_gap_chart_labels_its_bars_and_names_a_missing_vehicle():
    import matplotlib.pyplot as plt

    fig = compare.gap_bars(frame(), "C")
    ax = fig.axes[0]
    labels = [t.get_text() for t in ax.texts]
    assert "20.0" in labels and "1.0" in labels
    assert any("no result: d" in t for t in labels)
    assert ax.get_ylabel() == "SOC-corrected fuel above DP [%]"
    plt.close(fig)
