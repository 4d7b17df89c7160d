"""The lab's guided exercises: each sets the lab's controls to a starting point and explains,
for a student, what to try and what the result means."""
from __future__ import annotations

LESSONS = (
    {
        "title": "1. Find the charge-sustaining ECMS factor by hand",
        "setup": {"vehicle": "prius", "cycle": "NEDC", "strategy": "ecms", "settings": {"equivalence_factor": 2.0}},
        "text": """
The equivalent consumption minimisation strategy (ECMS) decides at every second, on its own,
which control burns the least *equivalent* fuel:

  ṁ_eq = ṁ_fuel + s · P_batt / LHV

where P_batt is the battery's discharge power [W], LHV the fuel's lower heating value
[J/g] and s the **equivalence factor** [-]: the price of a joule taken from the battery, in
joules of fuel. A small s makes electric energy cheap: the controller drives on the battery
and the SOC falls. A large s makes it dear: the engine runs harder to charge and the SOC
rises. Only one value of s ends the cycle where it started (charge-sustaining).

**Try it.** The button below sets the Prius on the NEDC with ECMS at s = 2.0, with
automatic tuning off. Press *Run* and read the final SOC among the results (the start is 0.6).

1. Move the *equivalence_factor* slider and run again until the final SOC is within 0.001
   of 0.6. Each run is kept in the *Compare* tab.
2. Tick *auto* beside the slider (the strategy tunes s itself by bisection on the final SOC)
   and run. Compare its factor (in the KPIs) with yours.
3. Add a DP run (strategy *dp*) and look at the *above DP [%]* column in *Compare*: how
   close does a well-tuned ECMS come to the global optimum?

**Why.** s plays the role of the co-state of Pontryagin's minimum principle: for a battery
whose losses depend little on the SOC it is nearly constant along the optimal trajectory,
which is why one well-chosen number gives a result close to DP.
""",
    },
    {
        "title": "2. Move the thermostat band: fuel against SOC swing",
        "setup": {"vehicle": "series_hev", "cycle": "UDDS", "strategy": "thermostat",
                  "settings": {"soc_on": 0.55, "soc_off": 0.65}},
        "text": """
The thermostat controller switches the engine **on** when the SOC falls below *soc_on* and
**off** when it rises above *soc_off*; while on, the engine runs at its best-efficiency
point and the battery absorbs the difference. It is causal (it knows nothing of the future)
and steers to no final SOC.

**Try it.** The button sets the series HEV on the UDDS with a narrow band 0.55-0.65. Run
it, then widen the band (e.g. 0.45-0.75) and run again. Add a DP run for reference.

1. In *Compare*, look at the engine starts and the final SOC of the runs.
2. Compare *fuel* with *SOC-corrected fuel*: a run that ends with more (or less) energy in the
   battery than it started with is credited (charged) that energy at the engine's
   efficiency; only the corrected figures can be compared.
3. Which band gives less corrected fuel? Now pick the NEDC and run both bands again: is the
   answer the same? How far are both from DP (*above DP [%]*)?

**Why.** A wide band starts the engine less often and lets it run longer at its best point,
but it cycles the battery deeper: more energy passes through the battery's resistance, a
loss that grows with the square of the current, and where the cycle ends inside the band
decides how much energy is left over (or missing) at the end. Which effect wins depends on
the cycle: that is why a rule tuned on one cycle is no optimum on another, and why DP is the
yardstick.
""",
    },
    {
        "title": "3. See why DP starts the engine where it does",
        "setup": {"vehicle": "prius", "cycle": "NEDC", "strategy": "dp",
                  "settings": {"soc_points": 201, "control_points": 61}},
        "text": """
Dynamic programming (DP) knows the whole cycle in advance and finds the control sequence
with the least fuel that ends at the target SOC: Bellman's recursion runs backward over a
grid of SOC values and controls, the optimal controls are then read forward.

**Try it.** The button sets the Prius on the NEDC with a coarse DP grid (201 SOC points x 61
engine-power controls). Run it (the progress bar is an estimate from this machine's DP
speed) and open the results.

1. In the power-split panel: the engine runs in a few long blocks, mostly in the
   extra-urban part, and is off in the slow city parts where the motor drives alone.
2. On the BSFC map: the engine's operating points cluster near the optimal operating line
   and at high load, where its efficiency is best. Running it at low load, where the BSFC is
   poor, is never worth it: DP prefers to run it harder and store the surplus.
3. Refine the grid (e.g. 401 x 101, the default) and compare the fuel: the difference is the
   grid's error.
4. Compare with the thermostat and ECMS runs of the other lessons: *above DP [%]* in
   *Compare* is what a causal strategy loses against the optimum.
""",
    },
    {
        "title": "4. Validate a strategy on the forward model",
        "setup": {"vehicle": "parallel_hev", "cycle": "UDDS", "strategy": "ecms", "settings": {}, "validate": True},
        "text": """
The backward model assumes the car follows the cycle exactly. The **forward model** drives
the strategy's controller in closed loop: a driver (a PI controller on the speed error)
presses the pedals, the strategy splits the power, the dynamics integrate forward in time.

**Try it.** The button sets the parallel HEV on the UDDS with ECMS and *validate on the
forward model* ticked. Run it.

1. The speed-error figure shows how closely the driver follows the trace; the verdict in
   the KPIs says whether the run stays inside the tolerances (speed, fuel and final SOC
   against the backward run).
2. Compare backward and forward fuel and final SOC in the KPIs. A verdict can fail on the
   final SOC while the fuel is close: in closed loop the controller sees the SOC the
   forward model gives it, which drifts away from the backward run's.
3. Try the thermostat and DP with the same tick: which strategies validate?
""",
    },
    {
        "title": "5. What does an electric-mode button cost?",
        "setup": {"vehicle": "prius", "cycle": "UDDS", "strategy": "dp", "settings": {}, "electric": (0, 505)},
        "text": """
Many hybrids have an **EV button**: while it is pressed the engine stays off, unless the
motor or the battery cannot give what the driver asks, or the battery runs low. Drivers press
it in town. What does it cost over the whole trip?

**Try it.** The button sets the Prius on the UDDS with DP and the electric-mode button
pressed over the first 505 s (the FTP-75's transient phase). Run it; then empty the two
button fields and run DP again without it.

1. In *Compare*, the SOC-corrected fuel of both runs: the difference is the least any
   strategy pays for the button (DP plans the charge the window needs).
2. In the power split of the run with the button: where does the engine still run inside the
   window, and why (more power than the motor gives, or the battery at its reserve)?
3. Try ECMS and the thermostat with and without the button: does a causal controller pay more?

**Why.** The energy driven electrically in the window does not come for free: the engine must
put it back elsewhere, through the generator, the battery and the motor, each with its
losses, and inside the window it cannot run where its efficiency would be best.
""",
    },
)
