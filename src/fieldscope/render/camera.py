"""Cameras: perspective and orthographic, orbiting a target, framing a field's bounds.

Conventions (DESIGN.md): azimuth 0 and elevation 0 look along −z with +x to the right and +y up in the
image; row 0 of an image is its top. Azimuth turns the eye about +y towards +x, elevation lifts it
towards +y. :class:`Camera` is the JSON-serialisable description; :meth:`Camera.params` turns it into the
device struct read by :func:`generate_ray`.
"""

from __future__ import annotations

import math
from typing import Literal

import numpy as np
import warp as wp
from pydantic import Field

from ..errors import InvalidParameterError
from ..models import Model


@wp.struct
class CameraParams:
    """Device-side camera: an orthonormal frame and the image-plane half extents."""

    eye: wp.vec3
    right: wp.vec3
    up: wp.vec3
    forward: wp.vec3
    half_w: float  # perspective: tan(half horizontal fov); ortho: half image width in world units
    half_h: float
    ortho: int
    width: int
    height: int


@wp.func
def image_plane(cam: CameraParams, x: float, y: float) -> wp.vec2:
    """Image-plane coordinates (u, v) of image position (``x``, ``y``) in pixels from the top-left corner:
    the offsets along right and up (orthographic: field units; perspective: per unit of depth)."""
    return wp.vec2((2.0 * x / float(cam.width) - 1.0) * cam.half_w, (1.0 - 2.0 * y / float(cam.height)) * cam.half_h)


@wp.func
def to_pixel(cam: CameraParams, p: wp.vec3) -> wp.vec3:
    """Image position (x, y in pixels from the top-left) and depth along the view of point ``p`` (the
    inverse of :func:`image_plane` and :func:`generate_ray`)."""
    q = p - cam.eye
    z = wp.dot(q, cam.forward)
    u = wp.dot(q, cam.right)
    v = wp.dot(q, cam.up)
    if cam.ortho == 0:
        u = u / wp.max(z, 1.0e-30)
        v = v / wp.max(z, 1.0e-30)
    x = (u / cam.half_w + 1.0) * 0.5 * float(cam.width)
    y = (1.0 - v / cam.half_h) * 0.5 * float(cam.height)
    return wp.vec3(x, y, z)


@wp.func
def generate_ray(cam: CameraParams, x: float, y: float):
    """Ray through image position (``x``, ``y``) in pixels from the top-left corner.

    Returns the origin and the unit direction.
    """
    uv = image_plane(cam, x, y)
    u = uv[0]
    v = uv[1]
    if cam.ortho != 0:
        return cam.eye + cam.right * u + cam.up * v, cam.forward
    d = cam.forward + cam.right * u + cam.up * v
    return cam.eye, wp.normalize(d)


#: Rotations taking the canonical frame (y up) to one whose up is the named world axis (columns are the
#: images of x, y, z; all proper rotations, so the camera frame stays right-handed).
_UP_ROTATIONS = {
    "+y": np.eye(3),
    "-y": np.array([[-1.0, 0, 0], [0, -1, 0], [0, 0, 1]]),
    "+z": np.array([[1.0, 0, 0], [0, 0, -1], [0, 1, 0]]),
    "-z": np.array([[1.0, 0, 0], [0, 0, 1], [0, -1, 0]]),
    "+x": np.array([[0.0, 1, 0], [-1, 0, 0], [0, 0, 1]]),
    "-x": np.array([[0.0, -1, 0], [1, 0, 0], [0, 0, 1]]),
}


def _orientation(azimuth: float, elevation: float, up_axis: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The image's right and up vectors and the view direction (unit, float64, right-handed) of an orbit
    at ``azimuth`` and ``elevation`` degrees about the world axis ``up_axis``."""
    az, el = math.radians(azimuth), math.radians(elevation)
    rot = _UP_ROTATIONS[up_axis]
    back = rot @ np.array([math.sin(az) * math.cos(el), math.sin(el), math.cos(az) * math.cos(el)])
    # The image's right vector stays horizontal; at the poles it follows the azimuth.
    right = rot @ np.array([math.cos(az), 0.0, -math.sin(az)])
    up = np.cross(right, -back)
    return right, up / np.linalg.norm(up), -back


def _axis_frame(azimuth: float, elevation: float, up_axis: str) -> np.ndarray | None:
    """The orbit's right, up and view vectors as signed world axes (rows of a ``(3, 3)`` matrix of 0 and
    ±1), or ``None`` when the view is not along a world axis (an angle not a multiple of 90°)."""
    frame = np.stack(_orientation(azimuth, elevation, up_axis))
    axes = np.round(frame)
    return axes if np.allclose(frame, axes, rtol=0.0, atol=1e-9) else None


class Camera(Model):
    """An orbit camera around ``target``.

    Azimuth 0 and elevation 0 look along −z with +x to the right and +y up in the image; azimuth turns the
    eye about the ``up`` axis, elevation lifts it towards ``up``. Fields left ``None`` are filled in by
    :meth:`framed` (which :meth:`fieldscope.Scene.resolved` calls) to frame the field's bounds.

    Parameters
    ----------
    projection : {"perspective", "ortho"}, optional
        ``None`` = the render mode's default (perspective for ``dvr``, orthographic for the others).
    azimuth, elevation : float, optional
        Orbit angles in degrees; ``None`` = the mode's default view (0, 0; a slice looks along its axis).
    zoom : float
        Magnification relative to the auto-framed view (dimensionless, > 0; 2 = objects twice as large).
    fov : float
        Vertical field of view in degrees, in (0, 180) (perspective).
    up : {"+y", "-y", "+x", "-x", "+z", "-z"}
        World axis that is "up" in the image at elevation 0; the orbit turns about it. With ``+y`` (the
        default) azimuth 0 looks along −z; with ``+z`` (medical and simulation volumes with z up)
        it looks along +y with +x to the right.
    target : tuple of 3 float, optional
        Point looked at, in field length units; ``None`` = centre of the field's bounds.
    distance : float, optional
        Eye distance from the target in field length units (> 0); ``None`` = frame the bounding sphere.
    ortho_height : float, optional
        Height of the orthographic image in field length units (> 0); ``None`` = fit the data's box to the
        image for a view along a world axis, else frame the bounding sphere (:meth:`framed`).
    """

    where = "camera"

    projection: Literal["perspective", "ortho"] | None = None
    azimuth: float | None = None
    elevation: float | None = None
    zoom: float = Field(1.0, gt=0)
    fov: float = Field(30.0, gt=0, lt=180)
    up: Literal["+x", "-x", "+y", "-y", "+z", "-z"] = "+y"
    target: tuple[float, float, float] | None = None
    distance: float | None = Field(None, gt=0)
    ortho_height: float | None = Field(None, gt=0)

    def framed(self, bounds: np.ndarray, aspect: float, box: np.ndarray | None = None) -> Camera:
        """A copy with ``target``, ``distance`` and ``ortho_height`` filled in to frame the data.

        An orthographic view along a world axis (every orbit angle a multiple of 90°) fits the projection of
        ``box`` to the image at ``zoom`` 1: its larger side, relative to the image's, spans the image, and
        the box is centred, so a periodic box fills the pixels as in yt and swiftsimio. Any other view fits
        the bounding sphere of ``bounds`` (plus 8 %), so the data stay in view for every orbit angle. Fields
        already set are kept; unset angles become 0 and an unset projection perspective.

        Parameters
        ----------
        bounds : array_like, shape (2, 3)
            Lower and upper corner of the box whose bounding sphere an oblique or perspective view frames,
            in field length units.
        aspect : float
            Image width / height (dimensionless).
        box : array_like, shape (2, 3), optional
            The box an axis-aligned orthographic view fills the image with, in field length units
            (``None`` = ``bounds``).

        Returns
        -------
        Camera
            The framed camera (``target``, ``distance`` and ``ortho_height`` in field length units).

        Raises
        ------
        fieldscope.errors.InvalidParameterError
            The bounds are empty or not finite.
        """
        bounds = np.asarray(bounds, dtype=np.float64)
        box = bounds if box is None else np.asarray(box, dtype=np.float64)
        # A small margin keeps the framed sphere off the image border.
        radius = 0.54 * float(np.linalg.norm(bounds[1] - bounds[0]))
        if not np.isfinite(radius) or radius <= 0 or not np.all(np.isfinite(box)):
            raise InvalidParameterError("cannot frame a field with empty or non-finite bounds")
        projection = self.projection or "perspective"
        azimuth, elevation = self.azimuth or 0.0, self.elevation or 0.0
        axes = _axis_frame(azimuth, elevation, self.up) if projection == "ortho" else None
        # The box's width and height on the image (a box flat on the image, with no area, falls back).
        width, height = (0.0, 0.0) if axes is None else np.abs(axes[:2]) @ (box[1] - box[0])
        fit = width > 0 and height > 0
        centre = 0.5 * (box[0] + box[1]) if fit else 0.5 * (bounds[0] + bounds[1])
        target = self.target if self.target is not None else tuple(float(c) for c in centre)
        half_v = math.radians(self.fov) / 2
        half_min = min(half_v, math.atan(math.tan(half_v) * aspect))
        distance = self.distance
        if distance is None:
            if projection == "perspective":
                distance = radius / math.sin(half_min) / self.zoom
            else:
                # Outside both boxes' spheres: the rays start in front of all the data.
                distance = 2.0 * max(radius, 0.54 * float(np.linalg.norm(box[1] - box[0])) if fit else 0.0)
        ortho_height = self.ortho_height
        if ortho_height is None:
            if fit:
                ortho_height = max(float(height), float(width) / aspect) / self.zoom
            else:
                ortho_height = 2.0 * radius / min(1.0, aspect) / self.zoom
        return self.model_copy(
            update=dict(
                projection=projection,
                azimuth=azimuth,
                elevation=elevation,
                target=target,
                distance=distance,
                ortho_height=ortho_height,
            )
        )

    def frame(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """The camera's position and orientation in world space.

        Returns
        -------
        eye : numpy.ndarray, shape (3,)
            Eye position in field length units (float64).
        right, up, forward : numpy.ndarray, shape (3,)
            Unit vectors of the image's right and up directions and of the view direction (float64, a
            right-handed frame).

        Raises
        ------
        fieldscope.errors.InvalidParameterError
            The camera is not framed yet (no target, distance or angles): call :meth:`framed` first.
        """
        if self.target is None or self.distance is None or self.azimuth is None or self.elevation is None:
            raise InvalidParameterError("camera has no target/distance: call framed(bounds, aspect) first")
        right, up, forward = _orientation(self.azimuth, self.elevation, self.up)
        eye = np.asarray(self.target, dtype=np.float64) - self.distance * forward
        return eye, right, up, forward

    def params(self, width: int, height: int) -> CameraParams:
        """The device struct for an image of ``width`` × ``height`` pixels.

        Parameters
        ----------
        width, height : int
            Image size in pixels.

        Returns
        -------
        CameraParams
            The Warp struct :func:`generate_ray` reads: eye and frame, and the image plane's half extents
            (orthographic: in field length units; perspective: tangents of the half angles).

        Raises
        ------
        fieldscope.errors.InvalidParameterError
            The camera is not framed, or the eye or view height is beyond single precision (float32 on the
            device).
        """
        eye, right, up, forward = self.frame()
        extent = self.ortho_height if self.projection == "ortho" else math.tan(math.radians(self.fov) / 2)
        if not np.all(np.abs(np.append(eye, extent or 0.0)) < 1e37):  # float32 on the device: inf, then NaN rays
            where = ", ".join(f"{x:.3g}" for x in eye)
            raise InvalidParameterError(
                f"camera: the eye at ({where}) with a view height of {extent:.3g} is beyond single precision; "
                "use a zoom, distance or ortho_height nearer 1"
            )
        p = CameraParams()
        p.eye = wp.vec3(*eye)
        p.right = wp.vec3(*right)
        p.up = wp.vec3(*up)
        p.forward = wp.vec3(*forward)
        aspect = width / height
        if self.projection == "perspective":
            p.half_h = math.tan(math.radians(self.fov) / 2)
            p.ortho = 0
        else:
            if self.ortho_height is None:
                raise InvalidParameterError("orthographic camera has no ortho_height: frame it first")
            p.half_h = self.ortho_height / 2
            p.ortho = 1
        p.half_w = p.half_h * aspect
        p.width = width
        p.height = height
        return p

    def extent(self, width: int, height: int) -> list[float] | None:
        """The orthographic image's footprint: what ``--json`` reports as ``extent``.

        Parameters
        ----------
        width, height : int
            Image size in pixels.

        Returns
        -------
        list of 4 float or None
            ``[x0, x1, y0, y1]`` in field length units along the image's right and up vectors (so one pixel
            covers (x1 − x0) / width × (y1 − y0) / height of area); ``None`` for a perspective camera.
        """
        if self.projection != "ortho":
            return None
        eye, right, up, _ = self.frame()
        half_h = self.ortho_height / 2
        half_w = half_h * width / height
        cx, cy = float(np.dot(eye, right)), float(np.dot(eye, up))
        return [cx - half_w, cx + half_w, cy - half_h, cy + half_h]
