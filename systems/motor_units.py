"""Dexter's low-level motor units: the paper's H (feedback) and G (feedforward).

Hart (2009, Fig. 1): control actions send reference inputs to low-level motor
units "that guarantee stable performance at the hardware level". Here:

* H: joint-level position and velocity tracking by the plant's own implicit PD
  actuators (`PdControllerGains`, set by `dexter_drake.dexter_model`). This
  subsystem produces each resource's desired state [q_d; v_d]: the command is
  clipped to the joint limits and passed through a discrete, critically damped
  second-order reference filter (`dexter_drake.resources.reference_filter`),
  so a step command becomes a smooth [q_d; v_d] with v_d the rate of q_d.
* G: gravity compensation fed forward through the plant's actuation input,
  computed by `InverseDynamics` in gravity-compensation mode and mapped onto
  the actuators by the transpose of the plant's actuation matrix.

Everything here is a C++ primitive: no Python runs at the plant rate.
"""

from __future__ import annotations

from typing import Mapping

import numpy as np
from pydrake.systems.controllers import InverseDynamics
from pydrake.systems.framework import Diagram, DiagramBuilder
from pydrake.systems.primitives import AffineSystem, MatrixGain, Saturation

from dexter_drake.resources import Resource, reference_filter

# Bandwidth of the reference filter, rad/s: a step's reference is within 1 %
# after 6.64 / 10 = 0.66 s, and a 0.1 rad step peaks at 0.37 rad/s.
DEFAULT_REFERENCE_BANDWIDTH = 10.0


class MotorUnits(Diagram):
    """Desired states for the plant's PD actuators and the gravity feedforward.

    Input ports:
        ``{r}.position`` for each resource r: commanded joint positions, rad.
        ``plant_state``: the plant's full state [q; v].

    Output ports:
        ``{r}.desired_state``: [q_d; v_d] for the PD actuators of resource r.
        ``actuation``: gravity-compensation torques for every actuator, N m.

    Args:
        plant: the finalised station plant (used as the gravity model).
        resources: {name: Resource} from `dexter_drake.resources.make_resources`.
        period: sampling period of the reference filters, s (the plant's step).
        bandwidth: reference filter bandwidth, rad/s.
    """

    def __init__(self, plant, resources: Mapping[str, Resource], *, period: float,
                 bandwidth: float = DEFAULT_REFERENCE_BANDWIDTH):
        super().__init__()
        builder = DiagramBuilder()
        for name, res in resources.items():
            limits = builder.AddNamedSystem(
                f"{name}_limits", Saturation(res.position_lower, res.position_upper))
            A, B, f0, C, D, y0 = reference_filter(res.home, bandwidth, period)
            ref = builder.AddNamedSystem(
                f"{name}_reference", AffineSystem(A, B, f0, C, D, y0, time_period=period))
            builder.Connect(limits.get_output_port(), ref.get_input_port())
            builder.ExportInput(limits.get_input_port(), f"{name}.position")
            builder.ExportOutput(ref.get_output_port(), f"{name}.desired_state")

        gravity = builder.AddNamedSystem(
            "gravity_compensation",
            InverseDynamics(plant, InverseDynamics.InverseDynamicsMode.kGravityCompensation))
        B_T = np.asarray(plant.MakeActuationMatrix()).T
        to_actuators = builder.AddNamedSystem("gravity_to_actuators", MatrixGain(B_T))
        builder.Connect(gravity.get_output_port_generalized_force(), to_actuators.get_input_port())
        builder.ExportInput(gravity.get_input_port_estimated_state(), "plant_state")
        builder.ExportOutput(to_actuators.get_output_port(), "actuation")
        builder.BuildInto(self)
        self.set_name("motor_units")
        self._references = {name: f"{name}_reference" for name in resources}

    def set_reference(self, context, resource: Resource, q) -> None:
        """Sets a resource's reference to q (rad) at rest, e.g. after teleporting the arm.

        Args:
            context: this subsystem's context (from GetMutableSubsystemContext).
            resource: the resource.
            q: joint positions, rad.
        """
        system = self.GetSubsystemByName(self._references[resource.name])
        sub = self.GetMutableSubsystemContext(system, context)
        q = np.asarray(q, dtype=float)
        sub.SetDiscreteState(np.concatenate([q - resource.home, np.zeros_like(q)]))
