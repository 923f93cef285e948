"""The scenario director as a Drake system: the scene between two actions.

The law (where each ball goes before action k) is `dexter_drake.director`.
Applying it means moving free bodies and the robot in the *plant's* state,
which no other LeafSystem's event may write (a system's events change only its
own state). So the director is split:

* `ScenarioDirector`, a LeafSystem, holds in discrete state the last scene
  step applied (`scene_applied`, a state output port) and reads the world's
  `scene_request`. `pending(context)` says whether a scene is wanted.
* `apply(root_context)` is the one documented hook that acts outside an
  event: the trial driver calls it when the Simulator stops for a pending
  scene (a monitor returns `ReachedTermination`; see
  `diagrams.exploration.run_physics_trial`). It writes the balls (placed at
  rest on the table, or parked out of view), the robot's rest posture (plant
  joints at rest, motor-unit references, the control layer's reference
  integrators), and its own `scene_applied`. Every learner (schemas'
  Q tables, affordance memories, explorer) is untouched: they change only in
  their own events, so a trial still reproduces bit for bit.
"""

from __future__ import annotations

from typing import Mapping, Sequence

import numpy as np
from pydrake.systems.framework import BasicVector, LeafSystem

from dexter_drake.director import Placement, scene_at
from dexter_drake.scenario import Scenario


class ScenarioDirector(LeafSystem):
    """Relocations, appearances, displacements and the robot's rest, between actions.

    Args:
        scenario: the scene.
        seed, trial: keys of the relocation streams.
        rest: {resource: q at rest} (rad), `dexter_drake.director.rest_posture`.

    Ports:
        scene_request (input, 1): the step whose scene is wanted (-1: none).
        scene_applied (output, 1): the last step applied (-1 before any).
    """

    def __init__(self, scenario: Scenario, seed: int, trial: int, rest: Mapping[str, Sequence[float]]):
        super().__init__()
        self._scenario = scenario
        self._seed, self._trial = int(seed), int(trial)
        self._rest = {k: np.asarray(v, float) for k, v in rest.items()}
        self._request = self.DeclareVectorInputPort("scene_request", 1)
        self._applied = self.DeclareDiscreteState(BasicVector([-1.0]))
        self.DeclareStateOutputPort("scene_applied", self._applied)
        self._station = None
        self._integrators: dict[str, object] = {}

    def bind(self, station, integrators: Mapping[str, object]) -> None:
        """Gives the director the station it acts on and the reference integrators
        ({resource: ReferenceIntegrator}) to reset with the robot's posture."""
        self._station = station
        self._integrators = dict(integrators)

    def placements(self, step: int) -> list[Placement]:
        return scene_at(self._scenario, step, self._seed, self._trial)

    def applied(self, context) -> int:
        return int(context.get_discrete_state(self._applied).get_value()[0])

    def pending(self, root_context) -> int | None:
        """The requested scene step if it has not been applied yet, else None."""
        return self.pending_in(self.GetMyContextFromRoot(root_context))

    def pending_in(self, context) -> int | None:
        """As `pending`, given this system's own context (a Simulator monitor
        runs every step, so it looks the subcontext up once)."""
        value = float(self._request.Eval(context)[0])
        if not np.isfinite(value):
            return None
        step = int(value)
        return step if step > self.applied(context) else None

    def apply(self, root_context, step: int | None = None) -> list[Placement] | None:
        """The hook: writes the scene of `step` (default: the pending one) into `root_context`.

        Call it between Simulator advances, never from inside an event.
        Returns the placements written (None if nothing was pending).
        """
        if self._station is None:
            raise RuntimeError("ScenarioDirector.apply before bind(station, integrators)")
        step = self.pending(root_context) if step is None else int(step)
        if step is None:
            return None
        station = self._station
        placements = self.placements(step)
        for p in placements:
            if p.present:
                station.set_object_position(root_context, p.name, p.position)
            else:
                station.park_object(root_context, p.name)
        for resource, q in self._rest.items():
            station.set_positions(root_context, resource, q)
            integ = self._integrators.get(resource)
            if integ is not None:
                integ.set_reference(integ.GetMyMutableContextFromRoot(root_context), q)
        self.GetMyMutableContextFromRoot(root_context).SetDiscreteState(np.array([float(step)]))
        return placements
