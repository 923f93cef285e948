"""Issue 14: what a larger plant step would buy, and what it costs the touch.

The plant step (`Scenario.time_step`, 2 ms) sets how often the MultibodyPlant's SAP step,
the motor units and the framework's per-step work run. For each step in `STEPS` this
bench measures, with today's controllers:

* REACHTOUCH on the robot (shipped learned policy): the first 10 red placements of
  `tests/test_schema_sim.py::test_reachtouch_red_succeeds_in_18_of_20_reachable_placements`
  (seeded; the test asked for 9 of these 10 on the expected arm when this bench ran) and the 17 runs of
  `bench_touch_step` (red, yellow and blue over their relocation spreads, and the
  table touch): successes and simulated seconds;
* the CPU seconds per simulated second of a 12-action three-objects exploration trial
  (seed 0), pinned to one core, and its MMI successes.

DEFAULT = False: about twelve CPU minutes; `python -m bench.run --only plant_step`.
"""

from __future__ import annotations

from bench import physics_configs, pin_one_core

DEFAULT = False
STEPS = (0.002, 0.003, 0.004)
ACTIONS = 12


def schema_test_placements() -> list[list[float]]:
    """The schema test's first 10 REACHTOUCH(red) placements (its own seeded draw)."""
    from bench.bench_touch_outputs import placements

    return placements(4, 10)


def run(quick: bool) -> list[dict]:
    from bench.bench_physics import _spec, _trial
    from bench.bench_touch_step import BALLS, EARLIER, PER_BALL, placements
    from dexter_drake.diagrams.schema_runs import RobotSchemaRunner
    from dexter_drake.policy_io import load_shipped_policy
    from dexter_drake.scenario import resolve_scenario
    from dexter_drake.schema import Outcome

    pin_one_core()
    policy = load_shipped_policy("REACHTOUCH")
    n = 1 if quick else PER_BALL
    tests = schema_test_placements()[:2 if quick else 10]
    bench = ([("station", "red", p) for p in EARLIER[:n]] + [("station", c, p) for c in BALLS for p in placements(c, n)]
             + [("table", "green", None)])
    actions = 3 if quick else ACTIONS
    rows, baseline = [], None
    for step in STEPS:
        runners = {}

        def execute(scenario_name, colour, placement):
            if (scenario_name, colour) not in runners:
                sc = physics_configs.apply(resolve_scenario(scenario_name), {"time_step": step})
                runners[(scenario_name, colour)] = RobotSchemaRunner(policy, colour, sc)
            return runners[(scenario_name, colour)].run(placement=placement)

        on_arm = 0
        for p in tests:
            r = execute("station", "red", p)
            on_arm += r.outcome == Outcome.SUCCESS and r.arm == ("left_arm" if p[1] > 0 else "right_arm")
        rows.append({"name": f"plant step {1e3 * step:g} ms: REACHTOUCH(red) successes on the expected arm, "
                             "the schema test's placements (it asks for 9)", "value": on_arm,
                     "unit": f"of {len(tests)}"})
        results = [execute(*job) for job in bench]
        rows.append({"name": f"plant step {1e3 * step:g} ms: successes, bench_touch_step's runs",
                     "value": sum(r.outcome == Outcome.SUCCESS for r in results), "unit": f"of {len(results)}"})
        rows.append({"name": f"plant step {1e3 * step:g} ms: simulated seconds, bench_touch_step's runs",
                     "value": round(sum(r.duration_s for r in results), 3), "unit": "s simulated"})
        spec = _spec(actions, overrides={"time_step": step})
        trial, _, cpu, _ = _trial(spec, actions, profile=False)
        per_sim = cpu / trial.sim_s
        baseline = baseline or per_sim
        rows.append({"name": f"plant step {1e3 * step:g} ms: three-objects trial, CPU per simulated second "
                             f"({actions} actions, one core)", "value": per_sim, "unit": "CPU s / sim s",
                     "baseline": baseline, "ratio": per_sim / baseline})
        rows.append({"name": f"plant step {1e3 * step:g} ms: three-objects trial, MMI successes",
                     "value": int(trial.result.success.sum()), "unit": f"of {actions} actions"})
    return rows
