"""Kinematics of a resource from the MultibodyPlant: "J comes from the plant's Jacobians".

`ResourceKinematics` reports the poses and Jacobians of points fixed on a
resource's frames, for the control laws (dexter_drake/control_laws.py). The
plant Context it evaluates them in lives in a cache entry of the system's own
Context, computed once from the joint inputs whenever they change and shared
by every output (no private Context on the system, nothing reset per output).
Templated on the scalar type, so loops through it can be linearised.
"""

from __future__ import annotations

import dataclasses
from typing import Sequence

import numpy as np

from pydrake.autodiffutils import AutoDiffXd
from pydrake.common.value import AbstractValue
from pydrake.multibody.tree import JacobianWrtVariable
from pydrake.systems.framework import LeafSystem_, ValueProducer
from pydrake.systems.scalar_conversion import TemplateSystem

_SCALARS = [float, AutoDiffXd]


@dataclasses.dataclass(frozen=True)
class Coupling:
    """A joint that follows another: q_follower = gear * q_leader + offset (rad)."""

    follower: str
    leader: str
    gear: float
    offset: float = 0.0


@dataclasses.dataclass(frozen=True)
class FramePoint:
    """A point fixed in a plant frame, whose pose and Jacobian a resource reports.

    Attributes:
        name: output prefix, e.g. "palm" gives `palm_pose`, `palm_jacobian`.
        frame: the plant frame's name.
        model_instance: the frame's model instance name (None: unique name).
        offset: the point in that frame, m.
    """

    name: str
    frame: str
    model_instance: str | None = None
    offset: tuple[float, float, float] = (0.0, 0.0, 0.0)


@TemplateSystem.define("ResourceKinematics_", T_list=_SCALARS)
def ResourceKinematics_(T):

    class Impl(LeafSystem_[T]):
        """Poses and Jacobians of points on a resource, from a MultibodyPlant.

        Input `position` (the resource's joint angles, rad) and, when
        `base_joints` are given, `base_position` (the joints that carry the
        resource, e.g. the arm under a hand: they place the frames but are not
        columns of the Jacobians); outputs
        `{point}_pose` (12: p_W, R_WF row-major) and `{point}_jacobian`
        (6 x n row-major: angular rows, then translational; world frame) with
        respect to the resource's joints (couplings folded in by the chain
        rule), and with base joints `{point}_base_jacobian` (6 x n_base).
        Joints outside the resource keep their default positions.
        """

        def _construct(self, plant, joints: Sequence[str], points: Sequence[FramePoint],
                       couplings: Sequence[Coupling] = (), model_instance: str | None = None,
                       base_joints: Sequence[str] = (), base_model_instance: str | None = None,
                       converter=None):
            LeafSystem_[T].__init__(self, converter)
            self._args = (plant, tuple(joints), tuple(points), tuple(couplings), model_instance,
                          tuple(base_joints), base_model_instance)
            self._plant = plant if T == float else plant.ToScalarType[T]()
            instance = None if model_instance is None else self._plant.GetModelInstanceByName(model_instance)

            def joint(name):
                return (self._plant.GetJointByName(name) if instance is None
                        else self._plant.GetJointByName(name, instance))

            self._joints = [joint(j) for j in joints]
            base_instance = (None if base_model_instance is None
                             else self._plant.GetModelInstanceByName(base_model_instance))
            self._base_joints = [self._plant.GetJointByName(j) if base_instance is None
                                 else self._plant.GetJointByName(j, base_instance) for j in base_joints]
            self._couplings = [(joint(c.follower), joints.index(c.leader), c.gear, c.offset) for c in couplings]
            self._frames = []
            for pt in points:
                inst = None if pt.model_instance is None else self._plant.GetModelInstanceByName(pt.model_instance)
                frame = (self._plant.GetFrameByName(pt.frame) if inst is None
                         else self._plant.GetFrameByName(pt.frame, inst))
                self._frames.append((pt, frame))
            n = len(joints)
            self._n = n
            self._position = self.DeclareVectorInputPort("position", n)
            self._base_position = (self.DeclareVectorInputPort("base_position", len(base_joints))
                                   if base_joints else None)
            # The plant Context at the inputs' joint angles, shared by every output.
            self._plant_context = self.DeclareCacheEntry(
                description="plant context at the resource's joint angles",
                value_producer=ValueProducer(
                    allocate=lambda: AbstractValue.Make(self._plant.CreateDefaultContext()),
                    calc=self._calc_plant_context),
                prerequisites_of_calc={self.all_input_ports_ticket()})
            for pt, frame in self._frames:
                self.DeclareVectorOutputPort(f"{pt.name}_pose", 12,
                                             lambda c, o, f=frame, p=pt: self._calc_pose(c, o, f, p))
                self.DeclareVectorOutputPort(f"{pt.name}_jacobian", 6 * n,
                                             lambda c, o, f=frame, p=pt: self._calc_jacobian(c, o, f, p))
                if base_joints:
                    self.DeclareVectorOutputPort(
                        f"{pt.name}_base_jacobian", 6 * len(base_joints),
                        lambda c, o, f=frame, p=pt: self._calc_jacobian(c, o, f, p, base=True))

        def _construct_copy(self, other, converter=None):
            Impl._construct(self, *other._args, converter=converter)

        def _calc_plant_context(self, context, abstract):
            plant_context = abstract.get_mutable_value()
            if self._base_position is not None and self._base_position.HasValue(context):
                for joint, value in zip(self._base_joints, np.asarray(self._base_position.Eval(context))):
                    joint.set_angle(plant_context, value)
            q = np.asarray(self._position.Eval(context))
            for joint, value in zip(self._joints, q):
                joint.set_angle(plant_context, value)
            for follower, leader, gear, offset in self._couplings:
                follower.set_angle(plant_context, gear * q[leader] + offset)

        def _calc_pose(self, context, output, frame, pt):
            X = frame.CalcPoseInWorld(self._plant_context.Eval(context))
            p = X.multiply(np.asarray(pt.offset, dtype=float))
            output.SetFromVector(np.concatenate([np.asarray(p), np.asarray(X.rotation().matrix()).ravel()]))

        def _calc_jacobian(self, context, output, frame, pt, base: bool = False):
            plant = self._plant
            world = plant.world_frame()
            Jfull = plant.CalcJacobianSpatialVelocity(self._plant_context.Eval(context), JacobianWrtVariable.kV, frame,
                                                      np.asarray(pt.offset, dtype=float), world, world)
            if base:
                J = np.zeros((6, len(self._base_joints)), dtype=Jfull.dtype)
                for k, joint in enumerate(self._base_joints):
                    J[:, k] = Jfull[:, joint.velocity_start()]
                output.SetFromVector(J.ravel())
                return
            J = np.zeros((6, self._n), dtype=Jfull.dtype)
            for k, joint in enumerate(self._joints):
                J[:, k] = Jfull[:, joint.velocity_start()]
            for follower, leader, gear, offset in self._couplings:
                J[:, leader] = J[:, leader] + gear * Jfull[:, follower.velocity_start()]
            output.SetFromVector(J.ravel())

    return Impl


ResourceKinematics = ResourceKinematics_[None]
