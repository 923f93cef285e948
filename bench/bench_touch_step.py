"""Issue 14: does a faster touch back-off shorten REACHTOUCH without losing the touch?

REACHTOUCH(red) with the shipped learned policy on the station scenario, from four
placements, with the touch's per-joint step limit (`control.arm.touch.max_step`) at
today's 0.03 rad per control period and at 0.06 rad (both under the 2 rad/s joint
speed of dexter_parameters.md at 25 Hz). Rows: outcome, simulated seconds and the
predicate states visited with the simulated time spent in each, per placement and limit. DEFAULT = False: about three
CPU minutes; `python -m bench.run --only touch_step`.
"""

from __future__ import annotations

import dataclasses

DEFAULT = False
PLACEMENTS = ([0.5, 0.22, 0.79], [0.488, 0.151, 0.79], [0.55, 0.3, 0.79], [0.45, 0.1, 0.79])
LIMITS = (0.03, 0.06)


def run(quick: bool) -> list[dict]:
    from dexter_drake.diagrams.schema_runs import RobotSchemaRunner
    from dexter_drake.policy_io import load_shipped_policy
    from dexter_drake.scenario import resolve_scenario

    base = resolve_scenario("station")
    rows = []
    for limit in LIMITS:
        arm = dataclasses.replace(base.control.arm, touch=dataclasses.replace(base.control.arm.touch,
                                                                                max_step=limit))
        scenario = dataclasses.replace(base, control=dataclasses.replace(base.control, arm=arm))
        runner = RobotSchemaRunner(load_shipped_policy("REACHTOUCH"), "red", scenario)
        for placement in PLACEMENTS[:1] if quick else PLACEMENTS:
            r = runner.run(placement=placement)
            states = " ".join(f"{t.state}->{t.next_state} {t.duration:.2f} s" for t in r.transitions)
            rows.append({"name": f"max_step {limit} rad, ball at ({placement[0]:.3f}, {placement[1]:.3f}): "
                                 f"{r.outcome.value} via {states}", "value": r.duration_s, "unit": "s simulated"})
    return rows
