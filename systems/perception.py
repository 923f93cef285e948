"""Visual feedback signals sigma as a Drake system (one per stereo pair).

`StereoPerception` converts each head camera's image to HSV once per frame
and segments every colour class from it, at the camera rate. It holds, in
discrete state and per colour, the blob features of each image (centroid u,
area gamma_u, filtered velocity u-dot) and the stereo features (3-D position
x, volume gamma_x, filtered velocity x-dot). The maths is in
`dexter_drake.perception`; this system reads ports, calls it, writes state.

The 3-D position: a compact blob (wholly inside both images) is triangulated
from its two centroids; an extended blob (touching the border of either
image: a surface such as the table top) is back-projected from the depth
image at its centroid pixel in each camera, averaged over both
(`perception.surface_point`; docs/control_basis.md, perception). The depth
inputs are read only when an extended blob is seen, so a depth port that
renders on demand costs nothing otherwise.

Output layouts per colour c (vectors; "found" is 1.0 or 0.0, and every other
entry is 0.0 when not found, so no NaN ever leaves the system):
    `{c}_left_blob`, `{c}_right_blob` (6): [found, u, v (px), area (px^2), u_dot, v_dot (px/s)]
    `{c}_stereo` (8): [found, x, y, z (m, world), volume (m^3), x_dot, y_dot, z_dot (m/s)]
"""

from __future__ import annotations

from typing import Sequence

import numpy as np

from pydrake.common.value import AbstractValue
from pydrake.systems.framework import LeafSystem
from pydrake.systems.sensors import ImageDepth32F, ImageRgba8U

from dexter_drake import perception as P
from dexter_drake.colours import ColourClass

_VL = P.velocity_filter_size(2)
_VS = P.velocity_filter_size(3)
#: Features of one colour: left blob, right blob, stereo.
_FEATURES = 2 * P.BLOB_SIZE + P.STEREO_SIZE
#: Velocity-filter state of one colour: left u, right u, stereo x.
_FILTERS = 2 * _VL + _VS
SIDES = ("left", "right")
SIGMA_PORTS = ("left_blob", "right_blob", "stereo")


class StereoPerception(LeafSystem):
    """sigma for every colour class: left/right image blobs and their 3-D position.

    Inputs: `left_image`, `right_image` (ImageRgba8U); with `depth`,
    `left_depth`, `right_depth` (ImageDepth32F, m; without them an extended
    blob is triangulated like a compact one); `left_camera_pose`,
    `right_camera_pose` (12-vectors [p_WC, R_WC row-major], the robot's own
    kinematics of its camera frames, e.g. from `ResourceKinematics`).

    Outputs: `{c}_left_blob`, `{c}_right_blob`, `{c}_stereo` per colour c.

    Args:
        colours: the colour classes segmented (their names name the ports).
        camera: the cameras' intrinsics (both cameras share them).
        period: update period, s (the camera rate; 0.1 s = 10 Hz).
        min_area: fewer matching pixels than this is "no stimulus", px^2.
        velocity_time_constant: low-pass time constant of u-dot and x-dot, s.
        max_gap: rays further apart than this are not one object, m.
        offset: update time offset, s: a little after the cameras sample, so
            each update segments the image just taken, with the pose it was
            taken from.
        depth: declare the depth inputs (they must then be connected). They
            are evaluated only when an extended blob is seen (never merely
            checked: `HasValue` on a port fed by a camera would render it).
        gated: declare an `active` input (1): while it is below 0.5 no image is
            read (a camera that renders on demand renders nothing), the
            features hold their last values and the velocity filters reset,
            so the first frame after the gap measures no velocity across it.
    """

    def __init__(self, colours: Sequence[ColourClass], camera: P.CameraModel, period: float = 0.1,
                 min_area: float = 12.0, velocity_time_constant: float = 0.1, max_gap: float = 0.05,
                 offset: float = 0.0, depth: bool = True, gated: bool = False):
        super().__init__()
        self.set_name("perception")
        self._colours = tuple(colours)
        names = [c.name for c in self._colours]
        if not names or len(set(names)) != len(names):
            raise ValueError(f"perception needs distinct colour classes, got {names}")
        self._camera, self._period = camera, period
        self._min_area, self._tau, self._max_gap = min_area, velocity_time_constant, max_gap
        image = AbstractValue.Make(ImageRgba8U())
        depth_value = AbstractValue.Make(ImageDepth32F())
        self._images = {s: self.DeclareAbstractInputPort(f"{s}_image", image) for s in SIDES}
        self._depths = ({s: self.DeclareAbstractInputPort(f"{s}_depth", depth_value) for s in SIDES}
                        if depth else {})
        self._poses = {s: self.DeclareVectorInputPort(f"{s}_camera_pose", 12) for s in SIDES}
        self._active = self.DeclareVectorInputPort("active", 1) if gated else None
        n = len(self._colours)
        self._features = self.DeclareDiscreteState(n * _FEATURES)
        self._filters = self.DeclareDiscreteState(n * _FILTERS)
        self.DeclarePeriodicDiscreteUpdateEvent(period_sec=period, offset_sec=offset, update=self._update)
        ticket = {self.xd_ticket()}
        spans = {"left_blob": (0, P.BLOB_SIZE), "right_blob": (P.BLOB_SIZE, 2 * P.BLOB_SIZE),
                 "stereo": (2 * P.BLOB_SIZE, _FEATURES)}
        for k, c in enumerate(names):
            for port, (a, b) in spans.items():
                self.DeclareVectorOutputPort(
                    f"{c}_{port}", b - a,
                    lambda ctx, out, a=k * _FEATURES + a, b=k * _FEATURES + b: self._calc_sigma(ctx, out, a, b),
                    prerequisites_of_calc=ticket)

    @property
    def colours(self) -> tuple[ColourClass, ...]:
        return self._colours

    @property
    def uses_depth(self) -> bool:
        """Whether the system has (and reads) the depth inputs."""
        return bool(self._depths)

    def sigma_port(self, colour: str, name: str):
        """The output port `name` (left_blob, right_blob or stereo) of colour `colour`."""
        return self.GetOutputPort(f"{colour}_{name}")

    def _calc_sigma(self, context, output, a: int, b: int) -> None:
        output.SetFromVector(context.get_discrete_state(self._features).get_value()[a:b])

    def _image(self, context, side: str) -> np.ndarray | None:
        port = self._images[side]
        if not port.HasValue(context):
            return None
        img = port.Eval(context)
        return np.asarray(img.data) if img.size() > 0 else None

    def _depth(self, context, side: str) -> np.ndarray | None:
        img = self._depths[side].Eval(context)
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
        if self._active is not None and not self._active.Eval(context)[0] > 0.5:
            discrete_state.set_value(self._filters, np.zeros(len(self._colours) * _FILTERS))
            return
        filters = np.array(context.get_discrete_state(self._filters).get_value())
        features = np.zeros(len(self._colours) * _FEATURES)
        blobs = {}
        for side in SIDES:
            img = self._image(context, side)
            blobs[side] = (P.colour_blobs(img, self._colours, self._min_area) if img is not None else
                           [P.ColourBlob(False, np.zeros(2), 0.0) for _ in self._colours])
        poses = {side: self._pose(context, side) for side in SIDES}
        depths: dict[str, np.ndarray | None] = {}  # rendered on first need, once per update
        for k in range(len(self._colours)):
            f0, s0 = k * _FEATURES, k * _FILTERS
            vectors = {}
            for j, side in enumerate(SIDES):
                bl = blobs[side][k]
                fs = slice(s0 + j * _VL, s0 + (j + 1) * _VL)
                filters[fs] = P.velocity_filter_step(filters[fs], bl.uv if bl.found else None, self._period,
                                                     self._tau)
                b = np.zeros(P.BLOB_SIZE)
                if bl.found:
                    b[P.BLOB_FOUND], b[P.BLOB_U:P.BLOB_V + 1], b[P.BLOB_AREA] = 1.0, bl.uv, bl.area
                    b[P.BLOB_UDOT:P.BLOB_VDOT + 1] = P.velocity_of(filters[fs])
                vectors[side] = b
                features[f0 + j * P.BLOB_SIZE:f0 + (j + 1) * P.BLOB_SIZE] = b
            left, right = blobs["left"][k], blobs["right"][k]
            found, x, volume = False, np.zeros(3), 0.0
            if poses["left"] is not None and poses["right"] is not None and left.found and right.found:
                if self._depths and (left.extended or right.extended):
                    if not depths:
                        depths = {side: self._depth(context, side) for side in SIDES}
                    found, x, volume = P.surface_features(left, right, [depths[s] for s in SIDES],
                                                          [poses[s] for s in SIDES], self._camera)
                else:
                    found, x, volume = P.stereo_features(vectors["left"], vectors["right"], poses["left"],
                                                         poses["right"], self._camera, self._max_gap)
            fs = slice(s0 + 2 * _VL, s0 + _FILTERS)
            filters[fs] = P.velocity_filter_step(filters[fs], x if found else None, self._period, self._tau)
            if found:
                s = np.zeros(P.STEREO_SIZE)
                s[P.STEREO_FOUND], s[P.STEREO_X], s[P.STEREO_VOLUME] = 1.0, x, volume
                s[P.STEREO_XDOT] = P.velocity_of(filters[fs])
                features[f0 + 2 * P.BLOB_SIZE:f0 + _FEATURES] = s
        if not np.all(np.isfinite(features)):
            features[~np.isfinite(features)] = 0.0  # belt and braces: no NaN leaves perception
        discrete_state.set_value(self._features, features)
        discrete_state.set_value(self._filters, filters)


def connect_perception(builder, perception: StereoPerception, station_system, camera_poses) -> None:
    """Wires a StereoPerception to the station's head cameras and the head's kinematics.

    Args:
        builder: the DiagramBuilder holding both.
        perception: the StereoPerception.
        station_system: the station Diagram as added to `builder`
            (`{side}_camera.rgb_image`, `{side}_camera.depth_image`).
        camera_poses: the system with `{side}_camera_pose` outputs (head kinematics).
    """
    for side in SIDES:
        builder.Connect(station_system.GetOutputPort(f"{side}_camera.rgb_image"),
                        perception.GetInputPort(f"{side}_image"))
        if perception.uses_depth:
            builder.Connect(station_system.GetOutputPort(f"{side}_camera.depth_image"),
                            perception.GetInputPort(f"{side}_depth"))
        builder.Connect(camera_poses.GetOutputPort(f"{side}_camera_pose"),
                        perception.GetInputPort(f"{side}_camera_pose"))
