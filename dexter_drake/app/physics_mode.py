"""`--mode physics` and `--mode paper`: trials on the simulated robot.

* physics: every trial runs the exploration diagram on the simulated station
  (`diagrams.exploration.run_physics_trial`): schemas on the MultibodyPlant,
  features from perception of rendered camera images, MMI from contact.
* paper: the paper's protocol (Sec. IV: "a single trial was initially performed
  on the robot Dexter, and twenty-four additional trials ... using a realistic
  Dexter simulator [that] used the probabilistic models learned in the real
  trial"). Trial 0 runs on the simulated robot; the sampled world's success
  likelihoods and velocity and size noise are refitted from its outcomes (the
  position noise stays hand-set)
  (`sampled_world.fit_calibration`, starting from the run's calibration); the
  remaining trials run in the sampled world with that fitted calibration,
  which is saved beside the results as `calibration_fitted.yaml`.

The trials run in the trial runner (`dexter_drake.app.runner`, run by
`dexter_drake.app.reproduce.run_prepared`); this module holds what the robot
modes add: the calibration fitted in paper mode and the summary of the robot
trials' costs. Outputs (OUT/<experiment>/) are those of the sampled mode, plus
`physics_outcomes.json` (every physics action's outcome and cost) and, in paper
mode, `calibration_fitted.yaml`.
"""

from __future__ import annotations

import dataclasses

import numpy as np


def fitted_calibration(spec, physics: dict):
    """The sampled world's calibration refitted from one physics trial's outcomes."""
    from dexter_drake.sampled_world import fit_calibration

    cal = fit_calibration(physics["records"], base=spec.calibration)
    return dataclasses.replace(cal, name=f"{spec.calibration.name}-fit-{spec.scenario.name}-trial{physics['trial']}")


def calibration_yaml(cal) -> str:
    """A calibration as YAML, loadable with `sampled_world.load_calibration`."""
    from pydrake.common.yaml import yaml_dump_typed

    return ("# Fitted from a physics trial (dexter_drake.app.physics_mode, --mode paper).\n"
            + yaml_dump_typed(cal))


def physics_summary(physics: list[dict], names) -> dict:
    """Costs and success rates of the physics trials."""
    n = len(names) - 1
    wall = sum(p["wall_s"] for p in physics)
    sim = sum(p["sim_s"] for p in physics)
    actions = sum(len(p["outcomes"]) for p in physics)
    rates = {}
    for i in range(n):
        runs = [o for p in physics for o in p["outcomes"] if o["action"] == i]
        rates[names[i]] = {"executions": len(runs),
                           "mmi_success_rate": (round(float(np.mean([o["success"] for o in runs])), 6)
                                                if runs else None),
                           "features_defined_rate": (round(float(np.mean([bool(o["features"]) for o in runs])), 6)
                                                     if runs else None)}
    return {"trials": [p["trial"] for p in physics], "policy_source": sorted({p["policy_source"] for p in physics}),
            "wall_s": round(wall, 3), "sim_s": round(sim, 3),
            "wall_s_per_action": round(wall / max(actions, 1), 3),
            "sim_s_per_action": round(sim / max(actions, 1), 3),
            "real_time_factor": round(sim / wall, 4) if wall > 0 else None,
            "behaviours": rates}
