"""``fieldscope compress`` and ``fieldscope decompress``: fields stored small (:mod:`fieldscope.neural`)."""

from __future__ import annotations

import json

from . import cli_render


def add_parsers(sub) -> None:
    c = sub.add_parser(
        "compress",
        help="compress a grid (or a resampled particle or cell field) into one HDF5 file",
        description="Compress a grid with an error-bounded codec, SZ3 (prediction) or ZFP (transform), to one "
        "target: --error-bound E (every voxel within E, in the field's units), --psnr P (dB on the data range) "
        "or --ratio R (against float32); or as a neural field (--codec neural --ratio R: a hash-grid network "
        "of that size, trained now and rendered straight from its weights). Particles and cells are compressed "
        "through their exact resampling "
        "(--grid N). The file keeps the grid's dimensions, spacing, origin, units and range, a macrocell "
        "min/max grid, the payload and the quality measured now (volume PSNR, largest error, the DVR image's "
        "PSNR and SSIM); fieldscope render, info and explore open it like any grid.",
    )
    c.add_argument("file", help="grid, particle or cell file")
    c.add_argument("-o", "--output", required=True, help="output .h5")
    c.add_argument("--codec", choices=["sz3", "zfp", "neural"], default="sz3", help="codec (default sz3)")
    target = c.add_mutually_exclusive_group(required=True)
    target.add_argument("--error-bound", type=float, metavar="E", help="largest error a voxel may take (units)")
    target.add_argument("--psnr", type=float, metavar="P", help="volume PSNR to reach (dB, on the data range)")
    target.add_argument("--ratio", type=float, metavar="R", help="compression ratio against float32")
    c.add_argument("--grid", type=int, metavar="N", help="resample particles or cells: voxels along the longest side")
    c.add_argument("--method", help="resampling method (as fieldscope resample; default exact)")
    c.add_argument("--field", help="field to compress")
    c.add_argument("--part", help="particle type: gas (default), dm, stars")
    c.add_argument("--device", default="auto", help="auto, cpu, cuda:N (resampling, training, the quality images)")
    n = c.add_argument_group("neural codec")
    n.add_argument("--weights", choices=["fp16", "int8"],
                   help="stored weights: int8 tables (default: twice fp16's entries at one ratio) or fp16")  # fmt: skip
    n.add_argument("--steps", type=int, help="training steps (default 1500)")
    n.add_argument("--batch", type=int, help="points a training step (default 16384)")
    n.add_argument("--seed", type=int, help="seed of the initial weights and the points (default 0)")
    n.add_argument("--train-on", choices=["grid", "points"],
                   help="grid: the resampled grid's interpolant (default); points: exact samples of the "
                   "particles or cells over the grid's box")  # fmt: skip
    c.add_argument("--json", action="store_true", help="print one JSON object")
    c.add_argument("--no-progress", action="store_true", help=cli_render.NO_PROGRESS_HELP)
    d = sub.add_parser(
        "decompress",
        help="write a compressed field's grid back (.npy + JSON sidecar)",
        description="Decode a file written by fieldscope compress into a .npy grid (indexed [x, y, z]) and its "
        ".json sidecar of spacing, origin, field and units, which fieldscope render reads back.",
    )
    d.add_argument("file", help="compressed field (.h5)")
    d.add_argument("-o", "--output", required=True, help="output .npy")
    d.add_argument("--json", action="store_true", help="print one JSON object")


def cmd_compress(a) -> int:
    from .errors import InvalidParameterError
    from .neural.compress import compress, sources

    options = {"part": a.part} if a.part else {}
    neural = {"weights": a.weights, "steps": a.steps, "batch": a.batch, "seed": a.seed, "train_on": a.train_on}
    neural = {k: v for k, v in neural.items() if v is not None}
    if neural and a.codec != "neural":
        raise InvalidParameterError(
            f"{', '.join('--' + k.replace('_', '-') for k in neural)}: options of --codec neural"
        )
    grid, field = sources(a.file, field=a.field, grid=a.grid, method=a.method, device=a.device, **options)
    h = compress(grid, a.output, a.codec, error_bound=a.error_bound, psnr=a.psnr, ratio=a.ratio, device=a.device,
                 source=field, **neural)  # fmt: skip
    q = h["quality"]
    if a.json:
        print(json.dumps({"output": a.output, **h}))
    else:
        print(
            f"wrote {a.output}: {h['codec']} ratio {h['ratio_float32']:.1f} against float32 "
            f"({h['ratio_stored']:.1f} against {h['dtype']}), volume PSNR {q['volume_psnr']:.2f} dB, "
            f"max error {q['max_error']:.4g}, image PSNR {q['image_psnr']:.2f} dB, SSIM {q['image_ssim']:.4f}"
        )
    return 0


def cmd_decompress(a) -> int:
    from .neural.compress import decompress

    out = decompress(a.file, a.output)
    print(json.dumps({"output": str(out)}) if a.json else f"wrote {out}")
    return 0
