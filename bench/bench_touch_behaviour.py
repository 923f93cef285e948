"""Issue 14: the exploration's behaviour with the touch landing change (bench_touch_step).

One three-objects robot trial of `ACTIONS` actions (seed 0, trial 0, cameras
rendered on demand) with the control block before the change
(`physics_configs.TOUCH_BEFORE`, "render on demand (sixth session)") and with the
landing ("touch landing (seventh session)"), side by side (`bench_physics_behaviour.compare`).
Rows per configuration and behaviour: executions, the MMI success rate with its
95 % Wilson interval, the share of steps whose context had the behaviour's features
defined; and the wall, CPU and simulated seconds per action. The explorer's draws are
keyed by seed, trial and step, so the two trials choose the same actions until an
outcome differs. DEFAULT = False: about eight CPU minutes;
`python -m bench.run --only touch_behaviour`.
"""

from __future__ import annotations

DEFAULT = False
EXPERIMENT = "three-objects"
ACTIONS = 40


def run(quick: bool) -> list[dict]:
    from bench.bench_physics_behaviour import compare
    from bench.physics_configs import CONFIGS

    # "render on demand (sixth session)" against "touch landing (seventh session)"
    return compare((EXPERIMENT,), CONFIGS[1:3], 4 if quick else ACTIONS)
