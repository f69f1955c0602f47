"""Phase-space sheet images (Kaehler 2018; Abel, Hahn & Kaehler 2012): tetrahedra scattered onto the image.

``projection`` is the exact column density of the sheet, PSI-style: every tetrahedron visits the pixels its
projection covers and adds ρ × the length of the pixel's ray inside it — the ray clipped by the
tetrahedron's four face planes (and, in a periodic box, by the box, drawing the images of tetrahedra that
cross its faces) — so each pixel holds Σ ρ_t · chord_t exactly, however many streams overlap.
On the CPU each thread adds into its own copy of the image (``device.scatter``).
"""

# No "from __future__ import annotations": Warp evaluates kernel annotations, closures included.

import warp as wp

from ...device import KERNEL_OPTIONS, kernel_factory
from ...fields.tetra import SheetData, sheet_cubes, tet_density, tet_vertices
from ..camera import CameraParams, generate_ray
from .common import ray_box

#: Offset of the sampled ray from the pixel centre, in pixels (an irrational-looking fraction).
RAY_NUDGE = 0.000731


@wp.func
def face_clip(o: wp.vec3, d: wp.vec3, a: wp.vec3, b: wp.vec3, c: wp.vec3, e: wp.vec3, t_in: float, t_out: float):
    """Clip the ray interval [t_in, t_out] by the half-space of face (a, b, c) that holds vertex ``e``."""
    n = wp.cross(b - a, c - a)
    if wp.dot(n, e - a) > 0.0:
        n = -n  # outward
    den = wp.dot(n, d)
    num = wp.dot(n, a - o)
    if den < 0.0:
        t_in = wp.max(t_in, num / den)
    elif den > 0.0:
        t_out = wp.min(t_out, num / den)
    elif num < 0.0:
        t_out = -1.0e30  # parallel and outside
    return t_in, t_out


@wp.func
def tet_interval(o: wp.vec3, d: wp.vec3, a: wp.vec3, b: wp.vec3, c: wp.vec3, e: wp.vec3):
    """Parametric entry and exit of ray o + t d (t ≥ 0) through the tetrahedron (a, b, c, e); empty if in ≥ out."""
    t_in = float(0.0)
    t_out = float(1.0e30)
    t_in, t_out = face_clip(o, d, a, b, c, e, t_in, t_out)
    t_in, t_out = face_clip(o, d, a, b, e, c, t_in, t_out)
    t_in, t_out = face_clip(o, d, a, c, e, b, t_in, t_out)
    t_in, t_out = face_clip(o, d, b, c, e, a, t_in, t_out)
    return t_in, t_out


@wp.func
def image_shift(lo: float, hi: float, box: float) -> float:
    """The periodic shift that brings the part of a tetrahedron beyond a box face back inside (0 if none)."""
    shift = float(0.0)
    if hi > box:
        shift = -box
    elif lo < 0.0:
        shift = box
    return shift


@wp.func
def to_pixel(cam: CameraParams, p: wp.vec3) -> wp.vec3:
    """Image position (x, y in pixels from the top-left) and depth along the view of point ``p``."""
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


@kernel_factory(variants=lambda: [()])
def sheet_projection_kernel() -> wp.Kernel:
    """Kernel ``(offset, cam, sheet, out)`` adding every tetrahedron's ρ × chord into its pixels."""

    @wp.kernel(module="unique", module_options=KERNEL_OPTIONS)
    def sheet_projection(offset: int, cam: CameraParams, s: SheetData, out: wp.array(dtype=wp.float32)):
        tet = wp.tid() + offset
        if tet >= 6 * sheet_cubes(s):
            return
        a0, b0, c0, d0 = tet_vertices(s, tet)
        rho = tet_density(s, a0, b0, c0, d0)
        lo = wp.min(wp.min(a0, b0), wp.min(c0, d0))
        hi = wp.max(wp.max(a0, b0), wp.max(c0, d0))
        shift = wp.vec3(0.0)
        if s.periodic != 0:
            shift = wp.vec3(
                image_shift(lo[0], hi[0], s.box), image_shift(lo[1], hi[1], s.box), image_shift(lo[2], hi[2], s.box)
            )
        # In a periodic box a tetrahedron that crosses faces is drawn with its images (at most 8), each clipped
        # to the box, so every pixel holds the column through the box exactly.
        for image in range(8):
            offset_v = wp.vec3(
                shift[0] * float(image & 1), shift[1] * float((image >> 1) & 1), shift[2] * float((image >> 2) & 1)
            )
            wanted = (image & 1 == 0 or shift[0] != 0.0) and ((image >> 1) & 1 == 0 or shift[1] != 0.0)
            wanted = wanted and ((image >> 2) & 1 == 0 or shift[2] != 0.0)
            if wanted:
                a = a0 + offset_v
                b = b0 + offset_v
                c = c0 + offset_v
                d = d0 + offset_v
                pa = to_pixel(cam, a)
                pb = to_pixel(cam, b)
                pc = to_pixel(cam, c)
                pd = to_pixel(cam, d)
                behind = cam.ortho == 0 and wp.min(wp.min(pa[2], pb[2]), wp.min(pc[2], pd[2])) <= 0.0
                if not behind:  # a tetrahedron reaching behind the eye is not drawn
                    x0 = wp.max(0, int(wp.floor(wp.min(wp.min(pa[0], pb[0]), wp.min(pc[0], pd[0])) - 0.5)))
                    x1 = wp.min(cam.width - 1, int(wp.ceil(wp.max(wp.max(pa[0], pb[0]), wp.max(pc[0], pd[0])) - 0.5)))
                    y0 = wp.max(0, int(wp.floor(wp.min(wp.min(pa[1], pb[1]), wp.min(pc[1], pd[1])) - 0.5)))
                    y1 = wp.min(cam.height - 1, int(wp.ceil(wp.max(wp.max(pa[1], pb[1]), wp.max(pc[1], pd[1])) - 0.5)))
                    for py in range(y0, y1 + 1):
                        for px in range(x0, x1 + 1):
                            # A hair off the pixel centre: an undeformed lattice seen along an axis would put
                            # pixel-centre rays exactly on shared diagonal faces (counted twice or not at all).
                            o, dd = generate_ray(cam, float(px) + 0.5 + RAY_NUDGE, float(py) + 0.5 + 0.5 * RAY_NUDGE)
                            t_in, t_out = tet_interval(o, dd, a, b, c, d)
                            if s.periodic != 0:
                                b_in, b_out = ray_box(o, dd, s.lo, s.hi)
                                t_in = wp.max(t_in, b_in)
                                t_out = wp.min(t_out, b_out)
                            if t_out > t_in:
                                wp.atomic_add(out, py * cam.width + px, rho * (t_out - t_in))

    return sheet_projection
