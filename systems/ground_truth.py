"""Ground-truth poses of the scene objects: for tests and the sampled world only.

No controller may read this port: perception must find the objects in the
camera images. It exists so that tests can check perception against the truth
and the sampled world (a later issue) can record where things really were.
"""

from __future__ import annotations

from typing import Sequence

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform
from pydrake.common.eigen_geometry import Quaternion
from pydrake.systems.framework import BasicVector, LeafSystem


def unpack_object_poses(vector: Sequence[float], names: Sequence[str]) -> dict[str, RigidTransform]:
    """Turns an ``object_poses`` vector back into {name: X_WO}."""
    v = np.asarray(vector, dtype=float).reshape(len(names), 7)
    out = {}
    for name, row in zip(names, v):
        q = row[3:] / np.linalg.norm(row[3:])
        out[name] = RigidTransform(Quaternion(q), row[:3])
    return out


class ObjectPoses(LeafSystem):
    """Selects the scene objects' poses from the plant's body poses.

    Input ports:
        ``body_poses``: the plant's body poses (list of RigidTransform).

    Output ports:
        ``object_poses``: for each object in order, [x, y, z, qw, qx, qy, qz]
        (position in m, world frame; unit quaternion), a 7n-vector.

    Args:
        body_indices: plant body index of each object, in output order.
    """

    def __init__(self, body_indices: Sequence[int]):
        super().__init__()
        self._bodies = tuple(int(b) for b in body_indices)
        self.DeclareAbstractInputPort("body_poses", AbstractValue.Make([RigidTransform()]))
        self.DeclareVectorOutputPort("object_poses", 7 * len(self._bodies), self._calc_object_poses)

    def _calc_object_poses(self, context, output: BasicVector) -> None:
        poses = self.get_input_port(0).Eval(context)
        values = []
        for b in self._bodies:
            X = poses[b]
            q = X.rotation().ToQuaternion()
            values.extend([*X.translation(), q.w(), q.x(), q.y(), q.z()])
        output.SetFromVector(np.asarray(values, dtype=float))
