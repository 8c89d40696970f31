r"""Positional encoding of object centroids (iSDF-style, on icosahedral directions).

SCL encodes the 3-D position :math:`x_o` of every object with the positional encoder of iSDF
(Ortiz et al., 2022), which in turn borrows the "twice-tessellated icosahedron" basis of
Mip-NeRF 360:

.. math::
    b(x) = \big[\, x,\ \sin(2^{k} A x)_{k=k_0..k_1},\ \cos(2^{k} A x)_{k=k_0..k_1} \,\big],

with the rows of :math:`A \in \mathbb R^{21 \times 3}` unit directions. With
:math:`k_0 = 0, k_1 = 5` (six octaves) the size is :math:`3 + 2 \cdot 21 \cdot 6 = 255`; together
with the 256-d PointNet++ object embedding this gives the 511-d node features of the dependency
network (the paper's "encoding of size 511" is that whole node vector).

Why 21 directions
-----------------
"Tessellating" a triangle with frequency :math:`v` (a class-I geodesic subdivision) places the
points :math:`(i\,a + j\,b + l\,c)/v`, :math:`i + j + l = v`, on each face and projects them onto
the unit sphere. An icosahedron tessellated that way has :math:`10 v^2 + 2` vertices. The
"twice-tessellated" icosahedron is frequency :math:`v = 2`: the 12 original vertices plus the 30
edge midpoints, i.e. 42 directions. They come in 21 antipodal pairs; since :math:`\sin` is odd and
:math:`\cos` even, :math:`\pm a` carry the same information, so one of each pair is kept: 21.
(Recursive midpoint subdivision applied twice, i.e. frequency 4, would give 162 vertices and 81
directions, which does not match the release's size.) This set coincides, up to the sign of each
row and the row order, with the 21 directions hard-coded in iSDF.

Canonical choice and order used here: for each pair keep the member whose first non-zero
coordinate in the order ``(z, y, x)`` is positive (the "upper" hemisphere, ties on the equator
resolved by ``y`` then ``x``); sort the rows by descending ``z``, then ``y``, then ``x``.

Feature layout (as in iSDF): ``[x' (3) | sin block (21*6) | cos block (21*6)]`` where inside each
block entry ``d * F + f`` is direction ``d`` at octave ``k_0 + f`` and
:math:`x' = \text{scale} \cdot (x - \text{offset})`; the paper uses scale 1 and no offset.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
from torch import Tensor, nn

__all__ = [
    "PositionalEncoder",
    "PositionalEncoderConfig",
    "geodesic_directions",
    "icosahedron",
]


def icosahedron(dtype: torch.dtype = torch.float64) -> tuple[Tensor, Tensor]:
    r"""The regular icosahedron inscribed in the unit sphere.

    Vertices are the cyclic permutations of :math:`(0, \pm 1, \pm \varphi)` normalised, with
    :math:`\varphi = (1 + \sqrt 5)/2`; faces are the 20 triples of mutually adjacent vertices
    (edge length 2 before normalisation).

    Returns:
        ``(vertices (12, 3), faces (20, 3) long)``.
    """
    phi = (1.0 + math.sqrt(5.0)) / 2.0
    verts = []
    for s1 in (-1.0, 1.0):
        for s2 in (-1.0, 1.0):
            verts.append((0.0, s1, s2 * phi))
            verts.append((s1, s2 * phi, 0.0))
            verts.append((s2 * phi, 0.0, s1))
    v = torch.tensor(verts, dtype=torch.float64)
    edge = 2.0
    d = torch.cdist(v, v)
    adjacent = (d - edge).abs() < 1e-9
    faces = []
    n = v.size(0)
    for i in range(n):
        for j in range(i + 1, n):
            if not adjacent[i, j]:
                continue
            for k in range(j + 1, n):
                if adjacent[i, k] and adjacent[j, k]:
                    faces.append((i, j, k))
    v = v / v.norm(dim=1, keepdim=True)
    return v.to(dtype), torch.tensor(faces, dtype=torch.long)


def _canonical_sign(v: Tensor, tol: float) -> Tensor:
    """Flip rows so that the first non-zero coordinate in order (z, y, x) is positive."""
    out = v.clone()
    for row in out:
        for c in (2, 1, 0):
            if abs(float(row[c])) > tol:
                if row[c] < 0:
                    row.neg_()
                break
    return out


def geodesic_directions(
    frequency: int = 2, remove_antipodal: bool = True, dtype: torch.dtype = torch.float32
) -> Tensor:
    r"""Unit directions of a frequency-``frequency`` geodesic tessellation of the icosahedron.

    Args:
        frequency: Tessellation frequency :math:`v \ge 1` (each edge is cut into :math:`v`
            pieces); ``1`` is the plain icosahedron, ``2`` the "twice-tessellated" one.
        remove_antipodal: Keep one direction of every antipodal pair (see the module docstring
            for which one).
        dtype: Output dtype (construction is done in float64).

    Returns:
        Directions, sorted by descending ``z``, ``y``, ``x``.

    Shapes:
        - **output** :math:`(10 v^2 + 2, 3)`, or half of that with ``remove_antipodal``
    """
    if frequency < 1:
        raise ValueError(f"frequency must be >= 1, got {frequency}")
    verts, faces = icosahedron(torch.float64)
    points = []
    for face in faces.tolist():
        a, b, c = verts[face[0]], verts[face[1]], verts[face[2]]
        for i in range(frequency + 1):
            for j in range(frequency + 1 - i):
                k = frequency - i - j
                points.append((i * a + j * b + k * c) / frequency)
    p = torch.stack(points)
    p = p / p.norm(dim=1, keepdim=True)
    tol = 1e-9
    # de-duplicate the points shared by neighbouring faces
    key = torch.round(p / 1e-7).long()
    _, first = _unique_rows(key)
    p = p[first]
    if remove_antipodal:
        p = _canonical_sign(p, tol)
        key = torch.round(p / 1e-7).long()
        _, first = _unique_rows(key)
        p = p[first]
    # clean exact zeros and sort by (-z, -y, -x)
    p = torch.where(p.abs() < tol, torch.zeros_like(p), p)
    rounded = torch.round(p * 1e9).long()
    order = sorted(range(p.size(0)), key=lambda i: tuple(-int(rounded[i, c]) for c in (2, 1, 0)))
    return p[order].to(dtype)


def _unique_rows(key: Tensor) -> tuple[Tensor, Tensor]:
    """Unique integer rows of ``key`` and the index of each one's first occurrence."""
    uniq, inverse = torch.unique(key, dim=0, return_inverse=True)
    first = torch.full((uniq.size(0),), key.size(0), dtype=torch.long)
    first.scatter_reduce_(0, inverse, torch.arange(key.size(0)), reduce="amin")
    return uniq, torch.sort(first).values


@dataclass(frozen=True)
class PositionalEncoderConfig:
    """Configuration of :class:`PositionalEncoder` (defaults: the paper / release setting).

    Attributes:
        min_deg: Lowest octave :math:`k_0` (frequency :math:`2^{k_0}`).
        max_deg: Highest octave :math:`k_1` (inclusive).
        frequency: Icosahedron tessellation frequency (2: 21 directions).
        scale: Multiplies the input before encoding (after subtracting ``offset``).
        offset: Origin of the encoding frame, subtracted from the input.
        include_input: Prepend the (scaled) input coordinates.
    """

    min_deg: int = 0
    max_deg: int = 5
    frequency: int = 2
    scale: float = 1.0
    offset: tuple[float, float, float] = (0.0, 0.0, 0.0)
    include_input: bool = True


class PositionalEncoder(nn.Module):
    r"""iSDF positional encoder on the twice-tessellated icosahedron (see the module docstring).

    .. math::
        b(x) = \big[\, x',\ \sin(2^{k} A x')_{k},\ \cos(2^{k} A x')_{k} \,\big],
        \qquad x' = s\,(x - o)

    Has no trainable parameters; the directions are a non-persistent buffer, so the module
    follows ``.to(device)`` and adds nothing to a state dict.

    Args:
        config: Encoder configuration.

    Shapes:
        - **input** :math:`(*, 3)`
        - **output** :math:`(*, 3 + 2 \cdot 21 \cdot 6) = (*, 255)` with the defaults
    """

    directions: Tensor
    frequencies: Tensor
    offset: Tensor

    def __init__(self, config: PositionalEncoderConfig | None = None) -> None:
        super().__init__()
        self.config = config or PositionalEncoderConfig()
        if self.config.max_deg < self.config.min_deg:
            raise ValueError("max_deg must be >= min_deg")
        # kept in float64 (exact construction) and cast to the input dtype in forward
        dirs = geodesic_directions(self.config.frequency, dtype=torch.float64)
        self.register_buffer("directions", dirs, persistent=False)
        degrees = torch.arange(self.config.min_deg, self.config.max_deg + 1, dtype=torch.float64)
        self.register_buffer("frequencies", torch.exp2(degrees), persistent=False)
        offset = torch.tensor(self.config.offset, dtype=torch.float64)
        self.register_buffer("offset", offset, persistent=False)

    @property
    def num_directions(self) -> int:
        return self.directions.size(0)

    @property
    def out_dim(self) -> int:
        """Size of the encoding: ``3 * include_input + 2 * num_directions * num_frequencies``."""
        n = 2 * self.num_directions * self.frequencies.numel()
        return n + (3 if self.config.include_input else 0)

    def forward(self, x: Tensor) -> Tensor:
        if x.size(-1) != 3:
            raise ValueError(f"expected 3-D points (..., 3), got {tuple(x.shape)}")
        xs = (x - self.offset.to(x.dtype)) * self.config.scale
        proj = xs @ self.directions.to(x.dtype).T  # (*, D)
        arg = (proj.unsqueeze(-1) * self.frequencies.to(x.dtype)).flatten(-2)  # (*, D*F)
        parts = [xs] if self.config.include_input else []
        parts += [torch.sin(arg), torch.cos(arg)]
        return torch.cat(parts, dim=-1)

    def extra_repr(self) -> str:
        c = self.config
        return (
            f"directions={self.num_directions}, degrees={c.min_deg}..{c.max_deg}, "
            f"out_dim={self.out_dim}"
        )
