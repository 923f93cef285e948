"""When perception must look: the `active` input of a gated `StereoPerception`.

Rendering two colour images costs about 20 ms each on Mesa's software
rasteriser, a third of a robot trial's CPU at 10 Hz. Perception's output is
read only in some phases of an action (`dexter_drake.robot_world.perception_needed`):
this system tells perception, from the world's phase and the approach
references' latches, whether to read new images at all.
"""

from __future__ import annotations

from pydrake.systems.framework import LeafSystem

from dexter_drake.robot_world import Phase, perception_needed


class PerceptionDemand(LeafSystem):
    """`active` (1): 1.0 while anything reads perception's output, else 0.0.

    Inputs: `world_phase` (1, a `robot_world.Phase`), `latched_<k>` (1 each,
    k < `latches`: an approach reference's latch; unconnected reads as not latched).
    """

    def __init__(self, latches: int):
        super().__init__()
        self.set_name("perception_demand")
        self._phase = self.DeclareVectorInputPort("world_phase", 1)
        self._latched = [self.DeclareVectorInputPort(f"latched_{k}", 1) for k in range(latches)]
        self.DeclareVectorOutputPort("active", 1, self._calc_active)

    def _calc_active(self, context, output) -> None:
        phase = Phase(int(self._phase.Eval(context)[0]))
        latched = any(p.HasValue(context) and p.Eval(context)[0] > 0.5 for p in self._latched)
        output.SetAtIndex(0, float(perception_needed(phase, latched)))
