"""The neural field's network: a multiresolution hash encoding (Müller, Evans, Schied & Keller 2022,
"Instant neural graphics primitives", ACM TOG 41(4), §3) and a small MLP, as Warp functions, one source for
CPU and CUDA, for training (differentiated through ``wp.Tape``) and for the ray marcher's samples.

**Encoding.** Level l of :data:`LEVELS` has resolution N_l = ⌊N_min · b^l⌋ (b from N_min to N_max over the
levels, their Eq. 3); a point x ∈ [0, 1]³ falls in a cell of that lattice, whose eight corners index a table
of T feature vectors of :data:`FEATURES` floats: directly where (N_l + 1)³ ≤ T, else by the spatial hash
h(c) = (c_x · 1 ⊕ c_y · 2654435761 ⊕ c_z · 805459861) mod T (their Eq. 4). The corners' features are
interpolated trilinearly and the levels' concatenated: :data:`INPUTS` = LEVELS · FEATURES numbers.

**Network.** Two hidden layers of :data:`WIDTH` ReLU units and one linear output, the normalised value
v ∈ [0, 1] of the field (the grid's range mapped to it), in whole Warp vectors and a matrix. One
:func:`evaluate` serves the ray marcher and, through its adjoint, training. Its one loop has a constant
trip count, which Warp unrolls, and it accumulates whole vectors, never a vector's components inside a
dynamic loop (a pattern whose gradients have been seen to go wrong). The tests compare it with a float64
NumPy network, and every parameter's gradient with finite differences.

**Parameters** live in one float32 array, :class:`Layout` giving each part's offset: the tables (level,
entry, feature), the first layer's weights by columns, the second's by rows, the biases, the output
weights and bias.
"""

# No "from __future__ import annotations": Warp evaluates kernel annotations.

from dataclasses import dataclass

import numpy as np
import warp as wp

from ..device import KERNEL_OPTIONS, kernel_factory, launch

#: Resolution levels of the encoding.
LEVELS = 8
#: Features per table entry.
FEATURES = 2
#: The network's inputs (the levels' features, concatenated).
INPUTS = LEVELS * FEATURES
#: Hidden units per layer.
WIDTH = 16

#: The spatial hash's primes (Müller et al. 2022, after Teschner et al. 2003), x's being 1.
PRIME_Y = wp.constant(wp.uint32(2654435761))
PRIME_Z = wp.constant(wp.uint32(805459861))

Hidden = wp.types.vector(length=WIDTH, dtype=wp.float32)
Square = wp.types.matrix(shape=(WIDTH, WIDTH), dtype=wp.float32)


@dataclass(frozen=True)
class Layout:
    """Where each part of the parameters lives in the flat array, for tables of ``table`` entries a level
    and resolutions from ``coarsest`` to ``finest``."""

    table: int
    coarsest: int
    finest: int

    @property
    def tables(self) -> int:
        return LEVELS * self.table * FEATURES

    @property
    def w1(self) -> int:
        """The first layer, by columns: input k's weights to the WIDTH units at w1 + k · WIDTH."""
        return self.tables

    @property
    def w2(self) -> int:
        """The second layer, row-major (unit × input)."""
        return self.w1 + INPUTS * WIDTH

    @property
    def b1(self) -> int:
        return self.w2 + WIDTH * WIDTH

    @property
    def b2(self) -> int:
        return self.b1 + WIDTH

    @property
    def w3(self) -> int:
        return self.b2 + WIDTH

    @property
    def b3(self) -> int:
        return self.w3 + WIDTH

    @property
    def size(self) -> int:
        return self.b3 + 1

    def resolutions(self) -> np.ndarray:
        """N_l for each level: geometric from ``coarsest`` to ``finest`` (Müller et al., Eq. 2–3)."""
        growth = (self.finest / self.coarsest) ** (1.0 / max(1, LEVELS - 1))
        return np.floor(self.coarsest * growth ** np.arange(LEVELS)).astype(np.int32)

    def initial(self, seed: int) -> np.ndarray:
        """Parameters to start training from: table entries uniform in ±10⁻⁴ (their §4), weights by He's
        initialisation (uniform with variance 2 / fan-in), biases zero; deterministic for ``seed``."""
        rng = np.random.default_rng(seed)
        p = np.zeros(self.size, np.float32)
        p[: self.tables] = rng.uniform(-1e-4, 1e-4, self.tables)
        for at, fan_in, fan_out in ((self.w1, INPUTS, WIDTH), (self.w2, WIDTH, WIDTH), (self.w3, WIDTH, 1)):
            bound = np.sqrt(6.0 / fan_in)
            p[at : at + fan_in * fan_out] = rng.uniform(-bound, bound, fan_in * fan_out)
        return p


@wp.struct
class Network:
    """The device view of a network: its parameters (``params``: the tables are read from it), the levels'
    resolutions, and the MLP's weights as Warp vectors and a matrix over the same memory (``columns``: the
    first layer's, one an input; ``square``: the second layer; ``vectors``: the biases b1, b2 and the
    output weights; b3 at ``params[b3]``). Vector and matrix arithmetic runs 3× faster on the CPU than
    the same sums over scalars, and its adjoints are Warp's own."""

    params: wp.array(dtype=wp.float32)
    resolution: wp.array(dtype=wp.int32)
    table: int
    b3: int
    columns: wp.array(dtype=Hidden)
    square: wp.array(dtype=Square)
    vectors: wp.array(dtype=Hidden)


def _view(a: wp.array, at: int, count: int, dtype) -> wp.array:
    """``count`` elements of ``dtype`` over ``a``'s floats from ``at`` on (no copy), its gradient over
    ``a.grad``'s where ``a`` has one: what the kernels read or add to there is ``a``'s."""
    size = wp.types.type_size_in_bytes(dtype)
    grad = None if a.grad is None else _view(a.grad, at, count, dtype)
    return wp.array(ptr=a.ptr + 4 * at, dtype=dtype, shape=(count,), capacity=count * size, device=a.device,
                    copy=False, grad=grad, requires_grad=grad is not None)  # fmt: skip


def network(params: wp.array, layout: Layout, device: str) -> Network:
    """The :class:`Network` struct over ``params`` (a float32 array of ``layout.size``; its gradient, if it
    has one, receives the training kernel's adjoints)."""
    n = Network()
    n.params = params
    n.resolution = wp.array(layout.resolutions(), dtype=wp.int32, device=device)
    n.table = layout.table
    n.b3 = layout.b3
    n.columns = _view(params, layout.w1, INPUTS, Hidden)
    n.square = _view(params, layout.w2, 1, Square)
    n.vectors = _view(params, layout.b1, 3, Hidden)
    return n


@wp.func
def corner_slot(net: Network, level: int, res: int, cx: int, cy: int, cz: int) -> int:
    """The table entry of lattice corner (cx, cy, cz) at a level of resolution ``res``: direct where the
    level's (res + 1)³ corners fit the table, else the spatial hash (Müller et al., Eq. 4)."""
    side = res + 1
    slot = int(0)
    if side * side * side <= net.table:
        slot = (cx * side + cy) * side + cz
    else:
        h = wp.uint32(cx) ^ (wp.uint32(cy) * PRIME_Y) ^ (wp.uint32(cz) * PRIME_Z)
        slot = int(h % wp.uint32(net.table))
    return (level * net.table + slot) * FEATURES


@wp.func
def level_features(net: Network, x: wp.vec3, level: int) -> wp.vec2:
    """Level ``level``'s features at ``x`` ∈ [0, 1]³ (clamped): the trilinear mix of its cell's corners'."""
    res = net.resolution[level]
    p = wp.vec3(wp.clamp(x[0], 0.0, 1.0), wp.clamp(x[1], 0.0, 1.0), wp.clamp(x[2], 0.0, 1.0)) * float(res)
    i = wp.min(int(wp.floor(p[0])), res - 1)
    j = wp.min(int(wp.floor(p[1])), res - 1)
    k = wp.min(int(wp.floor(p[2])), res - 1)
    fx = p[0] - float(i)
    fy = p[1] - float(j)
    fz = p[2] - float(k)
    f0 = float(0.0)
    f1 = float(0.0)
    for c in range(8):
        dx = c & 1
        dy = (c >> 1) & 1
        dz = (c >> 2) & 1
        w = wp.where(dx == 1, fx, 1.0 - fx) * wp.where(dy == 1, fy, 1.0 - fy) * wp.where(dz == 1, fz, 1.0 - fz)
        at = corner_slot(net, level, res, i + dx, j + dy, k + dz)
        f0 = f0 + w * net.params[at]
        f1 = f1 + w * net.params[at + 1]
    return wp.vec2(f0, f1)


@wp.func
def evaluate(net: Network, x: wp.vec3) -> float:
    """The network's value at ``x`` ∈ [0, 1]³ (the normalised field). The first layer adds each level's
    features times their weight columns as they come, so the encoding is never assembled."""
    pre = net.vectors[0]
    for level in range(LEVELS):
        f = level_features(net, x, level)
        pre = pre + net.columns[level * FEATURES] * f[0] + net.columns[level * FEATURES + 1] * f[1]
    zero = Hidden()
    h1 = wp.max(pre, zero)
    h2 = wp.max(net.square[0] * h1 + net.vectors[1], zero)
    return wp.dot(net.vectors[2], h2) + net.params[net.b3]


@kernel_factory(variants=lambda: [()])
def evaluate_kernel() -> wp.Kernel:
    """Kernel ``(offset, net, points, out)``: the network's value at each point."""

    @wp.kernel(module="unique", module_options=KERNEL_OPTIONS)
    def evaluate_points(offset: int, net: Network, points: wp.array(dtype=wp.vec3), out: wp.array(dtype=wp.float32)):
        i = wp.tid() + offset
        out[i] = evaluate(net, points[i])

    return evaluate_points


@kernel_factory(variants=lambda: [()])
def squared_error_kernel() -> wp.Kernel:
    """Kernel ``(offset, net, points, targets, scale, loss)``: loss += scale · (network(x_i) − target_i)²
    (scale 1 / batch: the mean squared error), with its adjoint (what training differentiates)."""

    @wp.kernel(module="unique", module_options={**KERNEL_OPTIONS, "enable_backward": True})
    def squared_error(
        offset: int,
        net: Network,
        points: wp.array(dtype=wp.vec3),
        targets: wp.array(dtype=wp.float32),
        scale: float,
        loss: wp.array(dtype=wp.float32),
    ):
        i = wp.tid() + offset
        d = evaluate(net, points[i]) - targets[i]
        wp.atomic_add(loss, 0, scale * d * d)

    return squared_error


def values_at(params: wp.array, layout: Layout, points: np.ndarray, device: str) -> np.ndarray:
    """The network's values at ``points`` ((N, 3) in [0, 1]³), float32."""
    pts = wp.array(np.ascontiguousarray(points, np.float32), dtype=wp.vec3, device=device)
    out = wp.zeros(len(points), dtype=wp.float32, device=device)
    launch(evaluate_kernel(), len(points), [network(params, layout, device), pts, out], device)
    return out.numpy()


def loss_and_gradient(params: np.ndarray, layout: Layout, points: np.ndarray, targets: np.ndarray, device: str):
    """The mean squared error of the network with ``params`` on (points, targets), and its gradient with
    respect to every parameter (``wp.Tape``)."""
    p = wp.array(np.asarray(params, np.float32), dtype=wp.float32, device=device, requires_grad=True)
    pts = wp.array(np.ascontiguousarray(points, np.float32), dtype=wp.vec3, device=device)
    tgt = wp.array(np.asarray(targets, np.float32), dtype=wp.float32, device=device)
    loss = wp.zeros(1, dtype=wp.float32, device=device, requires_grad=True)
    tape = wp.Tape()
    with tape:
        net = network(p, layout, device)
        inputs = [0, net, pts, tgt, 1.0 / len(points), loss]
        wp.launch(squared_error_kernel(), len(points), inputs, device=device)
    tape.backward(loss)
    return float(loss.numpy()[0]), p.grad.numpy().copy()


def reference_values(params: np.ndarray, layout: Layout, points: np.ndarray) -> np.ndarray:
    """The network in plain float64 NumPy, written for clarity: the tests' oracle for :func:`evaluate` and,
    through finite differences, for its gradient."""
    p = np.asarray(params, np.float64)
    x = np.clip(np.asarray(points, np.float64), 0.0, 1.0)
    features = []
    for level, res in enumerate(layout.resolutions()):
        q = x * res
        cell = np.minimum(np.floor(q).astype(np.int64), res - 1)
        frac = q - cell
        f = np.zeros((len(x), FEATURES))
        for c in range(8):
            d = np.array([c & 1, (c >> 1) & 1, (c >> 2) & 1])
            w = np.prod(np.where(d == 1, frac, 1.0 - frac), axis=1)
            corner = cell + d
            side = res + 1
            if side**3 <= layout.table:
                slot = (corner[:, 0] * side + corner[:, 1]) * side + corner[:, 2]
            else:
                u = corner.astype(np.uint64)
                h = u[:, 0] ^ (u[:, 1] * np.uint64(2654435761)) ^ (u[:, 2] * np.uint64(805459861))
                slot = ((h & np.uint64(0xFFFFFFFF)) % np.uint64(layout.table)).astype(np.int64)
            at = (level * layout.table + slot) * FEATURES
            f += w[:, None] * np.stack([p[at], p[at + 1]], axis=1)
        features.append(f)
    e = np.concatenate(features, axis=1)
    w1 = p[layout.w1 : layout.w2].reshape(INPUTS, WIDTH)  # by columns
    w2 = p[layout.w2 : layout.b1].reshape(WIDTH, WIDTH)
    h1 = np.maximum(e @ w1 + p[layout.b1 : layout.b2], 0.0)
    h2 = np.maximum(h1 @ w2.T + p[layout.b2 : layout.w3], 0.0)
    return h2 @ p[layout.w3 : layout.b3] + p[layout.b3]
