"""How far a volume is from a reference volume, in numbers and in pictures: what ``fieldscope compress``
measures of a compression and ``fieldscope compare`` of two volumes."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..metrics import psnr, ssim, volume_psnr

#: Side (pixels) of the DVR images :func:`volume_quality` compares.
IMAGE_SIZE = 256


def volume_quality(reference, values, device: str = "auto", image_size: int = IMAGE_SIZE, drawn_field=None) -> dict:
    """How far ``values`` (a volume of the same dimensions) is from the grid ``reference``: the volume PSNR
    (dB, on the reference's range), the largest and the RMS error (in its units), and the PSNR and SSIM of
    the DVR image of ``values`` (or of ``drawn_field``, the field a reader renders where it is not a grid of
    ``values``: a neural field) against the reference's, both drawn with the scene the reference resolves
    (default camera and transfer function, ``image_size`` pixels a side)."""
    from ..errors import InvalidParameterError
    from ..fields import GridField
    from ..render.renderer import render
    from ..scene import RenderSettings, Scene

    original = np.asarray(reference.values, np.float64)
    values = np.asarray(values)
    if values.shape != original.shape:
        raise InvalidParameterError(f"volumes differ in shape: {values.shape} against {original.shape}")
    error = np.abs(values.astype(np.float64) - original)
    scene = Scene(render=RenderSettings(mode="dvr", width=image_size, height=image_size))
    drawn = render(scene, field=reference, device=device)
    r = reference
    copy = drawn_field or GridField(values, r.spacing, r.origin, r.name, r.units, r.length_units, r.source)
    image = render(drawn.scene, field=copy, device=device)
    return {
        "volume_psnr": volume_psnr(values, original),
        "max_error": float(error.max()),
        "rmse": float(np.sqrt(np.mean(error**2))),
        "image_psnr": psnr(image.rgb8(), drawn.rgb8()),
        "image_ssim": ssim(image.rgb8(), drawn.rgb8()),
        "image_size": image_size,
    }


def is_volume_file(path: str | Path) -> bool:
    """Whether ``fieldscope compare`` takes ``path`` for a volume (a grid file) rather than an image: PNG and
    JPEG are images; a ``.npy`` is an image when 2-D, or 3-D with 3 or 4 channels and no JSON sidecar (the
    grid files ``fieldscope resample`` writes have one); every other file is a grid."""
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix in (".png", ".jpg", ".jpeg"):
        return False
    if suffix != ".npy":
        return True
    try:
        shape = np.load(path, mmap_mode="r").shape
    except (OSError, ValueError):
        return False  # the image reader says why
    return len(shape) == 3 and (shape[2] not in (3, 4) or path.with_suffix(".json").exists())


def compare_volumes(a, b, device: str = "auto") -> dict:
    """:func:`volume_quality` of the grid file ``a`` against the grid file ``b`` (any grid fieldscope reads,
    compressed fields included: a neural ``a`` is drawn from its network and compared at its voxel centres,
    as ``fieldscope compress`` measured it), with ``kind: "volumes"`` and the compared ``shape``."""
    from ..errors import InvalidParameterError
    from ..io import load

    fa, fb = load(a), load(b)
    for f, name, kinds in ((fa, a, ("grid", "neural")), (fb, b, ("grid",))):
        if f.kind not in kinds:
            raise InvalidParameterError(f"{name}: compare takes two images or two grids; this holds {f.kind} data")
    if fa.kind == "neural":
        values, drawn = fa.decoded(device).values, fa
    else:
        values, drawn = fa.values, None
    quality = volume_quality(fb, values, device, drawn_field=drawn)
    return {"kind": "volumes", "shape": [int(x) for x in fb.dims], **quality}
