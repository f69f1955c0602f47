"""Per-cell data importance (Piochowiak et al. 2020, §4.2): empty → 0, mixed phases → 1, one value →
1/N_bins, an even spread over every bin → 1, two values → 2/N_bins, a free surface → 1."""

from __future__ import annotations

import numpy as np
import pytest

import fieldscope as fs
from fieldscope.fields import SphField
from fieldscope.sph import cellgrid, importance
from fieldscope.sph.cellgrid import PAD


def block(cells=6):
    """Particles filling ``cells``³ unit cells (support 1), 64 per cell, one of each local index 0..63."""
    c = (np.arange(4 * cells) + 0.5) / 4
    x, y, z = np.meshgrid(c, c, c, indexing="ij")
    local = (np.floor(x * 4) % 4 + 4 * (np.floor(y * 4) % 4) + 16 * (np.floor(z * 4) % 4)).astype(int)
    assert importance.NBINS == 64  # one particle of each bin per cell
    return np.stack([x, y, z], -1).reshape(-1, 3), local.ravel()


def cell_importance(values, phase=None, device="cpu"):
    pos, _ = block()
    field = SphField(
        pos,
        np.ones(len(pos)),
        np.ones(len(pos)),
        densities=np.ones(len(pos)),
        phase=phase,
        attributes={"value": values},
        field="value",
        kernel="wendland_c2",
    )
    tf = fs.TransferFunction(vmin=0.0, vmax=float(importance.NBINS), scale="linear", unit_distance=1.0)
    table, _ = cellgrid.cell_table(field)
    assert table.levels == 1 and table.cell[0] == 1.0
    cells = cellgrid.cell_data(field, device, multiphase=phase is not None)
    out, typical, seconds = importance.compute(table, cells, [tf] * (1 if phase is None else 2), device)
    assert seconds >= 0
    nx, ny, nz = table.dims[0]
    slot = np.full(len(table.starts), -1)  # each cell's place among the cells with particles near (−1: none)
    for level, cells in enumerate(table.near):
        slot[cells] = np.arange(table.near_first[level], table.near_first[level + 1])
    slot = slot[: nx * ny * nz]
    near = slot >= 0  # the other cells: importance 0, no typical value (phase −1)
    per_cell = np.zeros(len(slot), np.float32)
    per_cell[near] = out.numpy()[slot[near]]
    typical_per_cell = np.tile(np.float32([-1.0, 0.0]), (len(slot), 1))
    typical_per_cell[near] = typical.numpy()[slot[near]]
    cell_importance.typical = typical_per_cell.reshape(nz, ny, nx, 2)
    return per_cell.reshape(nz, ny, nx)  # [k, j, i]


INNER = 2 * (PAD + 3)  # table coordinates of an interior cell: its 27 neighbours hold particles


def test_importance_cases(device):
    pos, local = block()
    imp = cell_importance(local + 0.5, device=device)  # each cell holds every bin once
    assert imp[INNER // 2, INNER // 2, INNER // 2] == pytest.approx(1.0, abs=1e-5)
    one = cell_importance(np.full(len(pos), 3.5), device=device)
    typical = cell_importance.typical
    assert one[INNER // 2, INNER // 2, INNER // 2] == pytest.approx(1.0 / importance.NBINS, abs=1e-6)
    two = cell_importance(local % 2 + 0.5, device=device)  # half in bin 0, half in bin 1: H = 1 bit
    assert two[INNER // 2, INNER // 2, INNER // 2] == pytest.approx(2.0 / importance.NBINS, abs=1e-6)
    # Empty: a padding cell with no particle in its neighbourhood.
    assert one[0, 0, 0] == 0.0
    # Each cell's typical value (phase, mean attribute): what a sample no drawn particle reaches takes.
    np.testing.assert_allclose(typical[INNER // 2, INNER // 2, INNER // 2], [0.0, 3.5])
    assert typical[0, 0, 0][0] == -1.0  # nothing near
    # A free surface: the first empty cells next to the particles, and the outermost particle cells.
    assert one[PAD - 1, PAD + 2, PAD + 2] == 1.0 and one[PAD, PAD + 2, PAD + 2] == 1.0


def test_mixed_phases_are_always_sampled(device):
    pos, local = block()
    centre = np.array([3.5, 3.5, 3.5])
    phase = np.zeros(len(pos), dtype=int)
    phase[np.argmin(np.linalg.norm(pos - centre, axis=1))] = 7  # one particle of another phase
    imp = cell_importance(np.full(len(pos), 3.5), phase=phase, device=device)
    c = PAD + 3  # the cell holding that particle, and its neighbours, mix phases
    assert imp[c, c, c] == 1.0 and imp[c + 1, c, c] == 1.0
    assert cell_importance.typical[c, c, c][0] == -2.0  # phases mix: no typical value
    assert imp[c - 2, c - 2, c - 2] == pytest.approx(1.0 / importance.NBINS)  # farther: one value
