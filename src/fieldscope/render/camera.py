"""Cameras: perspective, orthographic, fisheye and equirectangular (360°), mono or stereo, orbiting a
target or placed at an eye, framing a field's bounds.

Conventions (DESIGN.md): azimuth 0 and elevation 0 look along −z with +x to the right and +y up in the
image; row 0 of an image is its top. Azimuth turns the eye about +y towards +x, elevation lifts it
towards +y. :class:`Camera` is the JSON-serialisable description; :meth:`Camera.params` turns it into the
device struct read by :func:`generate_ray` (pixel → ray) and :func:`to_pixel` (point → pixel), the one place
each projection is written for every renderer.

Projections of a pixel position (x, y) (pixels from the top-left corner; W × H pixels):

``perspective``, ``ortho``
    rays through the image plane (:func:`image_plane`); a stereo eye's plane is shifted (an off-axis
    frustum), so the two eyes' images agree at the target's depth.
``fisheye``
    equidistant (the dome master's "angular fisheye"): the polar angle from the view direction is
    proportional to the distance from the image centre, θ = (fov / 2) r / R with R = min(W, H) / 2; pixels
    with r > R see nothing. fov up to 360° (180°: a dome).
``equirect``
    longitude λ = π (2x / W − 1) about the up vector (0 ahead, +90° right) and latitude φ = π/2 (1 − 2y / H);
    2:1 images show the whole sphere. An omni-directional stereo eye (ODS: Peleg, Ben-Ezra & Pritch 2001)
    starts each ray on a circle of radius ±IPD/2 about the eye, tangent to the ray's horizontal direction.

A pixel of a non-linear camera covers a solid angle, not an area of the image plane: pixel-averaged images
(projections) average over the rays within it, uniform in the pixel's image coordinates (for equirect,
uniform in solid angle to the pixel's own cos φ variation). Ray renderers jitter each frame's rays within
their pixels; rasterisers, which sample pixel centres, draw each frame with the image shifted by
:func:`subpixel` (``CameraParams.offset``).
"""

from __future__ import annotations

import math
from typing import Literal

import numpy as np
import warp as wp
from pydantic import Field, model_validator

from ..errors import InvalidParameterError
from ..models import Model

#: The projections, by their device code (:attr:`CameraParams.kind`).
PROJECTIONS = ("perspective", "ortho", "fisheye", "equirect")
#: Device codes of the projections that do not keep straight lines straight.
FISHEYE = wp.constant(2)
EQUIRECT = wp.constant(3)
#: Stereo layouts: the left eye's image in the left (side-by-side) or top (top-bottom) half.
STEREO_LAYOUTS = ("side-by-side", "top-bottom")


@wp.struct
class CameraParams:
    """Device-side camera: an orthonormal frame and what maps pixels to rays."""

    eye: wp.vec3
    right: wp.vec3
    up: wp.vec3
    forward: wp.vec3
    # perspective: tan(half horizontal / vertical fov); ortho: half image width / height in world units;
    # fisheye: half_h = half the fov in radians (at the inscribed circle's radius)
    half_w: float
    half_h: float
    ortho: int  # 1: orthographic (kind 1)
    kind: int  # index in PROJECTIONS
    shift: float  # a perspective stereo eye's image-plane offset along right (per unit depth)
    ods: float  # an equirect stereo eye's signed offset from the eye (field units): the ODS circle's radius
    offset: wp.vec2  # pixels added to every image position: a rasteriser's sub-pixel samples (:func:`subpixel`)
    width: int
    height: int


@wp.func
def image_plane(cam: CameraParams, x: float, y: float) -> wp.vec2:
    """Image-plane coordinates (u, v) of image position (``x``, ``y``) in pixels from the top-left corner:
    the offsets along right and up (orthographic: field units; perspective: per unit of depth)."""
    u = (2.0 * (x + cam.offset[0]) / float(cam.width) - 1.0) * cam.half_w + cam.shift
    return wp.vec2(u, (1.0 - 2.0 * (y + cam.offset[1]) / float(cam.height)) * cam.half_h)


@wp.func
def to_pixel(cam: CameraParams, p: wp.vec3) -> wp.vec3:
    """Image position (x, y in pixels from the top-left) and depth of point ``p``: the inverse of
    :func:`generate_ray` (depth along the view for perspective and ortho, the distance from the eye for
    fisheye and equirect; an ODS eye's rays leave its circle, which this ignores)."""
    q = p - cam.eye
    z = wp.dot(q, cam.forward)
    u = wp.dot(q, cam.right)
    v = wp.dot(q, cam.up)
    if cam.kind == FISHEYE:
        lateral = wp.sqrt(u * u + v * v)
        r = wp.atan2(lateral, z) / cam.half_h  # in inscribed-circle radii
        scale = 0.5 * float(wp.min(cam.width, cam.height)) * r / wp.max(lateral, 1.0e-30)
        x = 0.5 * float(cam.width) + u * scale
        return wp.vec3(x - cam.offset[0], 0.5 * float(cam.height) - v * scale - cam.offset[1], wp.length(q))
    if cam.kind == EQUIRECT:
        lon = wp.atan2(u, z)
        lat = wp.atan2(v, wp.sqrt(u * u + z * z))
        x = (lon / wp.pi + 1.0) * 0.5 * float(cam.width)
        return wp.vec3(x - cam.offset[0], (0.5 - lat / wp.pi) * float(cam.height) - cam.offset[1], wp.length(q))
    if cam.ortho == 0:
        u = u / wp.max(z, 1.0e-30)
        v = v / wp.max(z, 1.0e-30)
    x = ((u - cam.shift) / cam.half_w + 1.0) * 0.5 * float(cam.width)
    y = (1.0 - v / cam.half_h) * 0.5 * float(cam.height)
    return wp.vec3(x - cam.offset[0], y - cam.offset[1], z)


@wp.func
def sphere_ray(cam: CameraParams, x: float, y: float):
    """Fisheye and equirect rays (module docstring): origin and unit direction; a fisheye pixel outside its
    circle gets the direction 0 (no ray)."""
    xs = x + cam.offset[0]
    ys = y + cam.offset[1]
    if cam.kind == FISHEYE:
        radius = 0.5 * float(wp.min(cam.width, cam.height))
        px = (xs - 0.5 * float(cam.width)) / radius
        py = (0.5 * float(cam.height) - ys) / radius
        r = wp.sqrt(px * px + py * py)
        if r > 1.0:
            return cam.eye, wp.vec3(0.0)
        theta = r * cam.half_h
        lateral = float(0.0)
        if r > 0.0:
            lateral = wp.sin(theta) / r
        return cam.eye, wp.normalize(cam.forward * wp.cos(theta) + (cam.right * px + cam.up * py) * lateral)
    lon = (2.0 * xs / float(cam.width) - 1.0) * wp.pi
    lat = (0.5 - ys / float(cam.height)) * wp.pi
    ahead = cam.right * wp.sin(lon) + cam.forward * wp.cos(lon)
    # ODS: the eye's offset is tangent to its circle, to the right of the ray's horizontal direction.
    o = cam.eye + (cam.right * wp.cos(lon) - cam.forward * wp.sin(lon)) * cam.ods
    return o, wp.normalize(ahead * wp.cos(lat) + cam.up * wp.sin(lat))


@wp.func
def generate_ray(cam: CameraParams, x: float, y: float):
    """Ray through image position (``x``, ``y``) in pixels from the top-left corner.

    Returns the origin and the unit direction (0 where the pixel sees nothing: outside a fisheye's circle).
    """
    if cam.kind >= FISHEYE:
        return sphere_ray(cam, x, y)
    uv = image_plane(cam, x, y)
    u = uv[0]
    v = uv[1]
    if cam.ortho != 0:
        return cam.eye + cam.right * u + cam.up * v, cam.forward
    d = cam.forward + cam.right * u + cam.up * v
    return cam.eye, wp.normalize(d)


#: The plastic number, whose powers give the R2 low-discrepancy sequence in two dimensions (Roberts 2018).
_PLASTIC = 1.324717957244746


def subpixel(frame: int) -> tuple[float, float]:
    """Sub-pixel offset of a rasterised frame, in pixels in [−½, ½)²: frame 0 samples the pixel centres and
    later frames fill the pixel by the R2 sequence (Roberts 2018, "The unreasonable effectiveness of
    quasirandom sequences"), so the mean of N frames is the pixel's average over its area (image coordinates)
    with an error falling nearly as 1/N."""
    a = (1.0 / _PLASTIC, 1.0 / _PLASTIC**2)
    return tuple(float((0.5 + c * frame) % 1.0 - 0.5) for c in a)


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


def _up_rotation(up) -> np.ndarray:
    """The rotation taking the canonical frame's +y to ``up``: a named world axis (:data:`_UP_ROTATIONS`) or a
    vector (the shortest rotation)."""
    if isinstance(up, str):
        return _UP_ROTATIONS[up]
    a = np.array([0.0, 1.0, 0.0])
    b = np.asarray(up, dtype=np.float64) / np.linalg.norm(up)
    c, axis = float(a @ b), np.cross(a, b)
    if c < -1.0 + 1e-12:  # straight down: half a turn about x
        return _UP_ROTATIONS["-y"]
    k = np.array([[0.0, -axis[2], axis[1]], [axis[2], 0.0, -axis[0]], [-axis[1], axis[0], 0.0]])
    return np.eye(3) + k + k @ k / (1.0 + c)


def _orientation(azimuth: float, elevation: float, up_axis) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The image's right and up vectors and the view direction (unit, float64, right-handed) of an orbit
    at ``azimuth`` and ``elevation`` degrees about the world axis (or vector) ``up_axis``."""
    az, el = math.radians(azimuth), math.radians(elevation)
    rot = _up_rotation(up_axis)
    back = rot @ np.array([math.sin(az) * math.cos(el), math.sin(el), math.cos(az) * math.cos(el)])
    # The image's right vector stays horizontal; at the poles it follows the azimuth.
    right = rot @ np.array([math.cos(az), 0.0, -math.sin(az)])
    up = np.cross(right, -back)
    return right, up / np.linalg.norm(up), -back


def look_at(forward, up_hint) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Right, up and forward (unit, right-handed) of a view along ``forward`` whose image up is as near
    ``up_hint`` (a named world axis or a vector) as the view allows; looking along the hint itself, the
    image's up is the orbit's at that pole (azimuth 0)."""
    forward = np.asarray(forward, dtype=np.float64)
    forward = forward / np.linalg.norm(forward)
    hint = _up_rotation(up_hint) @ np.array([0.0, 1.0, 0.0])
    right = np.cross(forward, hint)
    if np.linalg.norm(right) < 1e-9:
        return _orientation(0.0, -90.0 if forward @ hint > 0 else 90.0, up_hint)
    right /= np.linalg.norm(right)
    return right, np.cross(right, forward), forward


def _axis_frame(azimuth: float, elevation: float, up_axis) -> np.ndarray | None:
    """The orbit's right, up and view vectors as signed world axes (rows of a ``(3, 3)`` matrix of 0 and
    ±1), or ``None`` when the view is not along a world axis (an angle not a multiple of 90°)."""
    frame = np.stack(_orientation(azimuth, elevation, up_axis))
    axes = np.round(frame)
    return axes if np.allclose(frame, axes, rtol=0.0, atol=1e-9) else None


class Camera(Model):
    """A camera orbiting ``target``, or placed at ``eye``.

    Azimuth 0 and elevation 0 look along −z with +x to the right and +y up in the image; azimuth turns the
    eye about the ``up`` axis, elevation lifts it towards ``up``. Fields left ``None`` are filled in by
    :meth:`framed` (which :meth:`fieldscope.Scene.resolved` calls) to frame the field's bounds.

    Parameters
    ----------
    projection : {"perspective", "ortho", "fisheye", "equirect"}, optional
        ``None`` = the render mode's default (perspective for ``dvr``, orthographic for the others). The
        fisheye is equidistant (a dome master at fov 180°); equirect is a 2:1 360° panorama (module
        docstring).
    azimuth, elevation : float, optional
        Orbit angles in degrees; ``None`` = the mode's default view (0, 0; a slice looks along its axis).
        With an ``eye`` away from the target they are not used: the eye looks at the target.
    zoom : float
        Magnification relative to the auto-framed view (dimensionless, > 0; 2 = objects twice as large;
        perspective and ortho).
    fov : float, optional
        Field of view in degrees: vertical, in (0, 180), for perspective (default 30); across the fisheye's
        circle, up to 360 (default 180). ``None`` = the default.
    up : {"+y", "-y", "+x", "-x", "+z", "-z"} or tuple of 3 float
        World axis (or vector) that is "up" in the image at elevation 0; the orbit turns about it. With
        ``+y`` (the default) azimuth 0 looks along −z; with ``+z`` (medical and simulation volumes with z
        up) it looks along +y with +x to the right.
    target : tuple of 3 float, optional
        Point looked at, in field length units; ``None`` = centre of the field's bounds.
    eye : tuple of 3 float, optional
        Eye position in field length units, inside the data or out; ``None`` = on the orbit, ``distance``
        from the target.
    distance : float, optional
        Eye distance from the target in field length units (≥ 0); ``None`` = frame the bounding sphere
        (perspective and ortho), 0 (fisheye and equirect: the eye at the target, inside the data).
    ortho_height : float, optional
        Height of the orthographic image in field length units (> 0); ``None`` = fit the data's box to the
        image for a view along a world axis, else frame the bounding sphere (:meth:`framed`).
    stereo : {"side-by-side", "top-bottom"}, optional
        Draw a stereo pair into one image, the left eye's left or on top: two parallel perspective views
        whose images agree at the target's depth (off-axis frusta), or for equirect omni-directional stereo.
    eye_separation : float, optional
        The stereo eyes' distance in field length units (> 0); ``None`` = 1/30 of the distance to the target
        (of the data's bounding radius with the eye at the target).
    stereo_eye : {"left", "right"}, optional
        Draw only this eye of the stereo pair (each half of a ``stereo`` image is one).
    """

    where = "camera"

    projection: Literal["perspective", "ortho", "fisheye", "equirect"] | None = None
    azimuth: float | None = None
    elevation: float | None = None
    zoom: float = Field(1.0, gt=0)
    fov: float | None = Field(None, gt=0, le=360)
    up: Literal["+x", "-x", "+y", "-y", "+z", "-z"] | tuple[float, float, float] = "+y"
    target: tuple[float, float, float] | None = None
    eye: tuple[float, float, float] | None = None
    distance: float | None = Field(None, ge=0)
    ortho_height: float | None = Field(None, gt=0)
    stereo: Literal["side-by-side", "top-bottom"] | None = None
    eye_separation: float | None = Field(None, gt=0)
    stereo_eye: Literal["left", "right"] | None = None

    @model_validator(mode="after")
    def _consistent(self) -> Camera:
        if not isinstance(self.up, str) and not float(np.linalg.norm(self.up)) > 0:
            raise ValueError("camera.up: a vector must not be zero")
        if self.fov is not None and self.fov >= 180 and self.projection in (None, "perspective"):
            raise ValueError(f"camera.fov: {self.fov:g}° is too wide for a perspective view (< 180°; fisheye: ≤ 360°)")
        if (self.stereo or self.stereo_eye) and self.projection in ("ortho", "fisheye"):
            raise ValueError(
                f"camera.stereo: a {self.projection} view has no stereo pair (stereo is perspective, or equirect "
                "for omni-directional stereo)"
            )
        return self

    @property
    def is_stereo(self) -> bool:
        """Whether the image holds both eyes of a stereo pair (:meth:`eyes`)."""
        return self.stereo is not None and self.stereo_eye is None

    def eyes(self, width: int, height: int) -> tuple[Camera, Camera, int, int]:
        """The left and right eyes of a stereo image of ``width`` × ``height`` pixels, and the size of each
        eye's half (side-by-side: the left and right halves; top-bottom: the top and bottom).

        Raises
        ------
        fieldscope.errors.InvalidParameterError
            The image does not split into two equal halves.
        """
        side = self.stereo == "side-by-side"
        if (width if side else height) % 2:
            raise InvalidParameterError(
                f"a {self.stereo} stereo image needs an even {'width' if side else 'height'} (got {width}x{height})"
            )
        w, h = (width // 2, height) if side else (width, height // 2)
        return self.model_copy(update=dict(stereo_eye="left")), self.model_copy(update=dict(stereo_eye="right")), w, h

    def framed(self, bounds: np.ndarray, aspect: float, box: np.ndarray | None = None) -> Camera:
        """A copy with ``target``, ``distance``, ``fov``, ``ortho_height`` and ``eye_separation`` filled in
        to frame the data.

        An orthographic view along a world axis (every orbit angle a multiple of 90°) fits the projection of
        ``box`` to the image at ``zoom`` 1: its larger side, relative to the image's, spans the image, and
        the box is centred, so a periodic box fills the pixels as in yt and swiftsimio. Any other view fits
        the bounding sphere of ``bounds`` (plus 8 %), so the data stay in view for every orbit angle; fisheye
        and equirect views put the eye at the target. Fields already set are kept; unset angles become 0 and
        an unset projection perspective.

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
            The framed camera (``target``, ``distance``, ``ortho_height`` and ``eye_separation`` in field
            length units, ``fov`` in degrees).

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
        axes = _axis_frame(azimuth, elevation, self.up) if projection == "ortho" and self.eye is None else None
        # The box's width and height on the image (a box flat on the image, with no area, falls back).
        width, height = (0.0, 0.0) if axes is None else np.abs(axes[:2]) @ (box[1] - box[0])
        fit = width > 0 and height > 0
        centre = 0.5 * (box[0] + box[1]) if fit else 0.5 * (bounds[0] + bounds[1])
        target = self.target if self.target is not None else tuple(float(c) for c in centre)
        fov = self.fov if self.fov is not None else (180.0 if projection == "fisheye" else 30.0)
        half_v = math.radians(min(fov, 179.0)) / 2
        half_min = min(half_v, math.atan(math.tan(half_v) * aspect))
        distance = self.distance
        if self.eye is not None:
            distance = float(np.linalg.norm(np.subtract(target, self.eye)))
        elif distance is None:
            if projection in ("fisheye", "equirect"):
                distance = 0.0
            elif projection == "perspective":
                distance = radius / math.sin(half_min) / self.zoom
            else:
                # Outside both boxes' spheres: the rays start in front of all the data.
                distance = 2.0 * max(radius, 0.54 * float(np.linalg.norm(box[1] - box[0])) if fit else 0.0)
        ortho_height = self.ortho_height
        if ortho_height is None and projection == "ortho":
            if fit:
                ortho_height = max(float(height), float(width) / aspect) / self.zoom
            else:
                ortho_height = 2.0 * radius / min(1.0, aspect) / self.zoom
        separation = self.eye_separation
        if separation is None and (self.stereo or self.stereo_eye):
            separation = (distance or radius) / 30.0
        return self.model_copy(
            update=dict(
                projection=projection,
                azimuth=azimuth,
                elevation=elevation,
                fov=fov,
                target=target,
                distance=distance,
                ortho_height=ortho_height,
                eye_separation=separation,
            )
        )

    def frame(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """The camera's position and orientation in world space (a stereo eye's own position).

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
        target = np.asarray(self.target, dtype=np.float64)
        if self.eye is not None and np.linalg.norm(target - self.eye) > 0:
            eye = np.asarray(self.eye, dtype=np.float64)
            right, up, forward = look_at(target - eye, self.up)
        else:
            right, up, forward = _orientation(self.azimuth, self.elevation, self.up)
            eye = np.asarray(self.eye, dtype=np.float64) if self.eye is not None else target - self.distance * forward
        if self.stereo_eye is not None and self.projection == "perspective":
            eye = eye + self._eye_sign() * 0.5 * self._separation() * right
        return eye, right, up, forward

    def _eye_sign(self) -> float:
        return {"left": -1.0, "right": 1.0}.get(self.stereo_eye, 0.0)

    def _separation(self) -> float:
        if self.eye_separation is None:
            raise InvalidParameterError("stereo camera has no eye_separation: frame it first")
        return self.eye_separation

    def params(self, width: int, height: int) -> CameraParams:
        """The device struct for an image of ``width`` × ``height`` pixels (one eye's, for a stereo eye).

        Parameters
        ----------
        width, height : int
            Image size in pixels.

        Returns
        -------
        CameraParams
            The Warp struct :func:`generate_ray` reads: eye and frame, the projection, and its extents
            (orthographic: in field length units; perspective: tangents of the half angles; fisheye: the half
            angle in radians).

        Raises
        ------
        fieldscope.errors.InvalidParameterError
            The camera is not framed, is a stereo pair (draw its :meth:`eyes`), or the eye or view height is
            beyond single precision (float32 on the device).
        """
        if self.is_stereo:
            raise InvalidParameterError("a stereo camera draws each eye on its own: use Camera.eyes()")
        eye, right, up, forward = self.frame()
        fov = self.fov if self.fov is not None else 30.0
        extent = self.ortho_height if self.projection == "ortho" else math.tan(math.radians(min(fov, 179.0)) / 2)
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
        p.kind = PROJECTIONS.index(self.projection or "perspective")
        p.ortho = int(self.projection == "ortho")
        p.shift = 0.0
        p.ods = 0.0
        p.offset = wp.vec2(0.0, 0.0)
        aspect = width / height
        if self.projection == "ortho":
            if self.ortho_height is None:
                raise InvalidParameterError("orthographic camera has no ortho_height: frame it first")
            p.half_h = self.ortho_height / 2
        elif self.projection == "fisheye":
            p.half_h = math.radians(fov) / 2
        elif self.projection == "equirect":
            p.half_h = math.pi / 2
            if self.stereo_eye is not None:
                p.ods = self._eye_sign() * 0.5 * self._separation()
        else:
            p.half_h = math.tan(math.radians(fov) / 2)
            if self.stereo_eye is not None and self.distance and self.distance > 0:
                # Parallel eyes, each frustum shifted so the target's depth has no parallax.
                p.shift = -self._eye_sign() * 0.5 * self._separation() / self.distance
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
