"""Models of what lies between the controllers on the robot, for the stability analysis only.

The stability loops (diagrams/stability_loops.py) close the control layers'
own systems through these instead of the station: `MotorUnitModel` (reference
integration and the motor units' reference filter), `TargetProjection` (the
camera model in place of rendering and segmentation) and `SphereContactModel`
(a compliant ball in place of the contact physics). All are templated on the
scalar type, so `pydrake.systems.primitives.Linearize` differentiates the loops.
"""

from __future__ import annotations

import numpy as np
from scipy.linalg import expm

from pydrake.autodiffutils import AutoDiffXd
from pydrake.systems.framework import LeafSystem_
from pydrake.systems.scalar_conversion import TemplateSystem

from dexter_drake import perception as P

_SCALARS = [float, AutoDiffXd]


def _value(x) -> float:
    return float(x.value()) if hasattr(x, "value") else float(x)


@TemplateSystem.define("MotorUnitModel_", T_list=_SCALARS)
def MotorUnitModel_(T):

    class Impl(LeafSystem_[T]):
        """Reference integration and a model of the motor units, for analysis.

        One discrete state group [q_ref, q, qdot] (so Drake's `Linearize` accepts
        the closed loop as a difference-equation system), updated per control
        period:

            q_ref[k+1] = q_ref[k] + delta_tau[k]           (as ReferenceIntegrator)
            [q; qdot][k+1] = Ad [q; qdot][k] + Bd q_ref[k]  (the motor units)

        where (Ad, Bd) discretise exactly, with q_ref held over the period, the
        station's critically damped reference filter q'' = w^2 (q_ref - q) - 2 w q'
        (systems.motor_units; the 1 kHz PD under it tracks that reference much
        faster and is lumped into it). Input `delta_tau` (n); outputs `position`
        (q_ref) and `position_measured` (q). Joint limits and the lead clamp of
        ReferenceIntegrator are left out: they are inactive near an attractor.

        Args:
            n: number of joints.
            period: control period, s (the layer's: the loop is one difference equation).
            offset: the update's offset, s (the layer's).
            bandwidth: w, rad/s (0 or None: ideal motor units, q[k+1] = q_ref[k]).
        """

        def _construct(self, n: int, period: float, bandwidth: float | None = 10.0, offset: float = 0.0,
                       converter=None):
            LeafSystem_[T].__init__(self, converter)
            self._args = (n, period, bandwidth, offset)
            self._n = n
            if bandwidth:
                w = float(bandwidth)
                Ac = np.array([[0.0, 1.0], [-w * w, -2.0 * w]])
                Bc = np.array([[0.0], [w * w]])
                self._Ad = expm(Ac * period)
                self._Bd = np.linalg.solve(Ac, (self._Ad - np.eye(2)) @ Bc)[:, 0]
            else:
                self._Ad, self._Bd = np.zeros((2, 2)), np.array([1.0, 0.0])
            self._delta = self.DeclareVectorInputPort("delta_tau", n)
            self._x = self.DeclareDiscreteState(3 * n)
            self.DeclarePeriodicDiscreteUpdateEvent(period_sec=period, offset_sec=offset, update=self._step)
            self.DeclareVectorOutputPort("position", n, self._calc_reference,
                                         prerequisites_of_calc={self.xd_ticket()})
            self.DeclareVectorOutputPort("position_measured", n, self._calc_measured,
                                         prerequisites_of_calc={self.xd_ticket()})

        def _construct_copy(self, other, converter=None):
            Impl._construct(self, *other._args, converter=converter)

        def set_positions(self, context, q) -> None:
            """Sets q_ref = q_measured = q at rest in this system's context."""
            q = np.asarray(q, dtype=float)
            context.SetDiscreteState(np.concatenate([q, q, np.zeros_like(q)]))

        def _calc_reference(self, context, output):
            output.SetFromVector(np.asarray(context.get_discrete_state(self._x).CopyToVector())[:self._n])

        def _calc_measured(self, context, output):
            x = np.asarray(context.get_discrete_state(self._x).CopyToVector())
            output.SetFromVector(x[self._n:2 * self._n])

        def _step(self, context, discrete_state):
            n = self._n
            x = np.asarray(context.get_discrete_state(self._x).CopyToVector())
            q_ref, q, v = x[:n], x[n:2 * n], x[2 * n:]
            delta = np.asarray(self._delta.Eval(context))
            Ad, Bd = self._Ad, self._Bd
            q_next = Ad[0, 0] * q + Ad[0, 1] * v + Bd[0] * q_ref
            v_next = Ad[1, 0] * q + Ad[1, 1] * v + Bd[1] * q_ref
            discrete_state.set_value(self._x, np.concatenate([q_ref + delta, q_next, v_next]))

    return Impl


MotorUnitModel = MotorUnitModel_[None]


@TemplateSystem.define("SphereContactModel_", T_list=_SCALARS)
def SphereContactModel_(T):

    class Impl(LeafSystem_[T]):
        """A compliant ball in the hand, for analysing touch without the physics.

        Each fingertip (a sphere of radius `tip_radius` around its point) pressed
        into a world-fixed ball of radius `radius` at `centre` feels
        f_i = k max(0, radius + tip_radius - d_i) (p_i - centre) / d_i (N, world),
        d_i = |p_i - centre|. Inputs `tip{i}_pose` (12); output `forces`
        (3 per fingertip), in the layout of the station's fingertip forces.
        """

        def _construct(self, fingers: int, centre, radius: float, tip_radius: float,
                       stiffness: float, converter=None):
            LeafSystem_[T].__init__(self, converter)
            self._args = (fingers, tuple(centre), radius, tip_radius, stiffness)
            self._centre = np.asarray(centre, dtype=float)
            self._reach = radius + tip_radius
            self._k = stiffness
            self._tips = [self.DeclareVectorInputPort(f"tip{i + 1}_pose", 12) for i in range(fingers)]
            self.DeclareVectorOutputPort("forces", 3 * fingers, self._calc_forces)

        def _construct_copy(self, other, converter=None):
            Impl._construct(self, *other._args, converter=converter)

        def _calc_forces(self, context, output):
            out = []
            for port in self._tips:
                r = np.asarray(port.Eval(context))[:3] - self._centre
                d = r.dot(r) ** 0.5
                depth = self._reach - d
                out.append(r * (self._k * depth / d) if _value(depth) > 0.0 else r * 0.0)
            output.SetFromVector(np.concatenate(out))

    return Impl


SphereContactModel = SphereContactModel_[None]


@TemplateSystem.define("TargetProjection_", T_list=_SCALARS)
def TargetProjection_(T):

    class Impl(LeafSystem_[T]):
        """The camera model in place of rendering and segmentation, for analysis.

        Projects a world-fixed target point into both cameras and outputs the
        features `StereoPerception` would measure with perfect segmentation:
        `left_blob`, `right_blob` (centroid = projection, area `area`, zero
        velocity) and `stereo` (x = the target, volume `volume`). Inputs
        `left_camera_pose`, `right_camera_pose` (12). Differentiable, so the
        track loop can be linearised.
        """

        def _construct(self, camera: P.CameraModel, target, area: float = 200.0, volume: float = 2.7e-4,
                       converter=None):
            LeafSystem_[T].__init__(self, converter)
            self._args = (camera, tuple(target), area, volume)
            self._camera, self._target = camera, np.asarray(target, dtype=float)
            self._area, self._volume = area, volume
            self._poses = {s: self.DeclareVectorInputPort(f"{s}_camera_pose", 12) for s in ("left", "right")}
            for s in ("left", "right"):
                self.DeclareVectorOutputPort(f"{s}_blob", P.BLOB_SIZE,
                                             lambda c, o, s=s: self._calc_blob(c, o, s))
            self.DeclareVectorOutputPort("stereo", P.STEREO_SIZE, self._calc_stereo)

        def _construct_copy(self, other, converter=None):
            Impl._construct(self, *other._args, converter=converter)

        def _calc_blob(self, context, output, side):
            v = np.asarray(self._poses[side].Eval(context))
            p_C = v[3:12].reshape(3, 3).T @ (self._target - v[:3])
            uv = self._camera.project(p_C)
            b = np.zeros(P.BLOB_SIZE, dtype=v.dtype)
            b[P.BLOB_FOUND], b[P.BLOB_AREA] = 1.0, self._area
            b[P.BLOB_U], b[P.BLOB_V] = uv[0], uv[1]
            output.SetFromVector(b)

        def _calc_stereo(self, context, output):
            s = np.zeros(P.STEREO_SIZE)
            s[P.STEREO_FOUND], s[P.STEREO_X], s[P.STEREO_VOLUME] = 1.0, self._target, self._volume
            output.SetFromVector(s)

    return Impl


TargetProjection = TargetProjection_[None]
