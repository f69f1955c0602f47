"""Field names: the canonical names of the quantities codes spell differently, and the aliases that reach them.

Names match case-insensitively, with spaces as underscores; a name without an alias is its own canonical
name (lower-cased). Every particle and cell field is stored under its canonical name, so ``--field rho`` and
``--field Density`` both draw ``density`` (the command-line contract of ``DESIGN.md``).
"""

from __future__ import annotations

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
