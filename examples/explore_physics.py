"""Runs a model exploration program on simulated Dexter: one physics trial.

The explorer chooses a behaviour, its schema runs on the MultibodyPlant station
until it ends, the features are sigma measured by perception just before the
start, the MMI outcome comes from contact, and the memories and the explorer
learn in their Drake events; between actions the scenario director relocates
the balls and puts the robot back at rest.

    python examples/explore_physics.py --scenario three-objects --actions 10
    python examples/explore_physics.py --actions 5 --record trial.html
"""

from __future__ import annotations

import argparse
import time


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", default="three-objects", help="a shipped scenario name or a YAML file")
    parser.add_argument("--actions", type=int, default=10, help="actions in the trial")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--trial", type=int, default=0)
    parser.add_argument("--record", default=None, metavar="FILE.html", help="write a Meshcat replay")
    args = parser.parse_args()

    from dexter_drake.diagrams.exploration import run_physics_trial
    from dexter_drake.app.run_config import explorer_config
    from dexter_drake.sampled_world import paper_calibration
    from dexter_drake.scenario import resolve_scenario

    scenario = resolve_scenario(args.scenario)
    config, model_config = explorer_config(scenario)
    names = config.action_names
    start = time.perf_counter()

    def report(k, record):
        print(f"action {k:3d}: {names[record.action]:20s} MMI {'yes' if record.success else 'no ':3s} "
              f"r_aff {record.reward:+.3f}  ({time.perf_counter() - start:6.1f} s)", flush=True)

    trial = run_physics_trial(scenario, paper_calibration(), config, model_config, args.seed, args.trial,
                              args.actions, record=args.record, on_action=report)
    print(f"{args.actions} actions: {trial.sim_s:.1f} s simulated in {trial.wall_s:.1f} s wall "
          f"(real-time factor {trial.sim_s / trial.wall_s:.2f}); schema policies: {trial.policy_source}")
    for i, name in enumerate(names[:-1]):
        print(f"  {name}: {int(trial.result.executions[i])} executions, model samples "
              f"{trial.result.models[i].count}")
    if args.record:
        print(f"wrote {args.record}")


if __name__ == "__main__":
    main()
