"""Visual feedback signals sigma: colour segmentation, blobs, velocities, stereo.

The paper's visual sigmas respond to "hue-, saturation-, or intensity-space"
features (Fig. 2) and give, per camera, a blob centroid u (px), its area
gamma_u (px^2) and its velocity u-dot (px/s); from both cameras, a triangulated
position x (m, world frame), an estimated volume gamma_x (m^3) and a velocity
x-dot (m/s) (Sec. IV-A.1). All of it is plain numpy on images and poses.

Camera conventions follow Drake's `RgbdSensor`/`CameraInfo`: the camera frame
C has +x right, +y down, +z along the optical axis; pixel (u, v) = (column,
row); focal lengths and principal point as `CameraInfo(width, height, fov_y)`.
Poses are 4x4 homogeneous matrices X_WC (or (R_WC, p_WC) pairs).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from dexter_drake.colours import ColourClass

# Layout of a blob feature vector (one camera): found flag, centroid, area, velocity.
BLOB_SIZE = 6
BLOB_FOUND, BLOB_U, BLOB_V, BLOB_AREA, BLOB_UDOT, BLOB_VDOT = range(BLOB_SIZE)
# Layout of a stereo feature vector: found flag, position, volume, velocity.
STEREO_SIZE = 8
STEREO_FOUND, STEREO_X, STEREO_VOLUME, STEREO_XDOT = 0, slice(1, 4), 4, slice(5, 8)


@dataclasses.dataclass(frozen=True)
class CameraModel:
    """A pinhole camera with square pixels, as Drake's CameraInfo(width, height, fov_y).

    Attributes:
        width, height: image size, px.
        fov_y: vertical field of view, rad.
    """

    width: int
    height: int
    fov_y: float

    @property
    def focal(self) -> float:
        """Focal length f_x = f_y, px."""
        return 0.5 * self.height / math.tan(0.5 * self.fov_y)

    @property
    def principal_point(self) -> np.ndarray:
        """(c_x, c_y), px: the image centre, where track drives the blob."""
        return np.array([0.5 * self.width - 0.5, 0.5 * self.height - 0.5])

    def project(self, p_C: np.ndarray) -> np.ndarray:
        """Pixel (u, v) of a point in the camera frame (z > 0), px."""
        c = self.principal_point
        return np.array([self.focal * p_C[0] / p_C[2] + c[0], self.focal * p_C[1] / p_C[2] + c[1]])

    def ray(self, uv: np.ndarray) -> np.ndarray:
        """Direction (camera frame, z = 1) of the ray through pixel (u, v)."""
        c = self.principal_point
        return np.array([(uv[0] - c[0]) / self.focal, (uv[1] - c[1]) / self.focal, 1.0])

    def image_jacobian(self, p_C: np.ndarray) -> np.ndarray:
        """d(u, v)/d p_C, 2 x 3, px/m (the point's interaction matrix)."""
        f = self.focal
        x, y, z = p_C[0], p_C[1], p_C[2]
        return np.array([[f / z, 0.0 * z, -f * x / (z * z)],
                         [0.0 * z, f / z, -f * y / (z * z)]])


def point_in_camera_jacobian(R_WC: np.ndarray, p_WC: np.ndarray, p_W: np.ndarray,
                             J_w: np.ndarray, J_v: np.ndarray) -> np.ndarray:
    """d p_C / d q for a world-fixed point seen from a moving camera, 3 x n.

    With p_C = R_CW (p_W - p_WC), omega = J_w qdot and v = J_v qdot (the camera
    frame's spatial velocity in the world frame),
    d p_C / d q = R_CW ([p_W - p_WC]x J_w - J_v).
    """
    r = np.asarray(p_W) - np.asarray(p_WC)
    skew = np.array([[0.0 * r[0], -r[2], r[1]], [r[2], 0.0 * r[0], -r[0]], [-r[1], r[0], 0.0 * r[0]]])
    return np.asarray(R_WC).T @ (skew @ np.asarray(J_w) - np.asarray(J_v))


def rgb_to_hsv(rgb: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Hue (deg, [0, 360)), saturation and value ([0, 1]) of an 8-bit RGB(A) image."""
    img = np.asarray(rgb)
    r = img[..., 0].astype(np.float32)
    g = img[..., 1].astype(np.float32)
    b = img[..., 2].astype(np.float32)
    cmax = np.maximum(np.maximum(r, g), b)
    cmin = np.minimum(np.minimum(r, g), b)
    delta = cmax - cmin
    safe = np.where(delta > 0, delta, 1.0)
    hue = np.where(cmax == r, ((g - b) / safe) % 6.0,
                   np.where(cmax == g, (b - r) / safe + 2.0, (r - g) / safe + 4.0)) * 60.0
    hue = np.where(delta > 0, hue, 0.0)
    sat = np.where(cmax > 0, delta / np.where(cmax > 0, cmax, 1.0), 0.0)
    return hue, sat, cmax / 255.0


def segment_hsv(hsv: tuple[np.ndarray, np.ndarray, np.ndarray], colour: ColourClass) -> np.ndarray:
    """Boolean mask of the pixels of an HSV image (`rgb_to_hsv`) in a colour class's band.

    Converting an image to HSV costs more than thresholding it, so a perception
    that segments several colour classes converts each image once and calls
    this per class.
    """
    hue, sat, val = hsv
    lo, hi = colour.hue_range_deg
    in_hue = (hue >= lo) & (hue <= hi) if lo <= hi else (hue >= lo) | (hue <= hi)
    return in_hue & (sat >= colour.min_saturation) & (val >= colour.min_value)


def segment(rgb: np.ndarray, colour: ColourClass) -> np.ndarray:
    """Boolean mask of the pixels in a colour class's hue/saturation/value band."""
    return segment_hsv(rgb_to_hsv(rgb), colour)


def blob(mask: np.ndarray, min_area: float) -> tuple[bool, np.ndarray, float]:
    """Centroid and area of the pixels in `mask`.

    Args:
        mask: H x W booleans.
        min_area: fewer pixels than this is "no stimulus".

    Returns:
        (found, (u, v) px, area px^2); (0, 0) and the area when not found.
    """
    rows, cols = np.nonzero(mask)
    area = float(rows.size)
    if area < max(min_area, 1.0):
        return False, np.zeros(2), area
    return True, np.array([cols.mean(), rows.mean()]), area


def blob_features(rgb: np.ndarray, colour: ColourClass, min_area: float) -> tuple[bool, np.ndarray, float]:
    """Segments `rgb` for `colour` and returns its blob (see `blob`).

    A missing or empty image (size 0), or an image of the wrong shape, gives
    "no stimulus" rather than an error: perception must not stop the robot.
    """
    img = np.asarray(rgb)
    if img.ndim != 3 or img.shape[2] < 3 or img.size == 0:
        return False, np.zeros(2), 0.0
    return blob(segment(img, colour), min_area)


def touches_border(mask: np.ndarray) -> bool:
    """Whether any pixel of `mask` lies on the image border.

    A blob cut by the border continues out of view: an extended surface (the
    table top), not a compact object wholly in view.
    """
    m = np.asarray(mask, dtype=bool)
    if m.ndim != 2 or m.size == 0:
        return False
    return bool(m[0].any() or m[-1].any() or m[:, 0].any() or m[:, -1].any())


@dataclasses.dataclass(frozen=True)
class ColourBlob:
    """One colour class's blob in one image.

    Attributes:
        found: at least `min_area` pixels matched.
        uv: centroid (u, v), px ((0, 0) when not found).
        area: matching pixels, px^2.
        extended: the blob touches the image border (see `touches_border`).
        pixel: (row, col) of the blob pixel nearest the centroid (the
            centroid's own pixel when it is in the blob), or None.
    """

    found: bool
    uv: np.ndarray
    area: float
    extended: bool = False
    pixel: tuple[int, int] | None = None


def nearest_blob_pixel(mask: np.ndarray, uv: np.ndarray) -> tuple[int, int] | None:
    """(row, col) of the mask pixel nearest pixel `uv` = (u, v); None for an empty mask.

    The centroid of a non-convex blob (a table top with a ball on it) need not
    lie on the blob; its nearest blob pixel does.
    """
    m = np.asarray(mask, dtype=bool)
    col, row = int(round(float(uv[0]))), int(round(float(uv[1])))
    if 0 <= row < m.shape[0] and 0 <= col < m.shape[1] and m[row, col]:
        return row, col
    rows, cols = np.nonzero(m)
    if rows.size == 0:
        return None
    k = int(np.argmin((rows - float(uv[1])) ** 2 + (cols - float(uv[0])) ** 2))
    return int(rows[k]), int(cols[k])


def colour_blobs(rgb: np.ndarray, colours, min_area: float) -> list[ColourBlob]:
    """Every colour class's blob in one image, converting it to HSV once.

    Args:
        rgb: H x W x 3 (or 4) 8-bit image.
        colours: the ColourClasses, in output order.
        min_area: fewer pixels than this is "no stimulus", px^2.

    Returns:
        One ColourBlob per colour. A missing, empty or misshapen image gives
        "no stimulus" for every colour (perception must not stop the robot).
    """
    img = np.asarray(rgb)
    if img.ndim != 3 or img.shape[2] < 3 or img.size == 0:
        return [ColourBlob(False, np.zeros(2), 0.0) for _ in colours]
    height, width = img.shape[:2]
    idx = saturated_pixels(img, min(c.min_saturation for c in colours), min(c.min_value for c in colours))
    hsv = rgb_to_hsv(img.reshape(-1, img.shape[2])[idx])  # exactly the full image's HSV at those pixels
    out = []
    for colour in colours:
        sel = idx[segment_hsv(hsv, colour)]  # flat indices, row-major, as np.nonzero(mask)
        area = float(sel.size)
        if area < max(min_area, 1.0):
            out.append(ColourBlob(False, np.zeros(2), area))
            continue
        rows, cols = np.divmod(sel, width)
        uv = np.array([cols.mean(), rows.mean()])
        mask = np.zeros(height * width, dtype=bool)
        mask[sel] = True
        mask = mask.reshape(height, width)
        out.append(ColourBlob(True, uv, area, touches_border(mask), nearest_blob_pixel(mask, uv)))
    return out


def saturated_pixels(rgb: np.ndarray, min_saturation: float, min_value: float) -> np.ndarray:
    """Flat (row-major) indices of the pixels that may pass a band with these minima.

    A cheap 8-bit pre-selection with a margin of one intensity level, so it
    keeps every pixel whose exact HSV (`rgb_to_hsv`) passes `sat >=
    min_saturation` and `val >= min_value`; only those are converted to HSV.
    On the station's images most pixels (the grey robot, floor and sky) are
    unsaturated and drop out here.
    """
    img = np.asarray(rgb)
    r, g, b = img[..., 0], img[..., 1], img[..., 2]
    cmax = np.maximum(np.maximum(r, g), b).astype(np.float32)
    cmin = np.minimum(np.minimum(r, g), b).astype(np.float32)
    keep = (cmax >= 255.0 * min_value - 1.0) & (cmax - cmin >= min_saturation * cmax - 1.0)
    return np.flatnonzero(keep)


# A velocity filter's state: previous value (k), filtered velocity (k), has-previous flag.
def velocity_filter_size(k: int) -> int:
    """Length of the state of a k-dimensional velocity filter."""
    return 2 * k + 1


def velocity_filter_step(state: np.ndarray, value: np.ndarray | None, dt: float,
                         time_constant: float) -> np.ndarray:
    """First-order low-pass filtered finite-difference velocity.

    v_k = v_{k-1} + a ((x_k - x_{k-1}) / dt - v_{k-1}), a = dt / (tau + dt); the
    first difference initialises v. `value=None` (no stimulus) resets the
    filter, so a reappearing blob does not produce a spurious jump.

    Args:
        state: [previous value (k), velocity (k), has-previous], see
            `velocity_filter_size`.
        value: the new sample (k) or None.
        dt: time since the previous sample, s (> 0).
        time_constant: tau, s (0: raw finite difference).

    Returns:
        The new state.
    """
    k = (len(state) - 1) // 2
    new = np.array(state, dtype=float, copy=True)
    if value is None or not np.all(np.isfinite(value)):
        new[:] = 0.0
        return new
    value = np.asarray(value, dtype=float)
    if new[2 * k] < 1:
        new[:k], new[k:2 * k], new[2 * k] = value, 0.0, 1
        return new
    raw = (value - new[:k]) / dt
    if new[2 * k] < 2:
        new[k:2 * k] = raw
    else:
        a = dt / (time_constant + dt)
        new[k:2 * k] += a * (raw - new[k:2 * k])
    new[:k], new[2 * k] = value, 2
    return new


def velocity_of(state: np.ndarray) -> np.ndarray:
    """The filtered velocity held in a velocity-filter state (0 before two samples)."""
    k = (len(state) - 1) // 2
    return np.array(state[k:2 * k]) if state[2 * k] >= 2 else np.zeros(k)


def triangulate(uv_left: np.ndarray, uv_right: np.ndarray, X_WL: np.ndarray, X_WR: np.ndarray,
                camera: CameraModel) -> tuple[np.ndarray, float]:
    """Midpoint triangulation of a point seen at pixel `uv_left` and `uv_right`.

    The point is the midpoint of the shortest segment between the two viewing
    rays (world frame). Returns (x_W, gap): gap is the length of that segment
    (m), large when the two blobs are not the same object. Parallel rays give
    (NaN x 3, inf).
    """
    oL, oR = X_WL[:3, 3], X_WR[:3, 3]
    dL = X_WL[:3, :3] @ camera.ray(uv_left)
    dR = X_WR[:3, :3] @ camera.ray(uv_right)
    dL, dR = dL / np.linalg.norm(dL), dR / np.linalg.norm(dR)
    w = oL - oR
    b = dL @ dR
    denom = 1.0 - b * b
    if denom < 1e-12:
        return np.full(3, np.nan), math.inf
    d, e = dL @ w, dR @ w
    s = (b * e - d) / denom
    t = (e - b * d) / denom
    pL, pR = oL + s * dL, oR + t * dR
    if s <= 0.0 or t <= 0.0:
        return np.full(3, np.nan), math.inf  # behind a camera
    return 0.5 * (pL + pR), float(np.linalg.norm(pL - pR))


def estimate_volume(area_px: float, depth: float, camera: CameraModel) -> float:
    """gamma_x: volume of the sphere whose image has `area_px` at `depth`, m^3.

    A blob of area A px^2 at depth z has a sphere-equivalent radius
    r = sqrt(A / pi) z / f; gamma_x = 4/3 pi r^3.
    """
    if not (area_px > 0.0 and depth > 0.0):
        return 0.0
    r = math.sqrt(area_px / math.pi) * depth / camera.focal
    return 4.0 / 3.0 * math.pi * r ** 3


def equivalent_radius(volume: float) -> float:
    """The radius of the sphere of volume gamma_x (m^3), m; 0 for no or bad volume.

    The inverse of `estimate_volume`'s last step: r = (3 gamma / (4 pi))^(1/3).
    """
    if not (math.isfinite(volume) and volume > 0.0):
        return 0.0
    return (3.0 * volume / (4.0 * math.pi)) ** (1.0 / 3.0)


def stereo_features(left: np.ndarray, right: np.ndarray, X_WL: np.ndarray, X_WR: np.ndarray,
                    camera: CameraModel, max_gap: float = 0.05) -> tuple[bool, np.ndarray, float]:
    """Triangulated position and volume from two blob feature vectors.

    Args:
        left, right: blob feature vectors (see BLOB_* indices).
        X_WL, X_WR: camera poses, 4x4.
        camera: the (shared) intrinsics.
        max_gap: rays further apart than this (m) are not the same point.

    Returns:
        (found, x_W, volume m^3). Not found when either blob is missing, the
        rays diverge or any number is not finite.
    """
    if left[BLOB_FOUND] < 0.5 or right[BLOB_FOUND] < 0.5:
        return False, np.zeros(3), 0.0
    if not (np.all(np.isfinite(X_WL)) and np.all(np.isfinite(X_WR))):
        return False, np.zeros(3), 0.0
    x, gap = triangulate(left[BLOB_U:BLOB_V + 1], right[BLOB_U:BLOB_V + 1], X_WL, X_WR, camera)
    if not (gap <= max_gap and np.all(np.isfinite(x))):
        return False, np.zeros(3), 0.0
    return True, x, volume_at(x, 0.5 * (left[BLOB_AREA] + right[BLOB_AREA]), (X_WL, X_WR), camera)


def volume_at(x: np.ndarray, area_px: float, poses, camera: CameraModel) -> float:
    """gamma_x of a blob of mean area `area_px` (px^2) whose 3-D point is x (m, world):
    `estimate_volume` at x's mean depth along the cameras' optical axes (poses X_WC, 4x4)."""
    depths = [float((X[:3, :3].T @ (x - X[:3, 3]))[2]) for X in poses]
    return estimate_volume(area_px, float(np.mean(depths)), camera)


def back_project(pixel: tuple[int, int], depth: float, X_WC: np.ndarray, camera: CameraModel) -> np.ndarray:
    """World point seen at pixel (row, col) at `depth` (m along the optical axis, as Drake's
    32-bit depth images), camera pose X_WC (4x4)."""
    row, col = pixel
    p_C = camera.ray(np.array([float(col), float(row)])) * float(depth)
    return X_WC[:3, :3] @ p_C + X_WC[:3, 3]


def depth_at(depth_image: np.ndarray, pixel: tuple[int, int]) -> float | None:
    """Depth (m) at pixel (row, col) of an H x W (x 1) depth image; None where it is not a
    measurement (out of the image, NaN, 0 = nearer than the near plane, inf = beyond range)."""
    d = np.asarray(depth_image)
    if d.ndim == 3:
        d = d[..., 0]
    row, col = pixel
    if d.ndim != 2 or not (0 <= row < d.shape[0] and 0 <= col < d.shape[1]):
        return None
    z = float(d[row, col])
    return z if (math.isfinite(z) and z > 0.0) else None


def surface_point(pixels, depth_images, poses, camera: CameraModel) -> np.ndarray | None:
    """3-D point of an extended blob from depth: the mean of each camera's back-projection.

    An extended surface (the table top filling the view) has image centroids
    that are different physical points in the two cameras, so triangulating
    them is meaningless; the depth at each centroid pixel is a point on the
    surface itself. The result is the average over the cameras that measured
    a depth there.

    Args:
        pixels: per camera, the blob pixel (row, col) at the centroid (or None).
        depth_images: per camera, the depth image (m) (or None).
        poses: per camera, X_WC (4x4) (or None).
        camera: the (shared) intrinsics.

    Returns:
        x_W (m), or None if no camera measured a depth at its blob pixel.
    """
    points = []
    for pixel, depth, X in zip(pixels, depth_images, poses):
        if pixel is None or depth is None or X is None or not np.all(np.isfinite(X)):
            continue
        z = depth_at(depth, pixel)
        if z is not None:
            points.append(back_project(pixel, z, X, camera))
    if not points:
        return None
    x = np.mean(points, axis=0)
    return x if np.all(np.isfinite(x)) else None


def surface_features(left: ColourBlob, right: ColourBlob, depth_images, poses,
                     camera: CameraModel) -> tuple[bool, np.ndarray, float]:
    """Position and volume of an extended blob seen in both images, from depth.

    As `stereo_features` for compact blobs: (found, x_W m, volume m^3), with x
    from `surface_point` at each blob's centroid pixel (depth images and poses
    X_WC per camera, left then right). Not found when neither camera measured
    a depth there.
    """
    x = surface_point([left.pixel, right.pixel], depth_images, poses, camera)
    if x is None:
        return False, np.zeros(3), 0.0
    return True, x, volume_at(x, 0.5 * (left.area + right.area), poses, camera)
