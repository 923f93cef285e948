"""A SceneGraph of its own for the head cameras, updated only when they render.

Why a second SceneGraph: a SceneGraph that holds a render engine moves every
perception geometry in that engine on every pose update, and the discrete
plant updates poses at every step (1 kHz) for its contact queries. For the
station that cost about 0.4 s per simulated second, rendering nothing. Here
the plant's SceneGraph has no renderer; the cameras render from a second
SceneGraph holding a copy of the perception geometry, whose frame poses come
from the plant's body poses through `BodyFramePoses`. That copy is only
pulled, and so only updated, when a camera samples an image (10 Hz).
"""

from __future__ import annotations

from typing import Mapping

from pydrake.common.value import AbstractValue
from pydrake.geometry import (
    FramePoseVector, GeometryFrame, GeometryInstance, Role, SceneGraph)
from pydrake.math import RigidTransform
from pydrake.systems.framework import LeafSystem


class BodyFramePoses(LeafSystem):
    """Copies plant body poses onto the camera scene's frames.

    Input ports:
        ``body_poses``: the plant's body poses (list of RigidTransform, world).

    Output ports:
        ``geometry_pose``: a FramePoseVector for the camera scene's source.

    Args:
        frames: {render FrameId: plant body index}.
    """

    def __init__(self, frames: Mapping[object, int]):
        super().__init__()
        self._frames = tuple((fid, int(b)) for fid, b in frames.items())
        self.DeclareAbstractInputPort("body_poses", AbstractValue.Make([RigidTransform()]))
        self.DeclareAbstractOutputPort(
            "geometry_pose", lambda: AbstractValue.Make(FramePoseVector()), self._calc_geometry_pose)

    def _calc_geometry_pose(self, context, output) -> None:
        poses = self.get_input_port(0).Eval(context)
        value = output.get_mutable_value()
        value.clear()
        for frame_id, body in self._frames:
            value.set_value(frame_id, poses[body])


def add_camera_scene(builder, plant, scene_graph, renderer_name: str, render_engine):
    """Adds the camera SceneGraph, a copy of the plant's perception geometry.

    Args:
        builder: the DiagramBuilder holding `plant` and `scene_graph`.
        plant: the finalised plant (its geometry registered in `scene_graph`).
        scene_graph: the plant's SceneGraph (gets no renderer).
        renderer_name: name to give the render engine.
        render_engine: e.g. MakeRenderEngineVtk(RenderEngineVtkParams()).

    Returns:
        (camera_scene, {plant body index: render FrameId}).
    """
    camera_scene = builder.AddNamedSystem("camera_scene", SceneGraph())
    camera_scene.AddRenderer(renderer_name, render_engine)
    source = camera_scene.RegisterSource("dexter_perception")
    inspector = scene_graph.model_inspector()
    world_frame = inspector.world_frame_id()
    body_frames: dict[int, object] = {}
    for gid in inspector.GetAllGeometryIds(Role.kPerception):
        frame_id = inspector.GetFrameId(gid)
        instance = GeometryInstance(inspector.GetPoseInFrame(gid), inspector.GetShape(gid).Clone(),
                                    inspector.GetName(gid))
        if frame_id == world_frame:
            new_id = camera_scene.RegisterAnchoredGeometry(source, instance)
        else:
            body = int(plant.GetBodyFromFrameId(frame_id).index())
            if body not in body_frames:
                body_frames[body] = camera_scene.RegisterFrame(
                    source, GeometryFrame(inspector.GetName(frame_id)))
            new_id = camera_scene.RegisterGeometry(source, body_frames[body], instance)
        camera_scene.AssignRole(source, new_id, inspector.GetPerceptionProperties(gid))
    poses = builder.AddNamedSystem("camera_scene_poses", BodyFramePoses(
        {fid: body for body, fid in body_frames.items()}))
    builder.Connect(plant.get_body_poses_output_port(), poses.get_input_port())
    builder.Connect(poses.get_output_port(), camera_scene.get_source_pose_port(source))
    return camera_scene, body_frames
