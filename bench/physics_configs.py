"""The physics-mode configurations that issue 14's benches compare, as scenario overrides.

Each configuration is today's scenario with some fields set back to what they were
before a speed-up (dotted field paths into `Scenario`, e.g. "cameras.render_on_demand").
The chain runs from the configuration before issue 14 to today's defaults, one
speed-up at a time, so each speed-up is measured alone against the one before it
(`bench_physics.py`), and the behaviour check compares the ends of the chain
(`bench_physics_behaviour.py`).
"""

from __future__ import annotations

import dataclasses

#: Before the touch-landing work (issue 14, seventh session; docs/schemas.md "The touch
#: landing"): the reach's gain 0.3 and step 0.02 rad, a free finger's guarded move bounded
#: by the touch's 0.03 rad step, its 5 mm closing lever.
TOUCH_BEFORE = {"control.arm.reach.gain": 0.3, "control.arm.reach.max_step": 0.02,
                "control.arm.closing_max_step": 0.03, "control.arm.closing_lever": 0.005}

#: Before the action-cycle work (issue 14, eighth session; docs/closing_the_loop.md "The
#: settle"): a 0.5 s settle in which perception looks throughout, and the explorer and the
#: memories polling at 10 Hz at their sampled-world offsets (0.25 s, 0.5 s).
CYCLE_BEFORE = {"cameras.settle_frames": 5, "cameras.settle_gap_frames": 0,
                "build.period": 0.1, "build.poll_offsets": (0.25, 0.5)}

#: Before the live plant outputs (issue 14, ninth session; docs/closing_the_loop.md "Live
#: plant outputs"): Drake's default sampled output ports, so the plant's step is an
#: unrestricted update that also records the step's contact results and reaction forces.
OUTPUTS_BEFORE = {"sampled_output_ports": True}

#: Prefix of a configuration key that is an option of
#: `diagrams.exploration.build_exploration`, not a scenario field.
BUILD = "build."

#: (label, overrides), oldest first; the last is today's default (no overrides).
CONFIGS: tuple[tuple[str, dict], ...] = (
    ("sampled cameras (before issue 14)",
     {"cameras.render_on_demand": False, **TOUCH_BEFORE, **CYCLE_BEFORE, **OUTPUTS_BEFORE}),
    ("render on demand (sixth session)", {**TOUCH_BEFORE, **CYCLE_BEFORE, **OUTPUTS_BEFORE}),
    ("touch landing (seventh session)", {**CYCLE_BEFORE, **OUTPUTS_BEFORE}),
    ("action cycle (eighth session)", dict(OUTPUTS_BEFORE)),
    ("live plant outputs (now)", {}),
)


def apply(scenario, overrides: dict):
    """`scenario` with each dotted field of `overrides` replaced (nested dataclasses copied;
    `build.` keys are left to `build_options`)."""
    for path, value in overrides.items():
        if not path.startswith(BUILD):
            scenario = _replace(scenario, path.split("."), value)
    return scenario


def build_options(overrides: dict) -> dict:
    """The `build_exploration` keyword arguments among `overrides` (its `build.` keys)."""
    return {k[len(BUILD):]: v for k, v in overrides.items() if k.startswith(BUILD)}


def _replace(obj, keys: list[str], value):
    if not hasattr(obj, keys[0]):
        raise KeyError(f"no field {keys[0]!r} in {type(obj).__name__}")
    if len(keys) == 1:
        return dataclasses.replace(obj, **{keys[0]: value})
    return dataclasses.replace(obj, **{keys[0]: _replace(getattr(obj, keys[0]), keys[1:], value)})
