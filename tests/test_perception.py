"""Perception: colour segmentation, blobs, stereo triangulation, volume and velocity.

Synthetic images are ray-cast spheres seen by two pinhole cameras with the
head's intrinsics and baseline; the physics/render tests check the same
against the station's rendered images and ground truth.
"""

import colorsys
import math

import numpy as np
import pytest

from dexter_drake import perception as P
from dexter_drake.colours import COLOURS, FLOOR_RGBA, ROBOT_RGBA

CAMERA = P.CameraModel(320, 240, 0.9)
BASELINE = 0.22


def _camera_poses(yaw: float = 0.0, pitch: float = -0.3, origin=(0.0, 0.0, 1.5)):
    """Left/right camera poses X_WC (Drake convention: z forward, x right, y down)."""
    cy, sy, cp, sp = math.cos(yaw), math.sin(yaw), math.cos(pitch), math.sin(pitch)
    forward = np.array([cy * cp, sy * cp, sp])
    left = np.array([-sy, cy, 0.0])
    up = np.cross(forward, left)
    R = np.column_stack([-left, -up, forward])
    poses = []
    for sign in (1.0, -1.0):
        X = np.eye(4)
        X[:3, :3] = R
        X[:3, 3] = np.asarray(origin) + sign * 0.5 * BASELINE * left
        poses.append(X)
    return poses


def _render(X_WC, centre, radius, rgba=COLOURS["red"].rgba, background=FLOOR_RGBA):
    """Ray-casts a sphere into an RGBA image (uint8)."""
    v, u = np.mgrid[0:CAMERA.height, 0:CAMERA.width]
    c = CAMERA.principal_point
    rays = np.stack([(u - c[0]) / CAMERA.focal, (v - c[1]) / CAMERA.focal, np.ones_like(u, dtype=float)], -1)
    rays /= np.linalg.norm(rays, axis=-1, keepdims=True)
    c_C = X_WC[:3, :3].T @ (np.asarray(centre) - X_WC[:3, 3])
    along = rays @ c_C
    miss = np.linalg.norm(c_C) ** 2 - along ** 2
    hit = (miss <= radius ** 2) & (along > 0)
    img = np.empty((CAMERA.height, CAMERA.width, 4), dtype=np.uint8)
    img[:] = (np.asarray(background) * 255).astype(np.uint8)
    img[hit] = (np.asarray(rgba) * 255).astype(np.uint8)
    return img


def _blob_vector(found, uv, area, vel=(0.0, 0.0)):
    b = np.zeros(P.BLOB_SIZE)
    if found:
        b[P.BLOB_FOUND], b[P.BLOB_U:P.BLOB_V + 1], b[P.BLOB_AREA] = 1.0, uv, area
        b[P.BLOB_UDOT:P.BLOB_VDOT + 1] = vel
    return b


def test_hsv_matches_colorsys():
    rng = np.random.default_rng(0)
    pixels = rng.integers(0, 256, size=(50, 1, 3), dtype=np.uint8)
    h, s, v = P.rgb_to_hsv(pixels)
    for k in range(50):
        eh, es, ev = colorsys.rgb_to_hsv(*(pixels[k, 0] / 255.0))
        assert s[k, 0] == pytest.approx(es, abs=1e-6) and v[k, 0] == pytest.approx(ev, abs=1e-6)
        if es > 0:
            assert h[k, 0] == pytest.approx(eh * 360.0, abs=1e-3)


@pytest.mark.parametrize("name", sorted(COLOURS))
def test_each_colour_class_segments_itself_only(name):
    img = np.zeros((4, len(COLOURS) + 2, 4), dtype=np.uint8)
    for k, rgba in enumerate([c.rgba for c in COLOURS.values()] + [ROBOT_RGBA, FLOOR_RGBA]):
        img[:, k] = (np.asarray(rgba) * 255).astype(np.uint8)
    mask = P.segment(img, COLOURS[name])
    columns = np.nonzero(mask.any(axis=0))[0].tolist()
    assert columns == [list(COLOURS).index(name)]


def test_blank_or_malformed_image_is_no_stimulus():
    for img in (np.zeros((240, 320, 4), dtype=np.uint8), np.zeros((0, 0, 4), dtype=np.uint8), np.zeros((5,))):
        found, uv, area = P.blob_features(img, COLOURS["red"], 10)
        assert not found and np.all(np.isfinite(uv)) and np.all(uv == 0)


def test_centroids_and_triangulation_match_ground_truth_at_1m():
    rng = np.random.default_rng(7)
    for trial in range(20):
        yaw, pitch = rng.uniform(-0.5, 0.5), rng.uniform(-0.6, 0.0)
        X_WL, X_WR = _camera_poses(yaw, pitch)
        # A 4 cm ball about 1 m ahead of the cameras, off-centre.
        mid = 0.5 * (X_WL[:3, 3] + X_WR[:3, 3])
        centre = mid + X_WL[:3, :3] @ (CAMERA.ray(rng.uniform([90, 50], [230, 190])) * rng.uniform(0.9, 1.1))
        blobs = []
        for X in (X_WL, X_WR):
            found, uv, area = P.blob_features(_render(X, centre, 0.04), COLOURS["red"], 10)
            assert found
            truth = CAMERA.project(X[:3, :3].T @ (centre - X[:3, 3]))
            assert np.linalg.norm(uv - truth) < 1.0  # px
            blobs.append(_blob_vector(found, uv, area))
        found, x, volume = P.stereo_features(blobs[0], blobs[1], X_WL, X_WR, CAMERA)
        assert found
        assert np.linalg.norm(x - centre) < 0.01  # 1 cm at 1 m
        assert volume == pytest.approx(4 / 3 * math.pi * 0.04 ** 3, rel=0.2)


def _verge(X_WC, angle: float, sign: float) -> np.ndarray:
    """The camera turned inwards by `angle` about its own vertical image axis (+y),
    as the BiSight's vergence joints do (sign +1: left camera, -1: right)."""
    c, s = math.cos(angle), math.sin(angle)
    # Inwards is +x (right) in the left image, -x in the right: a turn about the camera's -y / +y.
    R_y = np.array([[c, 0.0, sign * s], [0.0, 1.0, 0.0], [-sign * s, 0.0, c]])
    X = X_WC.copy()
    X[:3, :3] = X_WC[:3, :3] @ R_y
    return X


def test_triangulation_with_verged_cameras_matches_ground_truth():
    rng = np.random.default_rng(8)
    for trial in range(20):
        yaw, pitch = rng.uniform(-0.5, 0.5), rng.uniform(-0.6, 0.0)
        X_WL, X_WR = _camera_poses(yaw, pitch)
        depth = rng.uniform(0.6, 1.2)
        centre = 0.5 * (X_WL[:3, 3] + X_WR[:3, 3]) + depth * X_WL[:3, 2] + X_WL[:3, :3] @ rng.uniform(-0.05, 0.05, 3)
        angles = rng.uniform(0.0, 0.3, size=2)
        X_WL, X_WR = _verge(X_WL, angles[0], 1.0), _verge(X_WR, angles[1], -1.0)
        blobs = []
        for X in (X_WL, X_WR):
            found, uv, area = P.blob_features(_render(X, centre, 0.04), COLOURS["red"], 10)
            assert found, (trial, angles)
            blobs.append(_blob_vector(found, uv, area))
        found, x, _ = P.stereo_features(blobs[0], blobs[1], X_WL, X_WR, CAMERA)
        assert found
        assert np.linalg.norm(x - centre) < 0.01, (trial, angles, x, centre)


def test_velocity_of_a_moving_ball_within_10_percent():
    X_WL, X_WR = _camera_poses(0.0, -0.3)
    velocity = np.array([0.0, 0.2, 0.0])  # m/s, across the view (world +y: image left)
    dt = 0.1
    mid = 0.5 * (X_WL[:3, 3] + X_WR[:3, 3])
    start = mid + X_WL[:3, :3] @ np.array([0.12, 0.05, 1.0])
    filters = [np.zeros(P.velocity_filter_size(2)) for _ in range(2)] + [np.zeros(P.velocity_filter_size(3))]
    for k in range(12):
        centre = start + velocity * k * dt
        blobs = []
        for side, X in enumerate((X_WL, X_WR)):
            found, uv, area = P.blob_features(_render(X, centre, 0.04), COLOURS["red"], 10)
            filters[side] = P.velocity_filter_step(filters[side], uv, dt, 0.1)
            blobs.append(_blob_vector(found, uv, area))
        found, x, _ = P.stereo_features(blobs[0], blobs[1], X_WL, X_WR, CAMERA)
        filters[2] = P.velocity_filter_step(filters[2], x, dt, 0.1)
    measured = P.velocity_of(filters[2])
    assert np.linalg.norm(measured - velocity) <= 0.1 * np.linalg.norm(velocity)
    # Image velocity against the projection's finite difference.
    X = X_WL
    uv_dot = (CAMERA.project(X[:3, :3].T @ (centre - X[:3, 3]))
              - CAMERA.project(X[:3, :3].T @ (centre - velocity * dt - X[:3, 3]))) / dt
    assert np.linalg.norm(P.velocity_of(filters[0]) - uv_dot) <= 0.1 * np.linalg.norm(uv_dot)


def test_velocity_filter_resets_when_the_stimulus_disappears():
    state = np.zeros(P.velocity_filter_size(2))
    for k in range(5):
        state = P.velocity_filter_step(state, np.array([10.0 * k, 0.0]), 0.1, 0.0)
    assert P.velocity_of(state)[0] == pytest.approx(100.0)
    state = P.velocity_filter_step(state, None, 0.1, 0.0)
    assert np.all(P.velocity_of(state) == 0.0)
    state = P.velocity_filter_step(state, np.array([500.0, 0.0]), 0.1, 0.0)
    assert np.all(P.velocity_of(state) == 0.0)  # no jump from the old position


def test_stereo_rejects_mismatched_blobs_and_nan_poses():
    X_WL, X_WR = _camera_poses()
    left = _blob_vector(True, np.array([100.0, 100.0]), 50)
    right = _blob_vector(True, np.array([300.0, 20.0]), 50)  # not the same point
    assert not P.stereo_features(left, right, X_WL, X_WR, CAMERA)[0]
    bad = X_WL.copy()
    bad[0, 3] = np.nan
    found, x, volume = P.stereo_features(left, left, bad, X_WR, CAMERA)
    assert not found and np.all(np.isfinite(x)) and np.isfinite(volume)


def test_image_jacobian_matches_finite_differences():
    p = np.array([0.1, -0.05, 0.9])
    J = CAMERA.image_jacobian(p)
    h = 1e-7
    for i in range(3):
        d = np.zeros(3)
        d[i] = h
        np.testing.assert_allclose(J[:, i], (CAMERA.project(p + d) - CAMERA.project(p - d)) / (2 * h), rtol=1e-5)


def test_perception_system_blank_images_and_nan_poses_give_no_nan():
    from pydrake.systems.sensors import ImageRgba8U

    from dexter_drake.systems.perception import StereoPerception

    dut = StereoPerception([COLOURS["red"], COLOURS["blue"]], CAMERA, 0.1)
    context = dut.CreateDefaultContext()
    X_WL, X_WR = _camera_poses()
    blank = ImageRgba8U(CAMERA.width, CAMERA.height)
    for side in ("left", "right"):
        dut.GetInputPort(f"{side}_image").FixValue(context, blank)
    nan_pose = np.full(12, np.nan)
    dut.GetInputPort("left_camera_pose").FixValue(context, nan_pose)
    dut.GetInputPort("right_camera_pose").FixValue(context, nan_pose)
    state = dut.EvalUniquePeriodicDiscreteUpdate(context)
    context.SetDiscreteState(state)
    for c in ("red", "blue"):
        for port in ("left_blob", "right_blob", "stereo"):
            value = dut.GetOutputPort(f"{c}_{port}").Eval(context)
            assert np.all(np.isfinite(value)) and np.all(value == 0.0)


def test_perception_system_finds_a_rendered_ball():
    from pydrake.systems.sensors import ImageRgba8U

    from dexter_drake.control_laws import pose_vector
    from dexter_drake.systems.perception import StereoPerception
    from pydrake.math import RigidTransform, RotationMatrix

    dut = StereoPerception([COLOURS["red"], COLOURS["blue"]], CAMERA, 0.1)
    context = dut.CreateDefaultContext()
    X_WL, X_WR = _camera_poses()
    centre = X_WL[:3, 3] + X_WL[:3, :3] @ np.array([0.05, 0.02, 1.0])
    for side, X in (("left", X_WL), ("right", X_WR)):
        image = ImageRgba8U(CAMERA.width, CAMERA.height)
        image.mutable_data[:] = _render(X, centre, 0.04)
        dut.GetInputPort(f"{side}_image").FixValue(context, image)
        dut.GetInputPort(f"{side}_camera_pose").FixValue(
            context, pose_vector(RigidTransform(RotationMatrix(X[:3, :3]), X[:3, 3])))
    context.SetDiscreteState(dut.EvalUniquePeriodicDiscreteUpdate(context))
    stereo = dut.GetOutputPort("red_stereo").Eval(context)
    assert stereo[P.STEREO_FOUND] == 1.0
    assert np.linalg.norm(stereo[P.STEREO_X] - centre) < 0.01
    assert dut.GetOutputPort("blue_stereo").Eval(context)[P.STEREO_FOUND] == 0.0


def test_colour_blobs_convert_once_and_match_each_colour_segmented_alone():
    """One HSV conversion for every colour gives the same blobs as segmenting each alone."""
    X_WL, _ = _camera_poses()
    forward = X_WL[:3, :3] @ np.array([0.0, 0.0, 1.0])
    img = _render(X_WL, X_WL[:3, 3] + 1.0 * forward, 0.04, rgba=COLOURS["red"].rgba)
    blue = _render(X_WL, X_WL[:3, 3] + X_WL[:3, :3] @ np.array([-0.2, 0.1, 1.2]), 0.05, rgba=COLOURS["blue"].rgba)
    img = np.where((blue == (np.asarray(COLOURS["blue"].rgba) * 255).astype(np.uint8)).all(-1, keepdims=True),
                   blue, img)
    colours = [COLOURS[c] for c in ("red", "yellow", "blue")]
    dut = P.colour_blobs(img, colours, 12.0)
    for colour, got in zip(colours, dut):
        found, uv, area = P.blob_features(img, colour, 12.0)
        assert got.found == found and got.area == area
        np.testing.assert_array_equal(got.uv, uv)
        assert not got.extended
    assert dut[0].found and dut[2].found and not dut[1].found
    assert [b.found for b in P.colour_blobs(np.zeros((0, 0, 4), np.uint8), colours, 12.0)] == [False] * 3


def test_touches_border_and_nearest_blob_pixel():
    dut = np.zeros((20, 30), dtype=bool)
    assert not P.touches_border(dut) and P.nearest_blob_pixel(dut, np.array([5.0, 5.0])) is None
    dut[5:10, 5:10] = True
    assert not P.touches_border(dut)
    assert P.nearest_blob_pixel(dut, np.array([7.0, 6.0])) == (6, 7)  # (u, v) -> (row, col)
    for edge in (np.s_[0, 3], np.s_[-1, 3], np.s_[3, 0], np.s_[3, -1]):
        m = dut.copy()
        m[edge] = True
        assert P.touches_border(m)
    ring = np.zeros((20, 30), dtype=bool)
    ring[2:18, 2:28] = True
    ring[6:14, 8:22] = False  # a hole at the centroid (a ball on the table)
    found, uv, _ = P.blob(ring, 1.0)
    row, col = P.nearest_blob_pixel(ring, uv)
    assert ring[row, col] and abs(col - uv[0]) + abs(row - uv[1]) < 6.0


def _plane_depth(X_WC, height, extent=((-10, 10), (-10, 10))):
    """Depth image (m along the optical axis) of the plane z = height inside `extent`; inf elsewhere."""
    v, u = np.mgrid[0:CAMERA.height, 0:CAMERA.width]
    c = CAMERA.principal_point
    rays = np.stack([(u - c[0]) / CAMERA.focal, (v - c[1]) / CAMERA.focal, np.ones(u.shape)], -1)
    d_W = rays @ X_WC[:3, :3].T
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (height - X_WC[2, 3]) / d_W[..., 2]
    p = X_WC[:3, 3] + t[..., None] * d_W
    inside = (t > 0) & (p[..., 0] >= extent[0][0]) & (p[..., 0] <= extent[0][1]) & \
        (p[..., 1] >= extent[1][0]) & (p[..., 1] <= extent[1][1])
    return np.where(inside, t, np.inf).astype(np.float32), inside


def test_back_projection_inverts_projection():
    X_WL, _ = _camera_poses(yaw=0.3)
    p_W = np.array([0.9, 0.4, 0.8])
    p_C = X_WL[:3, :3].T @ (p_W - X_WL[:3, 3])
    u, v = CAMERA.project(p_C)
    # At an exact pixel centre the back-projection returns the point itself.
    dut = P.back_project((7, 11), 1.3, X_WL, CAMERA)
    q_C = X_WL[:3, :3].T @ (dut - X_WL[:3, 3])
    np.testing.assert_allclose(CAMERA.project(q_C), [11.0, 7.0], atol=1e-9)
    assert q_C[2] == pytest.approx(1.3)
    assert P.depth_at(np.full((4, 4), np.inf, np.float32), (1, 1)) is None
    assert P.depth_at(np.zeros((4, 4), np.float32), (1, 1)) is None
    assert P.depth_at(np.ones((4, 4, 1), np.float32), (9, 1)) is None
    assert P.depth_at(np.full((4, 4, 1), 0.5, np.float32), (1, 1)) == 0.5
    del u, v


def test_surface_point_of_a_table_top_lies_on_it_from_several_head_poses():
    """The table filling the view: the depth point at the blob centroids lies on the top."""
    height, extent = 0.75, ((0.4, 1.6), (-0.8, 0.8))
    for yaw, pitch in ((0.0, -0.6), (0.25, -0.5), (-0.3, -0.7)):
        X_WL, X_WR = _camera_poses(yaw=yaw, pitch=pitch)
        images, masks = zip(*(_plane_depth(X, height, extent) for X in (X_WL, X_WR)))
        blobs = [P.blob(m, 12.0) for m in masks]
        assert all(b[0] for b in blobs) and all(P.touches_border(m) for m in masks)
        pixels = [P.nearest_blob_pixel(m, b[1]) for m, b in zip(masks, blobs)]
        dut = P.surface_point(pixels, images, [X_WL, X_WR], CAMERA)
        assert abs(dut[2] - height) < 1e-3
        assert extent[0][0] <= dut[0] <= extent[0][1] and extent[1][0] <= dut[1] <= extent[1][1]
    # No depth measured at the blob pixels: no point.
    assert P.surface_point(pixels, [np.full_like(images[0], np.inf)] * 2, [X_WL, X_WR], CAMERA) is None
    assert P.surface_point([None, None], images, [X_WL, X_WR], CAMERA) is None


def test_colour_blobs_equal_full_image_segmentation_on_random_images():
    """The saturation pre-selection drops no pixel the full HSV segmentation keeps."""
    rng = np.random.default_rng(3)
    colours = list(COLOURS.values())
    for k in range(6):
        img = rng.integers(0, 256, size=(24, 32, 4), dtype=np.uint8)
        if k % 2:  # near the saturation/value thresholds
            img[..., :3] = np.clip(img[..., :3] // 4 + 30, 0, 255).astype(np.uint8)
        dut = P.colour_blobs(img, colours, 1.0)
        for colour, got in zip(colours, dut):
            mask = P.segment(img, colour)
            found, uv, area = P.blob(mask, 1.0)
            assert (got.found, got.area) == (found, area), colour.name
            np.testing.assert_array_equal(got.uv, uv)
            if found:
                assert got.extended == P.touches_border(mask)
                assert got.pixel == P.nearest_blob_pixel(mask, uv)


def test_equivalent_radius_inverts_the_sphere_volume():
    r = 0.04
    assert P.equivalent_radius(4.0 / 3.0 * math.pi * r ** 3) == pytest.approx(r, rel=1e-12)
    assert P.equivalent_radius(0.0) == 0.0
    assert P.equivalent_radius(float("nan")) == 0.0
    assert P.equivalent_radius(-1.0) == 0.0
