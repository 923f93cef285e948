"""Visual feedback signals sigma as a Drake system (one per colour class).

`StereoBlobPerception` segments one colour class in both head cameras at the
camera rate and holds, in discrete state, the blob features of each image
(centroid u, area gamma_u, filtered velocity u-dot) and the stereo features
(triangulated x, volume gamma_x, filtered velocity x-dot). The maths is in
`dexter_drake.perception`; this system reads ports, calls it, writes state.

Output layouts (vectors; "found" is 1.0 or 0.0, and every other entry is 0.0
when not found, so no NaN ever leaves the system):
    `left_blob`, `right_blob` (6): [found, u, v (px), area (px^2), u_dot, v_dot (px/s)]
    `stereo` (8): [found, x, y, z (m, world), volume (m^3), x_dot, y_dot, z_dot (m/s)]
"""

from __future__ import annotations

import numpy as np

from pydrake.common.value import AbstractValue
from pydrake.autodiffutils import AutoDiffXd
from pydrake.systems.framework import LeafSystem, LeafSystem_
from pydrake.systems.scalar_conversion import TemplateSystem
from pydrake.systems.sensors import ImageRgba8U

from dexter_drake import perception as P
from dexter_drake.colours import ColourClass

_VL = P.velocity_filter_size(2)
_VS = P.velocity_filter_size(3)


class StereoBlobPerception(LeafSystem):
    """sigma for one colour class: left/right image blobs and their triangulation.

    Inputs: `left_image`, `right_image` (ImageRgba8U), `left_camera_pose`,
    `right_camera_pose` (12-vectors [p_WC, R_WC row-major], the robot's own
    kinematics of its camera frames, e.g. from `ResourceKinematics`).

    Args:
        colour: the colour class segmented.
        camera: the cameras' intrinsics (both cameras share them).
        period: update period, s (the camera rate; 0.1 s = 10 Hz).
        min_area: fewer matching pixels than this is "no stimulus", px^2.
        velocity_time_constant: low-pass time constant of u-dot and x-dot, s.
        max_gap: rays further apart than this are not one object, m.
        offset: update time offset, s: a little after the cameras sample, so
            each update segments the image just taken, with the pose it was
            taken from.
    """

    def __init__(self, colour: ColourClass, camera: P.CameraModel, period: float = 0.1,
                 min_area: float = 12.0, velocity_time_constant: float = 0.1, max_gap: float = 0.05,
                 offset: float = 0.0):
        super().__init__()
        self.set_name(f"perception.{colour.name}")
        self._colour, self._camera, self._period = colour, camera, period
        self._min_area, self._tau, self._max_gap = min_area, velocity_time_constant, max_gap
        image = AbstractValue.Make(ImageRgba8U())
        self._images = {s: self.DeclareAbstractInputPort(f"{s}_image", image) for s in ("left", "right")}
        self._poses = {s: self.DeclareVectorInputPort(f"{s}_camera_pose", 12) for s in ("left", "right")}
        self._features = self.DeclareDiscreteState(2 * P.BLOB_SIZE + P.STEREO_SIZE)
        self._filters = self.DeclareDiscreteState(2 * _VL + _VS)
        self.DeclarePeriodicDiscreteUpdateEvent(period_sec=period, offset_sec=offset, update=self._update)
        ticket = {self.xd_ticket()}
        self.DeclareVectorOutputPort("left_blob", P.BLOB_SIZE,
                                     lambda c, o: o.SetFromVector(self._slice(c, 0, P.BLOB_SIZE)),
                                     prerequisites_of_calc=ticket)
        self.DeclareVectorOutputPort("right_blob", P.BLOB_SIZE,
                                     lambda c, o: o.SetFromVector(self._slice(c, P.BLOB_SIZE, 2 * P.BLOB_SIZE)),
                                     prerequisites_of_calc=ticket)
        self.DeclareVectorOutputPort("stereo", P.STEREO_SIZE,
                                     lambda c, o: o.SetFromVector(self._slice(c, 2 * P.BLOB_SIZE, None)),
                                     prerequisites_of_calc=ticket)

    @property
    def colour(self) -> ColourClass:
        return self._colour

    def _slice(self, context, a, b):
        return context.get_discrete_state(self._features).get_value()[a:b]

    def _image(self, context, side: str) -> np.ndarray | None:
        port = self._images[side]
        if not port.HasValue(context):
            return None
        img = port.Eval(context)
        return np.asarray(img.data) if img.size() > 0 else None

    def _pose(self, context, side: str) -> np.ndarray | None:
        port = self._poses[side]
        if not port.HasValue(context):
            return None
        v = np.asarray(port.Eval(context))
        if not np.all(np.isfinite(v)):
            return None
        X = np.eye(4)
        X[:3, :3] = v[3:12].reshape(3, 3)
        X[:3, 3] = v[:3]
        return X

    def _update(self, context, discrete_state):
        filters = np.array(context.get_discrete_state(self._filters).get_value())
        features = np.zeros(2 * P.BLOB_SIZE + P.STEREO_SIZE)
        blobs = {}
        for k, side in enumerate(("left", "right")):
            img = self._image(context, side)
            found, uv, area = (P.blob_features(img, self._colour, self._min_area) if img is not None
                               else (False, np.zeros(2), 0.0))
            fs = slice(k * _VL, (k + 1) * _VL)
            filters[fs] = P.velocity_filter_step(filters[fs], uv if found else None, self._period, self._tau)
            b = np.zeros(P.BLOB_SIZE)
            if found:
                b[P.BLOB_FOUND], b[P.BLOB_U:P.BLOB_V + 1], b[P.BLOB_AREA] = 1.0, uv, area
                b[P.BLOB_UDOT:P.BLOB_VDOT + 1] = P.velocity_of(filters[fs])
            blobs[side] = b
            features[k * P.BLOB_SIZE:(k + 1) * P.BLOB_SIZE] = b
        X_L, X_R = self._pose(context, "left"), self._pose(context, "right")
        found = False
        if X_L is not None and X_R is not None:
            found, x, volume = P.stereo_features(blobs["left"], blobs["right"], X_L, X_R, self._camera,
                                                 self._max_gap)
        fs = slice(2 * _VL, None)
        filters[fs] = P.velocity_filter_step(filters[fs], x if found else None, self._period, self._tau)
        if found:
            s = np.zeros(P.STEREO_SIZE)
            s[P.STEREO_FOUND], s[P.STEREO_X], s[P.STEREO_VOLUME] = 1.0, x, volume
            s[P.STEREO_XDOT] = P.velocity_of(filters[fs])
            features[2 * P.BLOB_SIZE:] = s
        if not np.all(np.isfinite(features)):
            features[:] = 0.0  # belt and braces: no NaN leaves perception
        discrete_state.set_value(self._features, features)
        discrete_state.set_value(self._filters, filters)


@TemplateSystem.define("TargetProjection_", T_list=[float, AutoDiffXd])
def TargetProjection_(T):

    class Impl(LeafSystem_[T]):
        """The camera model in place of rendering and segmentation, for analysis.

        Projects a world-fixed target point into both cameras and outputs the
        features `StereoBlobPerception` would measure with perfect segmentation:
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
