"""Film: float accumulation over frames, progressive averaging, 8-bit conversion and PNG output.

Integrators add each frame into the film's device buffer (``accum[pixel] += value``); the film divides
by the number of frames. DVR films hold premultiplied RGBA (colour, 1 − transmittance); scalar films (MIP,
projection, slice) hold one float per pixel. PNGs carry the scene JSON in an ``iTXt`` chunk named
``fieldscope:scene`` so ``fieldscope render --session image.png`` can reproduce them.
"""

from __future__ import annotations

import io
import json
from pathlib import Path

import numpy as np
import warp as wp
from PIL import Image, PngImagePlugin

from ..errors import DataError, InvalidParameterError, ResourceError
from .memory import check_memory

SCENE_KEY = "fieldscope:scene"

#: Largest image, in pixels, fieldscope agrees to allocate (about 16 GiB of float32 RGBA, twice).
MAX_PIXELS = 1 << 28


def check_size(width: int, height: int, channels: int, device: str) -> None:
    """Refuse an image whose buffers would not fit in memory, with a one-line reason."""
    if width <= 0 or height <= 0:
        raise ResourceError(f"image size must be positive (got {width}x{height})")
    need = width * height * channels * 4 * 3  # accumulation + host copy + 8-bit/colour buffers
    if width * height > MAX_PIXELS:
        raise ResourceError(
            f"image {width}x{height} needs about {need / 2**30:.1f} GiB, more than fieldscope allocates "
            f"({MAX_PIXELS:,} pixels at most)"
        )
    check_memory(need, device, f"image {width}x{height}")


class Film:
    """Device accumulation buffer for ``frames`` progressive frames.

    Parameters
    ----------
    width, height
        Image size in pixels.
    channels
        4 for DVR (premultiplied RGBA), 1 for scalar modes.
    device
        Warp device name.
    """

    def __init__(self, width: int, height: int, channels: int, device: str):
        check_size(width, height, channels, device)
        self.width, self.height, self.channels, self.device = width, height, channels, device
        dtype = wp.vec4 if channels == 4 else wp.float32
        self.accum = wp.zeros(width * height, dtype=dtype, device=device)
        self.frames = 0

    def mean(self) -> np.ndarray:
        """The average of the accumulated frames: H×W×4 or H×W float32 (row 0 is the top)."""
        data = self.accum.numpy().astype(np.float32) / np.float32(max(self.frames, 1))
        shape = (self.height, self.width, 4) if self.channels == 4 else (self.height, self.width)
        return data.reshape(shape)


def rgba_to_rgb8(rgba: np.ndarray, background=(0.0, 0.0, 0.0)) -> np.ndarray:
    """Composite premultiplied RGBA over ``background`` and quantise to 8 bits (H×W×3 uint8)."""
    bg = np.asarray(background, dtype=np.float32)
    rgb = rgba[..., :3] + (1.0 - rgba[..., 3:4]) * bg
    return to_uint8(rgb)


def to_uint8(rgb: np.ndarray) -> np.ndarray:
    """Round [0, 1] floats to uint8 (values are clipped)."""
    return np.clip(np.rint(np.asarray(rgb, dtype=np.float64) * 255.0), 0, 255).astype(np.uint8)


def _png_info(scene_json: str | None, extra) -> PngImagePlugin.PngInfo:
    info = PngImagePlugin.PngInfo()
    if scene_json is not None:
        info.add_itxt(SCENE_KEY, scene_json)
    for key, value in (extra or {}).items():
        info.add_itxt(f"fieldscope:{key}", value if isinstance(value, str) else json.dumps(value))
    return info


#: Image formats written by suffix (Pillow's names). Only PNG carries the embedded scene (and the render facts),
#: so only a PNG reproduces itself with ``--session``; JPEG is lossy.
IMAGE_FORMATS = {".png": "PNG", ".jpg": "JPEG", ".jpeg": "JPEG", ".tif": "TIFF", ".tiff": "TIFF", ".webp": "WEBP"}


def image_format(path: str | Path) -> str:
    """Pillow's format name for ``path``'s suffix; a one-line error listing the supported suffixes."""
    suffix = Path(path).suffix.lower()
    if suffix not in IMAGE_FORMATS:
        got = f"'{suffix}'" if suffix else "no suffix"
        raise InvalidParameterError(
            f"{path}: unsupported image format ({got}); use {', '.join(IMAGE_FORMATS)} (only .png embeds the scene)"
        )
    return IMAGE_FORMATS[suffix]


def atomic_write(path: str | Path, write, suffix: str = ".part") -> Path:
    """Call ``write(tmp)`` on a temporary file beside ``path`` (its name + ``suffix``), then move it to ``path``.

    A half-written file never appears under the final name, and the temporary one is removed whatever
    stops the write (an error, a full disk, Ctrl-C); the system's refusals (no such folder, no permission,
    no space) come back as one :class:`DataError` line.
    """
    path = Path(path)
    tmp = path.with_name(path.name + suffix)
    try:
        write(tmp)
        tmp.replace(path)
    except BaseException as e:
        tmp.unlink(missing_ok=True)
        if isinstance(e, OSError):
            raise DataError(f"{path}: cannot write ({e.strerror or e})") from None
        raise
    return path


def write_png(path: str | Path, rgb8: np.ndarray, scene_json: str | None = None, extra=None) -> Path:
    """Write an 8-bit image; a PNG embeds ``scene_json`` and the ``extra`` text fields in its metadata, the
    other formats of :data:`IMAGE_FORMATS` (chosen by suffix) carry the pixels only."""
    path = Path(path)
    fmt = image_format(path)
    if path.is_dir():
        raise InvalidParameterError(f"{path}: is a folder, not an image file")
    path.parent.mkdir(parents=True, exist_ok=True)
    # zlib level 1: a 1024² picture in a third of the default's time (0.05 s against 0.15 s) for files a
    # fifth larger; the pixels are the same.
    options = {"pnginfo": _png_info(scene_json, extra), "compress_level": 1} if fmt == "PNG" else {}
    if fmt == "JPEG":
        options["quality"] = 95
    return atomic_write(path, lambda tmp: Image.fromarray(rgb8).save(tmp, format=fmt, **options))


def png_bytes(rgb8: np.ndarray, scene_json: str | None = None, extra=None) -> bytes:
    """The PNG of :func:`write_png`, in memory."""
    buf = io.BytesIO()
    Image.fromarray(rgb8).save(buf, format="PNG", pnginfo=_png_info(scene_json, extra))
    return buf.getvalue()


def read_png_scene(path: str | Path) -> str:
    """The scene JSON embedded in a fieldscope PNG."""
    try:
        with Image.open(path) as im:
            text = im.text.get(SCENE_KEY) if hasattr(im, "text") else None
    except (OSError, ValueError) as e:
        raise DataError(f"{path}: not a readable PNG ({e})") from None
    if not text:
        raise DataError(f"{path}: PNG has no embedded fieldscope scene")
    return text


def read_image(path: str | Path) -> np.ndarray:
    """Load a PNG/JPEG as uint8 H×W×C or a ``.npy`` as float (for ``compare``)."""
    path = Path(path)
    if not path.exists():
        raise DataError(f"{path}: no such file")
    if path.suffix.lower() == ".npy":
        try:
            return np.load(path, allow_pickle=False)
        except (OSError, ValueError) as e:
            raise DataError(f"{path}: not a readable .npy file ({e})") from None
    try:
        with Image.open(path) as im:
            return np.asarray(im.convert("RGBA" if im.mode in ("RGBA", "LA", "P") else "RGB"))
    except (OSError, ValueError) as e:
        raise DataError(f"{path}: not a readable image ({e})") from None
