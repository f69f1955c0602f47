"""``fieldscope compress``: a grid, or any field through its exact resampling, into a compressed-field file
(:mod:`.container`), with its quality measured against the original
(:func:`.quality.volume_quality`)."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from ..errors import InvalidParameterError


def source_grid(path, field: str | None = None, grid: int | None = None, method: str | None = None,
                device: str = "auto", **options):  # fmt: skip
    """The grid to compress: the file's grid, or its particles or cells resampled to ``grid`` voxels along the
    longest side (:func:`fieldscope.resample.grid_of`)."""
    return sources(path, field, grid, method, device, **options)[0]


def sources(path, field: str | None = None, grid: int | None = None, method: str | None = None,
            device: str = "auto", **options):  # fmt: skip
    """:func:`source_grid` and the field the file holds (the particles or cells a resampled grid came from,
    which a neural field may train on directly; the grid itself for a grid file)."""
    from ..io import load
    from ..resample import grid_of

    loaded = load(path, field=field, **options)
    if loaded.kind == "grid":
        if grid is not None:
            raise InvalidParameterError(f"{path}: is a grid already; --grid N resamples particles and cells")
        return loaded, loaded
    if loaded.kind == "neural":
        raise InvalidParameterError(f"{path}: is a neural field; decompress it to compress it again")
    if grid is None:
        raise InvalidParameterError(f"{path}: holds {loaded.kind} data; give --grid N to compress its resampling")
    try:
        return grid_of(loaded, grid, method, device), loaded
    except InvalidParameterError as e:
        raise InvalidParameterError(f"{path}: {e}") from None


def compress(grid, out, codec: str, error_bound=None, psnr=None, ratio=None, device: str = "auto", source=None,
             **neural) -> dict:  # fmt: skip
    """Compress ``grid`` with ``codec`` to one target and write the compressed-field file ``out``; returns
    its header (:func:`.container.header`) with the seconds taken (``compress_seconds``, and
    ``decompress_seconds`` of the round trip that measured the quality).

    The ``neural`` codec takes a ``ratio`` and, in ``neural``, :func:`.network_codec.encode`'s ``weights``,
    ``steps``, ``batch`` and ``seed``, and ``train_on``: ``grid`` (the grid's interpolant, the default) or
    ``points`` (exact samples of ``source``, the particle or cell field ``grid`` resamples).
    """
    from . import container
    from .codecs import codec as codec_named
    from .codecs import encode
    from .quality import volume_quality

    out = Path(out)
    if out.suffix.lower() not in (".h5", ".hdf5"):
        raise InvalidParameterError(f"-o {out}: a compressed field is an HDF5 file (.h5 or .hdf5)")
    if codec == "neural":
        return _compress_neural(grid, out, error_bound, psnr, ratio, device, source, **neural)
    if neural:
        raise InvalidParameterError(f"{', '.join(neural)}: options of the neural codec, not of {codec}")
    t0 = time.perf_counter()
    encoded = encode(codec, grid.values, error_bound=error_bound, psnr=psnr, ratio=ratio)
    t1 = time.perf_counter()
    decoded = codec_named(codec).decode(encoded.payload, encoded.params, grid.dims)
    t2 = time.perf_counter()
    measured = volume_quality(grid, decoded, device)
    measured.update(compress_seconds=t1 - t0, decompress_seconds=t2 - t1)
    container.write(out, grid, codec, encoded.payload, encoded.params, measured, int(grid.values.nbytes))
    return container.header(out)


#: Exact samples of a particle or cell field a ``points`` training draws from, at most.
POOL = 1 << 22


def _draw(grid, source, train_on: str, samples: int, seed: int, device: str):
    """What the network trains on: the grid's interpolant, or a pool of exact samples of ``source`` at
    uniform points of the grid's box (``samples`` of them, at most :data:`POOL`)."""
    from .train import grid_draw, pool_draw

    lo, hi = grid.value_range()
    span = (hi - lo) or 1.0
    if train_on == "grid":
        return grid_draw(grid.values, lo, span)
    if train_on != "points":
        raise InvalidParameterError(f"--train-on must be grid or points (got {train_on})")
    if source is None or source.kind not in ("sph", "voronoi"):
        raise InvalidParameterError("--train-on points needs particles or cells (a grid trains on its voxels)")
    from .. import progress
    from ..fields import DeviceRequest
    from ..fields.points import sample_points

    request = DeviceRequest(linear=True)
    x = np.random.default_rng(seed + 1).random((min(POOL, samples), 3)).astype(np.float32)
    world = grid.bounds[0] + x * (grid.bounds[1] - grid.bounds[0])
    with progress.stage("samples", what=f"{len(x)} exact samples of the {source.kind} field"):
        values = sample_points(source.sampler_key(request), source.device_arg(device, request), world, device)
    return pool_draw(x, values, lo, span)


def _compress_neural(grid, out: Path, error_bound, psnr, ratio, device: str, source, train_on: str = "grid",
                     weights: str | None = None, steps: int | None = None, batch: int | None = None,
                     seed: int = 0) -> dict:  # fmt: skip
    from ..device import resolve
    from ..fields import NeuralField
    from . import container, network_codec
    from .quality import volume_quality

    if error_bound is not None or psnr is not None or ratio is None:
        raise InvalidParameterError(
            "the neural codec takes --ratio R (its size): a network bounds no voxel's error; the error it "
            "reaches is measured and stored"
        )
    device = resolve(device)
    weights = weights or network_codec.WEIGHTS
    steps = network_codec.STEPS if steps is None else steps
    batch = network_codec.BATCH if batch is None else batch
    t0 = time.perf_counter()
    draw = _draw(grid, source, train_on, steps * batch, seed, device)
    payload, params, stored, layout = network_codec.encode(draw, grid.dims, ratio, weights, steps, batch, seed, device)
    params["train_on"] = train_on
    t1 = time.perf_counter()
    field = NeuralField(stored, layout, grid.dims, grid.spacing, grid.origin, grid.value_range(), grid.macrocells(),
                        grid.name, grid.units, grid.length_units, grid.source)  # fmt: skip
    decoded = field.decoded(device)
    t2 = time.perf_counter()
    # The bricks must hold the network's values, which are not the grid's: their hull, widened by the
    # largest error at the voxel centres (the network varies smoothly between them).
    error = float(np.max(np.abs(decoded.values - np.asarray(grid.values, np.float32))))
    (glo, ghi), (dlo, dhi) = grid.macrocells(), decoded.macrocells()
    cells = (np.minimum(glo, dlo) - error, np.maximum(ghi, dhi) + error)
    field = NeuralField(stored, layout, grid.dims, grid.spacing, grid.origin, grid.value_range(), cells, grid.name,
                        grid.units, grid.length_units, grid.source)  # fmt: skip
    measured = volume_quality(grid, decoded.values, device, drawn_field=field)
    measured.update(compress_seconds=t1 - t0, decompress_seconds=t2 - t1)
    container.write(out, grid, "neural", payload, params, measured, int(grid.values.nbytes), macrocells=cells)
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
    if grid.kind == "neural":
        grid = grid.decoded()
    atomic_write(out, lambda tmp: save_npy(tmp, grid.values))
    sidecar = {**grid.sidecar(), "codec": grid.meta["codec"], "source": str(path)}
    atomic_write(out.with_suffix(".json"), lambda tmp: Path(tmp).write_text(json.dumps(sidecar, indent=1)))
    return out
