"""Fingertip load cells: contact force on each BarrettHand fingertip.

Dexter's hands carry an ATI load cell on each fingertip. Here the reading is
the net contact force on each fingertip body, taken from the plant's contact
results. The station's plant uses point contact, so the results are point
pairs (a hydroelastic plant would need its contact surfaces mapped to bodies
through SceneGraph's inspector, which is not done here). The system is evaluated
only when a consumer pulls its output (e.g. a touch controller at its own
rate), never at the plant rate on its own.
"""

from __future__ import annotations

from typing import Sequence

from pydrake.common.value import AbstractValue
from pydrake.multibody.plant import ContactResults
from pydrake.systems.framework import BasicVector, LeafSystem

from dexter_drake.resources import fingertip_forces


class FingertipForceSensor(LeafSystem):
    """Contact force on a hand's three fingertips, world frame.

    Input ports:
        ``contact_results``: the plant's ContactResults.

    Output ports:
        ``fingertip_forces``: [f1; f2; f3], the net contact force on each
        fingertip body, N, world frame (9-vector). Zero in free space.

    Args:
        fingertip_bodies: plant body indices of finger1_tip, finger2_tip,
            finger3_tip.
    """

    def __init__(self, fingertip_bodies: Sequence[int]):
        super().__init__()
        self._tips = tuple(int(b) for b in fingertip_bodies)
        self.DeclareAbstractInputPort("contact_results", AbstractValue.Make(ContactResults()))
        self.DeclareVectorOutputPort("fingertip_forces", 3 * len(self._tips),
                                     self._calc_fingertip_forces)

    def _calc_fingertip_forces(self, context, output: BasicVector) -> None:
        results = self.get_input_port(0).Eval(context)
        triples = []
        for i in range(results.num_point_pair_contacts()):
            info = results.point_pair_contact_info(i)
            triples.append((int(info.bodyA_index()), int(info.bodyB_index()), info.contact_force()))
        output.SetFromVector(fingertip_forces(triples, self._tips))
