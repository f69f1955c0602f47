"""Camera paths: keyframes interpolated smoothly, and the built-in orbit, flythrough and zoom.

A path turns a scene's camera into one camera per frame of a movie (:meth:`CameraPath.cameras`). Keyframes
hold an eye, a target, an up vector and optionally a field of view, a transfer-function range and a time;
between them positions follow a uniform Catmull–Rom spline (Catmull & Rom 1974: through every keyframe,
with continuous first derivatives), orientations a quaternion slerp (Shoemake 1985), and the view's scalars
(fov, range, time) the same spline as the positions. Frames are spread evenly over the keyframes.
"""

from __future__ import annotations

import math
from typing import Annotated, Literal

import numpy as np
from pydantic import Field, model_validator

from ..errors import InvalidParameterError
from ..models import Model
from .camera import Camera, look_at

Vec3 = tuple[float, float, float]


class Keyframe(Model):
    """One keyframe of a camera path.

    Parameters
    ----------
    eye, target : tuple of 3 float
        Eye position and the point looked at, in field length units.
    up : tuple of 3 float
        The image's up direction (a vector; made perpendicular to the view).
    fov : float, optional
        Field of view in degrees (the camera's meaning: vertical for perspective); ``None`` = the scene's.
    vmin, vmax : float, optional
        Transfer-function range at this keyframe (field units); ``None`` = the movie's fixed range.
    time : float, optional
        The simulation time shown at this keyframe (a time series' snapshots are picked by it).
    """

    where = "path.keyframes"

    eye: Vec3
    target: Vec3
    up: Vec3 = (0.0, 1.0, 0.0)
    fov: float | None = Field(None, gt=0, le=360)
    vmin: float | None = None
    vmax: float | None = None
    time: float | None = None

    @model_validator(mode="after")
    def _a_view(self) -> Keyframe:
        if np.allclose(self.eye, self.target):
            raise ValueError("path.keyframes: the eye and the target must differ")
        if not float(np.linalg.norm(self.up)) > 0:
            raise ValueError("path.keyframes: up must not be the zero vector")
        return self

    @classmethod
    def of(cls, camera: Camera, **scalars) -> Keyframe:
        """The keyframe of a framed ``camera``'s view (its eye, target and image up)."""
        eye, _, up, _ = camera.frame()
        return cls(eye=tuple(eye), target=tuple(camera.target), up=tuple(up), fov=camera.fov, **scalars)


class _Path(Model):
    where = "path"

    frames: int = Field(120, ge=1, le=1_000_000, description="frames of the movie")
    fps: float = Field(30.0, gt=0, le=240, description="frames per second")


class KeyframePath(_Path):
    """A path through ``keyframes`` (a session may keep fewer than two while they are being added; drawing
    the path needs two)."""

    kind: Literal["keyframes"] = "keyframes"
    keyframes: list[Keyframe] = Field(default_factory=list, max_length=10_000)


class OrbitPath(_Path):
    """``turns`` full turns about the target at the camera's distance and ``elevation`` (degrees; ``None`` =
    the camera's), starting from its azimuth."""

    kind: Literal["orbit"] = "orbit"
    turns: float = 1.0
    elevation: float | None = Field(None, ge=-90, le=90)


class FlythroughPath(_Path):
    """The eye flies through ``points`` (field length units, at least two), looking ahead along its path."""

    kind: Literal["flythrough"] = "flythrough"
    points: list[Vec3] = Field(default_factory=list)

    @model_validator(mode="after")
    def _enough(self) -> FlythroughPath:
        if len(self.points) < 2:
            raise ValueError(f"path.points: a flythrough needs at least 2 points (got {len(self.points)})")
        return self


class ZoomPath(_Path):
    """The camera's view zoomed from ``start`` to ``end`` (magnifications), geometrically."""

    kind: Literal["zoom"] = "zoom"
    start: float = Field(1.0, gt=0)
    end: float = Field(4.0, gt=0)


CameraPath = Annotated[KeyframePath | OrbitPath | FlythroughPath | ZoomPath, Field(discriminator="kind")]


# ------------------------------------------------------------------------------------------- interpolation
def catmull_rom(points: np.ndarray, u: np.ndarray) -> np.ndarray:
    """Uniform Catmull–Rom spline through ``points`` (K × d) at parameters ``u`` ∈ [0, K − 1]: keyframe k at
    u = k, C¹ between, the ends' tangents from reflected neighbours (p₋₁ = 2p₀ − p₁)."""
    p = np.asarray(points, dtype=np.float64)
    if len(p) == 1:
        return np.repeat(p, len(u), axis=0)
    padded = np.concatenate([2 * p[:1] - p[1:2], p, 2 * p[-1:] - p[-2:-1]])
    u = np.clip(np.asarray(u, dtype=np.float64), 0.0, len(p) - 1)
    k = np.minimum(np.floor(u).astype(int), len(p) - 2)
    t = (u - k)[:, None]
    p0, p1, p2, p3 = (padded[k + i] for i in range(4))
    return 0.5 * (2 * p1 + (p2 - p0) * t + (2 * p0 - 5 * p1 + 4 * p2 - p3) * t**2 + (3 * p1 - p0 - 3 * p2 + p3) * t**3)


def quaternion(right: np.ndarray, up: np.ndarray, forward: np.ndarray) -> np.ndarray:
    """Unit quaternion (w, x, y, z) of the rotation taking the canonical view (right +x, up +y, forward −z)
    to the given orthonormal frame."""
    m = np.stack([right, up, -forward], axis=1)  # columns: images of x, y, z
    w = math.sqrt(max(0.0, 1.0 + m[0, 0] + m[1, 1] + m[2, 2])) / 2
    x = math.copysign(math.sqrt(max(0.0, 1.0 + m[0, 0] - m[1, 1] - m[2, 2])) / 2, m[2, 1] - m[1, 2])
    y = math.copysign(math.sqrt(max(0.0, 1.0 - m[0, 0] + m[1, 1] - m[2, 2])) / 2, m[0, 2] - m[2, 0])
    z = math.copysign(math.sqrt(max(0.0, 1.0 - m[0, 0] - m[1, 1] + m[2, 2])) / 2, m[1, 0] - m[0, 1])
    q = np.array([w, x, y, z])
    return q / np.linalg.norm(q)


def rotate(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """``v`` rotated by unit quaternion ``q``."""
    w, r = q[0], q[1:]
    return v + 2 * np.cross(r, np.cross(r, v) + w * v)


def slerp(q0: np.ndarray, q1: np.ndarray, t: float) -> np.ndarray:
    """Spherical linear interpolation between unit quaternions, the short way round (Shoemake 1985)."""
    dot = float(q0 @ q1)
    if dot < 0:
        q1, dot = -q1, -dot
    if dot > 0.9995:
        q = q0 + t * (q1 - q0)
        return q / np.linalg.norm(q)
    theta = math.acos(dot)
    return (math.sin((1 - t) * theta) * q0 + math.sin(t * theta) * q1) / math.sin(theta)


def interpolate(keyframes: list[Keyframe], frames: int) -> list[dict]:
    """Each frame's view along ``keyframes``: eye, target, up and the scalars the keyframes set (fov, vmin,
    vmax, time), spread evenly over the keyframes (frame 0 at the first, the last frame at the last)."""
    n = len(keyframes)
    u = np.linspace(0.0, n - 1, frames) if frames > 1 else np.zeros(1)
    eyes = catmull_rom(np.array([k.eye for k in keyframes]), u)
    targets = catmull_rom(np.array([k.target for k in keyframes]), u)
    quats = [quaternion(*look_at(np.subtract(k.target, k.eye), tuple(k.up))) for k in keyframes]
    views = []
    for i, ui in enumerate(u):
        k = min(int(ui), n - 2)
        q = slerp(quats[k], quats[k + 1], float(ui - k))
        forward, up = rotate(q, np.array([0.0, 0.0, -1.0])), rotate(q, np.array([0.0, 1.0, 0.0]))
        distance = float(np.linalg.norm(targets[i] - eyes[i]))
        view = dict(eye=tuple(eyes[i]), target=tuple(eyes[i] + distance * forward), up=tuple(up))
        for name in ("fov", "vmin", "vmax", "time"):
            values = [getattr(key, name) for key in keyframes]
            if all(v is not None for v in values):
                view[name] = float(catmull_rom(np.array(values, dtype=np.float64)[:, None], [ui])[0, 0])
        views.append(view)
    return views


def cameras(path, camera: Camera, bounds: np.ndarray, aspect: float) -> list[tuple[Camera, dict]]:
    """One framed camera per frame of ``path`` (a :data:`CameraPath`) from the scene's ``camera`` (its
    projection, stereo and defaults), and each frame's scalars (``vmin``, ``vmax``, ``time``) where the
    keyframes set them.

    Raises
    ------
    fieldscope.errors.InvalidParameterError
        A keyframe path has fewer than two keyframes, or a zoom meets a camera placed at an eye.
    """
    base = camera.framed(bounds, aspect)
    if path.kind == "keyframes" and len(path.keyframes) < 2:
        raise InvalidParameterError(f"path: a movie needs at least 2 keyframes (the path has {len(path.keyframes)})")
    if path.kind == "orbit":
        elevation = base.elevation if path.elevation is None else path.elevation
        steps = np.arange(path.frames) / path.frames * 360.0 * path.turns
        return [(base.model_copy(update=dict(azimuth=base.azimuth + float(a), elevation=elevation, eye=None)), {})
                for a in steps]  # fmt: skip
    if path.kind == "zoom":
        if camera.eye is not None:
            raise InvalidParameterError("path: a zoom scales the orbit camera's framing; give no --eye")
        ratio = path.end / path.start
        zooms = path.start * ratio ** (np.arange(path.frames) / max(path.frames - 1, 1))
        return [(camera.model_copy(update=dict(zoom=float(z))).framed(bounds, aspect), {}) for z in zooms]
    if path.kind == "flythrough":
        points = np.asarray(path.points, dtype=np.float64)
        u = np.linspace(0.0, len(points) - 1, path.frames) if path.frames > 1 else np.zeros(1)
        eyes = catmull_rom(points, u)
        ahead = catmull_rom(points, np.minimum(u + 0.05, len(points) - 1))
        # The last frames look along the final tangent.
        tangent = np.where(
            np.linalg.norm(ahead - eyes, axis=1, keepdims=True) > 0, ahead - eyes, points[-1] - points[-2]
        )
        views = [
            dict(eye=tuple(e), target=tuple(e + t / np.linalg.norm(t))) for e, t in zip(eyes, tangent, strict=True)
        ]
        up = base.up
    else:
        views = interpolate(path.keyframes, path.frames)
        up = None
    out = []
    for view in views:
        scalars = {k: view.pop(k) for k in ("vmin", "vmax", "time") if k in view}
        update = dict(eye=view["eye"], target=view["target"], up=view.get("up", up), distance=None)
        if "fov" in view:
            update["fov"] = view["fov"]
        out.append((base.model_copy(update=update).framed(bounds, aspect), scalars))
    return out
