"""SPH particles: positions, support radii, masses, densities, attributes and phases.

The interpolated field is A(x) = Σ_j (m_j / ρ_j) A_j W(|x − x_j|, H_j) (Monaghan 1992), density itself
Σ_j m_j W; Shepard normalisation divides by Σ_j (m_j / ρ_j) W. Smoothing lengths are stored as the
kernel's **support radius** H: readers convert each code's h with its convention
(:mod:`fieldscope.sph.kernels`).
"""

from __future__ import annotations

import numpy as np

from ..errors import DataError, FieldNotFoundError
from ..sph.kernels import check_kernel
from .base import Field

#: canonical name -> names codes use (matched case-insensitively)
ALIASES = {
    "density": ("density", "densities", "rho"),
    "masses": ("masses", "mass", "m"),
    "smoothing_length": ("smoothing_length", "smoothinglength", "smoothinglengths", "hsml", "hsmooth", "h"),
    "internal_energy": ("internal_energy", "internalenergy", "internalenergies", "u"),
    "temperature": ("temperature", "temp"),
    "velocities": ("velocities", "velocity", "vel"),
}


def canonical(name: str) -> str:
    """The canonical name of a field name or alias (the name itself, lower-cased, if it has none)."""
    key = name.lower().replace(" ", "_")
    for canon, names in ALIASES.items():
        if key == canon or key in names:
            return canon
    return key


class SphField(Field):
    """A set of SPH particles and the field to draw from them.

    Parameters
    ----------
    positions
        (N, 3) particle positions (file length units).
    support
        (N,) kernel support radii H (file length units), already converted from the file's h.
    masses
        (N,) particle masses (file mass units).
    attributes
        Per-particle arrays by name: (N,) scalars or (N, k) vectors (drawn as their magnitude).
    densities
        (N,) SPH densities, or ``None`` when the file has none (computed by summation when needed).
    phase
        (N,) integer material/phase ids, or ``None``.
    kernel
        Kernel name (:data:`fieldscope.sph.kernels.KERNELS`).
    field
        Name of the field to draw (an attribute, ``density`` or ``masses``).
    units
        Units by field name (strings such as ``"1e10 Msun / kpc**3"``); ``self.units`` is then the unit
        of the selected field, as for every field kind.
    box
        Periodic box size (3,) or ``None``.
    """

    kind = "sph"

    def __init__(
        self,
        positions,
        support,
        masses,
        attributes=None,
        densities=None,
        phase=None,
        kernel="cubic",
        field="density",
        units=None,
        length_units="",
        box=None,
        part="gas",
        source=None,
        meta=None,
    ):
        positions = np.asarray(positions)
        n = len(positions)
        if positions.ndim != 2 or positions.shape[1] != 3:
            raise DataError(f"particle positions must be N x 3 (got shape {positions.shape})")
        if n == 0:
            raise DataError(f"no {part} particles in {source or 'the data'}")
        support = np.broadcast_to(np.asarray(support, dtype=np.float64), (n,))
        masses = np.broadcast_to(np.asarray(masses, dtype=np.float64), (n,))
        for name, arr in (("positions", positions), ("smoothing lengths", support), ("masses", masses)):
            bad = int(np.count_nonzero(~np.isfinite(arr)))
            if bad:
                raise DataError(f"{source or 'particles'}: {bad} NaN/inf values in {name}")
        nonpos = int(np.count_nonzero(support <= 0))
        if nonpos:
            raise DataError(f"{source or 'particles'}: {nonpos} particles have smoothing length <= 0")
        self.positions = positions
        self.support = support
        self.masses = masses
        self.densities = None if densities is None else np.asarray(densities)
        self.phase = None if phase is None else np.asarray(phase)
        self.attributes = {canonical(k): np.asarray(v) for k, v in (attributes or {}).items()}
        for k, v in self.attributes.items():
            if len(v) != n:
                raise DataError(f"{source or 'particles'}: field '{k}' has {len(v)} values for {n} particles")
        self.kernel = check_kernel(kernel)
        self.field_units = {canonical(k): v for k, v in (units or {}).items()}
        self.length_units = length_units
        self.box = None if box is None else np.broadcast_to(np.asarray(box, dtype=np.float64), (3,)).copy()
        self.part = part
        self.source = source
        self.meta = dict(meta or {})
        lo = (positions - support[:, None]).min(axis=0)
        hi = (positions + support[:, None]).max(axis=0)
        self.bounds = np.stack([lo, hi]).astype(np.float64)
        self.select(field)

    # ------------------------------------------------------------------ fields
    def field_names(self) -> list[str]:
        """Every field this set can draw (file fields, canonical aliases and derived ones)."""
        names = {"density", "masses", "smoothing_length", *self.attributes}
        return sorted(names)

    def select(self, field: str | None) -> SphField:
        """Choose the field to draw (``None`` = density)."""
        name = canonical(field or "density")
        if name not in self.field_names():
            have = ", ".join(self.field_names())
            raise FieldNotFoundError(
                f"{self.source or 'particles'}: no field '{field}' for {self.part} (fields: {have})"
            )
        self.name = name
        self.units = self.field_units.get(name, "")
        return self

    def particle_values(self, name: str | None = None) -> np.ndarray | None:
        """Per-particle values of ``name`` (default: the selected field); ``None`` for density without
        densities in the file (it is then computed by SPH summation)."""
        name = canonical(name or self.name)
        if name == "density":
            return self.densities
        if name == "masses":
            return self.masses
        if name == "smoothing_length":
            return self.support
        v = self.attributes[name]
        return np.linalg.norm(v, axis=1) if v.ndim == 2 else v

    def sample_values(self) -> np.ndarray:
        v = self.particle_values()
        if v is None:  # density before summation: a per-particle estimate m / H³ sets the range
            v = self.masses / self.support**3
        return np.asarray(v, dtype=np.float64)

    def default_unit_distance(self) -> float:
        return float(np.median(self.support))

    def default_step(self) -> float:
        return float(0.25 * np.percentile(self.support, 10))

    def describe(self) -> dict:
        fields = {}
        for name in self.field_names():
            v = self.particle_values(name)
            fields[name] = {
                "units": self.field_units.get(name, ""),
                "range": None if v is None else [float(np.min(v)), float(np.max(v))],
                **({"derived": "SPH summation"} if v is None else {}),
            }
        return {
            "kind": "sph",
            "part": self.part,
            "count": len(self.positions),
            "kernel": self.kernel,
            "fields": fields,
            "bounds": [list(map(float, self.bounds[0])), list(map(float, self.bounds[1]))],
            "length_units": self.length_units,
            "box": None if self.box is None else [float(x) for x in self.box],
            "phases": None if self.phase is None else sorted(int(p) for p in np.unique(self.phase)),
            **self.meta,
        }
