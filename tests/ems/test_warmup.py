"""ems.warm_up solves every (vehicle, strategy) of a study once on the ECE before its runs."""
import ems
from ems import warmup


def test_warm_up_solves_each_vehicle_and_strategy_once_on_the_ece(monkeypatch):
    seen = []
    real = ems.Strategy.solve

    def solve(self, problem):
        seen.append((problem.vehicle.name, self.name, problem.cycle.name))
        return real(self, problem)

    monkeypatch.setattr(ems.Strategy, "solve", solve)
    t = warmup.warm_up(["prius", "insight"], [("dp", "dp", {"soc_points": 41}), ("rules", "rules", {})], progress=False)
    assert t > 0
    assert seen == [("prius", "dp", "ECE"), ("prius", "rules", "ECE"), ("insight", "dp", "ECE"),
                    ("insight", "rules", "ECE")]
