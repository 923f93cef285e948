"""Runs one model exploration program against the sampled world and prints what it did.

Builds the exploration Diagram (world, one affordance memory per behaviour,
explorer) for a shipped experiment or a scenario file, simulates one trial
with a Drake Simulator, and prints each action with its reward and the
predicate state, then the learned affordance models. Optionally saves the
models as the robot's memory (JSON, written atomically).

    python examples/explore_sampled.py --scenario three-objects --actions 40
"""

from __future__ import annotations

import argparse

from dexter_drake.affordance import save_memory
from dexter_drake.diagrams.sampled_exploration import run_trial
from dexter_drake.predicate import state_symbol
from dexter_drake.app.run_config import explorer_config
from dexter_drake.sampled_world import load_calibration, paper_calibration
from dexter_drake.scenario import resolve_scenario


def quiescence_text(first: int) -> str:
    """When a model first went quiescent, in words (`first` < 0: it never did in this trial)."""
    return f"first quiescent after {first} executions" if first >= 0 else "never quiescent in this trial"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", default="three-objects",
                        help="shipped name (table, three-objects, novel-surprise) or a YAML file")
    parser.add_argument("--actions", type=int, default=40)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--trial", type=int, default=0)
    parser.add_argument("--calibration", default=None, help="calibration YAML (default: the paper's)")
    parser.add_argument("--save-memory", default=None, help="write the learned models to this JSON file")
    args = parser.parse_args()

    scenario = resolve_scenario(args.scenario)
    config, model_config = explorer_config(scenario)
    calibration = load_calibration(args.calibration) if args.calibration else paper_calibration()
    result = run_trial(scenario, calibration, config, model_config, args.seed, args.trial, args.actions)

    names = config.action_names
    print(f"{'step':>4}  {'action':<20} {'MMI':>3} {'r_aff':>7}  state")
    for k in range(args.actions):
        print(f"{k:>4}  {names[result.action[k]]:<20} {'yes' if result.success[k] else 'no':>3} "
              f"{result.reward[k]:>7.3f}  {state_symbol(result.predicates[k])}")
    for name, model, first in zip(config.actions, result.models, result.first_quiescence_execution):
        print(f"{name}: {model.count} samples, Sigma = {model.magnitude:.3g}, " + quiescence_text(first))
    if args.save_memory:
        save_memory(args.save_memory, dict(zip(config.actions, result.models)))
        print(f"memory written to {args.save_memory}")


if __name__ == "__main__":
    main()
