"""Runs one schema on the simulated Dexter station and prints what happened.

    python examples/run_schema.py "SEARCHTRACK(green)" --scenario table
    python examples/run_schema.py "REACHTOUCH(red)" --placement 0.5,0.22,0.79

It builds the station with the schema wired onto the control layer
(`dexter_drake.diagrams.schema.make_schema_station`), starts one execution on a
live Simulator, advances until the schema's outcome is set, and prints the
outcome, the MMI reward, the decision steps and the features f measured just
before the start. The policy is the shipped learned one; `--fig2` uses Fig. 2's
policy written as a Q table instead.
"""

from __future__ import annotations

import argparse
import json


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("behaviour", help='e.g. "SEARCHTRACK(green)"')
    parser.add_argument("--scenario", default=None, help="shipped scenario name or YAML file")
    parser.add_argument("--seed", type=int, default=0, help="seed of the start pose")
    parser.add_argument("--placement", default=None, help="x,y,z of the target ball (m)")
    parser.add_argument("--fig2", action="store_true", help="run Fig. 2's policy, not the learned one")
    args = parser.parse_args()

    from dexter_drake.diagrams.schema_runs import RobotSchemaRunner
    from dexter_drake.policy_io import SchemaPolicy, load_shipped_policy
    from dexter_drake.scenario import parse_behaviour
    from dexter_drake.schema import get_schema
    from dexter_drake.schema_learning import reference_learner

    name, colour = parse_behaviour(args.behaviour)
    spec = get_schema(name)
    if args.fig2:
        policy = SchemaPolicy(spec, reference_learner(spec), colour, 0, 0, "model")
    else:
        policy = load_shipped_policy(name)
    placement = [float(x) for x in args.placement.split(",")] if args.placement else None
    result = RobotSchemaRunner(policy, colour, args.scenario).run(seed=args.seed, placement=placement)
    print(json.dumps(result.to_json()))
    for step in result.transitions:
        print(f"  ({step.state}) --{spec.action_label(step.action)}--> ({step.next_state})"
              f"{'  r_mmi = +1' if step.reward else ''}")
    print(f"{result.duration_s:.2f} s simulated in {result.wall_s:.2f} s of wall time")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
