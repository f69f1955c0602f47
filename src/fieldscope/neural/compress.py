"""``fieldscope compress``: a grid, or any field through its exact resampling, into a compressed-field file
(:mod:`.container`), with its quality measured against the original
(:func:`.quality.volume_quality`)."""

from __future__ import annotations

import time
from pathlib import Path

from ..errors import InvalidParameterError


def source_grid(path, field: str | None = None, grid: int | None = None, method: str | None = None,
                device: str = "auto", **options):  # fmt: skip
    """The grid to compress: the file's grid, or its particles or cells resampled to ``grid`` voxels along the
    longest side (:func:`fieldscope.resample.grid_of`)."""
    from ..io import load
    from ..resample import grid_of

    loaded = load(path, field=field, **options)
    if loaded.kind == "grid":
        if grid is not None:
            raise InvalidParameterError(f"{path}: is a grid already; --grid N resamples particles and cells")
        return loaded
    if grid is None:
        raise InvalidParameterError(f"{path}: holds {loaded.kind} data; give --grid N to compress its resampling")
    try:
        return grid_of(loaded, grid, method, device)
    except InvalidParameterError as e:
        raise InvalidParameterError(f"{path}: {e}") from None


def compress(grid, out, codec: str, error_bound=None, psnr=None, ratio=None, device: str = "auto") -> dict:
    """Compress ``grid`` with ``codec`` to one target and write the compressed-field file ``out``; returns
    its header (:func:`.container.header`) with the seconds taken (``compress_seconds``, and
    ``decompress_seconds`` of the round trip that measured the quality)."""
    from . import container
    from .codecs import codec as codec_named
    from .codecs import encode
    from .quality import volume_quality

    out = Path(out)
    if out.suffix.lower() not in (".h5", ".hdf5"):
        raise InvalidParameterError(f"-o {out}: a compressed field is an HDF5 file (.h5 or .hdf5)")
    t0 = time.perf_counter()
    encoded = encode(codec, grid.values, error_bound=error_bound, psnr=psnr, ratio=ratio)
    t1 = time.perf_counter()
    decoded = codec_named(codec).decode(encoded.payload, encoded.params, grid.dims)
    t2 = time.perf_counter()
    measured = volume_quality(grid, decoded, device)
    measured.update(compress_seconds=t1 - t0, decompress_seconds=t2 - t1)
    container.write(out, grid, codec, encoded.payload, encoded.params, measured, int(grid.values.nbytes))
    return container.header(out)


def decompress(path, out) -> Path:
    """Write the grid of the compressed field ``path`` to ``out`` (``.npy``, with a JSON sidecar of its
    spacing, origin, field and units, as ``fieldscope resample`` writes)."""
    import json

    from ..cli_render import save_npy
    from ..render.film import atomic_write
    from .container import read

    out = Path(out)
    if out.suffix.lower() != ".npy":
        raise InvalidParameterError(f"-o {out}: the output must be a .npy file")
    grid = read(Path(path))
    atomic_write(out, lambda tmp: save_npy(tmp, grid.values))
    sidecar = {**grid.sidecar(), "codec": grid.meta["codec"], "source": str(path)}
    atomic_write(out.with_suffix(".json"), lambda tmp: Path(tmp).write_text(json.dumps(sidecar, indent=1)))
    return out
