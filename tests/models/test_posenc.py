"""Icosahedral positional encoding: 21 directions, 255 features."""

from __future__ import annotations

import math

import torch

from scl.models.posenc import (
    PositionalEncoder,
    PositionalEncoderConfig,
    geodesic_directions,
    icosahedron,
)

# The 21 directions hard-coded in iSDF's positional encoder (the paper's reference
# implementation), as numbers; ours must be the same set up to the sign of each row.
_ISDF_DIRECTIONS = [
    (0.8506508, 0, 0.5257311), (0.809017, 0.5, 0.309017), (0.5257311, 0.8506508, 0),
    (1, 0, 0), (0.809017, 0.5, -0.309017), (0.8506508, 0, -0.5257311),
    (0.309017, 0.809017, -0.5), (0, 0.5257311, -0.8506508), (0.5, 0.309017, -0.809017),
    (0, 1, 0), (-0.5257311, 0.8506508, 0), (-0.309017, 0.809017, -0.5),
    (0, 0.5257311, 0.8506508), (-0.309017, 0.809017, 0.5), (0.309017, 0.809017, 0.5),
    (0.5, 0.309017, 0.809017), (0.5, -0.309017, 0.809017), (0, 0, 1),
    (-0.5, 0.309017, 0.809017), (-0.809017, 0.5, 0.309017), (-0.809017, 0.5, -0.309017),
]  # fmt: skip


def test_icosahedron():
    v, f = icosahedron()
    assert v.shape == (12, 3) and f.shape == (20, 3)
    assert torch.allclose(v.norm(dim=1), torch.ones(12, dtype=v.dtype))
    # every vertex has degree 5 (appears in 5 faces)
    assert torch.bincount(f.flatten()).tolist() == [5] * 12


def test_directions_count_norm_and_no_antipodes():
    d = geodesic_directions(2, dtype=torch.float64)
    assert d.shape == (21, 3)
    assert torch.allclose(d.norm(dim=1), torch.ones(21, dtype=d.dtype))
    cos = d @ d.T
    off = cos[~torch.eye(21, dtype=torch.bool)]
    assert off.abs().max() < 1 - 1e-6  # no duplicates and no antipodal pairs
    full = geodesic_directions(2, remove_antipodal=False, dtype=torch.float64)
    assert full.shape == (42, 3)  # 12 vertices + 30 edge midpoints
    # the full set is closed under negation and is exactly {+d} U {-d}: every direction of
    # one set has its twin in the other, compared coordinate by coordinate (subtraction is
    # exactly rounded, so twins differ only by the few ulps the normalisation's 3-term sum may
    # round differently: 1e-12 is ~4500 ulps of 1.0 in float64). torch.cdist is no use here:
    # its matrix-product path loses ~1e-8 to cancellation, and by how much depends on the
    # CPU's kernels.
    both = torch.cat([d, -d])
    gap = (full[:, None, :] - both[None, :, :]).abs().amax(dim=2)
    assert (gap.min(dim=1).values < 1e-12).all()
    assert (gap.min(dim=0).values < 1e-12).all()
    # frequency 4 (recursive subdivision applied twice) would give 81, not 21
    assert geodesic_directions(4).shape == (81, 3)
    assert geodesic_directions(1).shape == (6, 3)


def test_directions_equal_isdf_set_up_to_sign():
    ours = geodesic_directions(2, dtype=torch.float64)
    ref = torch.tensor(_ISDF_DIRECTIONS, dtype=torch.float64)
    sim = (ours @ ref.T).abs()
    assert torch.allclose(sim.max(dim=1).values, torch.ones(21, dtype=torch.float64), atol=1e-6)
    assert sim.argmax(dim=1).unique().numel() == 21


def test_directions_deterministic_canonical_order():
    d = geodesic_directions(2, dtype=torch.float64)
    assert torch.equal(d, geodesic_directions(2, dtype=torch.float64))
    assert d[0].tolist() == [0.0, 0.0, 1.0]
    assert d[-1].tolist() == [1.0, 0.0, 0.0]
    z = d[:, 2]
    assert (z[:-1] >= z[1:] - 1e-12).all()
    assert (z >= 0).all()


def test_encoding_size_and_layout():
    enc = PositionalEncoder()
    assert enc.out_dim == 255 == 3 + 2 * 21 * 6
    x = torch.tensor([[0.1, -0.2, 0.3], [0.0, 0.0, 0.0]], dtype=torch.float64)
    out = enc(x)
    assert out.shape == (2, 255)
    assert torch.equal(out[:, :3], x)
    a = geodesic_directions(2, dtype=torch.float64)
    # sin block entry d * 6 + f is direction d at frequency 2**f; cos block follows
    d, f = 4, 3
    arg = (2.0**f) * float(a[d] @ x[0])
    assert math.isclose(float(out[0, 3 + d * 6 + f]), math.sin(arg), abs_tol=1e-12)
    assert math.isclose(float(out[0, 3 + 126 + d * 6 + f]), math.cos(arg), abs_tol=1e-12)
    assert torch.equal(out[1, 3:129], torch.zeros(126, dtype=torch.float64))
    assert torch.equal(out[1, 129:], torch.ones(126, dtype=torch.float64))


def test_encoding_batch_dims_scale_offset_and_no_state():
    enc = PositionalEncoder(PositionalEncoderConfig(scale=2.0, offset=(1.0, 0.0, 0.0)))
    x = torch.rand(4, 5, 3)
    out = enc(x)
    assert out.shape == (4, 5, 255)
    ref = PositionalEncoder()((x - torch.tensor([1.0, 0.0, 0.0])) * 2.0)
    assert torch.allclose(out, ref)
    assert len(enc.state_dict()) == 0
    no_input = PositionalEncoder(PositionalEncoderConfig(include_input=False))
    assert no_input.out_dim == 252
