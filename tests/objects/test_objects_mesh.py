"""ObjectMesh validation, accessors and vertex merging (hogan.objects.mesh)."""
import math

import numpy as np
import pytest
import torch

from hogan.objects import ObjectMesh, merge_vertices


def _tetra(**overrides):
    """Right tetrahedron with unit legs (outward winding), 4 separate UVs, 2x3 texture."""
    fields = dict(
        name="tetra",
        verts=torch.tensor([[0.0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]]),
        faces=torch.tensor([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]]),
        uvs=torch.tensor([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0], [0.5, 0.5]]),
        face_uvs=torch.tensor([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]]),
        texture=torch.arange(18, dtype=torch.float32).reshape(3, 2, 3) / 17.0,
    )
    fields.update(overrides)
    return ObjectMesh(**fields)


def test_valid_mesh_accessors():
    m = _tetra()
    assert m.num_faces == 4 and m.num_verts == 4 and m.texture_size == (2, 3)
    fuv = m.face_uv_coords()
    assert fuv.shape == (4, 3, 2)
    assert torch.equal(fuv[3], torch.tensor([[1.0, 0.0], [0.0, 1.0], [0.5, 0.5]]))
    assert torch.equal(m.face_vertex_coords()[1, 2], torch.tensor([0.0, 0.0, 1.0]))
    assert m.diameter == pytest.approx(math.sqrt(2.0), rel=1e-6)
    moved = m.to("cpu")
    assert moved is not m and torch.equal(moved.verts, m.verts) and moved.name == "tetra"


@pytest.mark.parametrize("field,value,err,words", [
    ("verts", torch.zeros(4, 3, dtype=torch.float64), TypeError, "verts"),
    ("verts", torch.zeros(4, 2), ValueError, "verts"),
    ("faces", torch.tensor([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 4]]), ValueError, "faces"),
    ("faces", torch.tensor([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 1, 3]]), ValueError, "degenerate"),
    ("faces", torch.tensor([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]], dtype=torch.int32), TypeError, "faces"),
    ("uvs", torch.tensor([[0.0, 0.0], [1.0, 0.0], [0.0, 1.5], [0.5, 0.5]]), ValueError, "[0, 1]"),
    ("face_uvs", torch.tensor([[0, 2, 1], [0, 1, 3], [0, 3, 2]]), ValueError, "face_uvs"),
    ("face_uvs", torch.tensor([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 9]]), ValueError, "face_uvs"),
    ("texture", torch.full((3, 2, 3), 1.5), ValueError, "texture"),
    ("texture", torch.zeros(4, 2, 3), ValueError, "texture"),
    ("name", "", ValueError, "name"),
])
def test_validation_errors(field, value, err, words):
    with pytest.raises(err, match=None) as info:
        _tetra(**{field: value})
    assert words in str(info.value)


def test_nonfinite_verts_rejected():
    v = torch.tensor([[0.0, 0, 0], [1, 0, 0], [0, float("nan"), 0], [0, 0, 1]])
    with pytest.raises(ValueError, match="non-finite"):
        _tetra(verts=v)


def test_uv_to_texture_pixel_convention():
    uv = torch.tensor([[0.0, 1.0], [1.0, 0.0], [0.5, 0.5], [0.25, 0.75]])
    xy = ObjectMesh.uv_to_texture_pixel(uv, height=8, width=4)
    # Origin bottom-left with v up -> x = u * W, y = (1 - v) * H (row 0 at the top).
    assert torch.allclose(xy, torch.tensor([[0.0, 0.0], [4.0, 8.0], [2.0, 4.0], [1.0, 2.0]]))


def test_sample_texture_at_texel_centres_returns_texels():
    tex = torch.rand(3, 5, 7, generator=torch.Generator().manual_seed(0))
    m = _tetra(texture=tex)
    ii, jj = torch.meshgrid(torch.arange(5), torch.arange(7), indexing="ij")
    uv = torch.stack([(jj + 0.5) / 7.0, 1.0 - (ii + 0.5) / 5.0], -1)
    got = m.sample_texture(uv)  # (5, 7, 3)
    assert torch.allclose(got, tex.permute(1, 2, 0), atol=1e-6)
    near = m.sample_texture(torch.tensor([[0.01, 0.99]]), mode="nearest")
    assert torch.allclose(near[0], tex[:, 0, 0])


def test_merge_vertices_hand_case():
    pos = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 0, 0], [0, 1, 1e-9], [5, 5, 5], [0, 0, 1]], float)
    faces = np.array([[0, 1, 2], [3, 4, 6], [1, 3, 6]])  # the last face collapses (1 == 3)
    verts, new_faces, kept = merge_vertices(pos, faces, tol=1e-6)
    assert kept.tolist() == [True, True, False]
    assert len(verts) == 4  # 3 and 4 merge into 1 and 2; vertex 5 is unused and dropped
    np.testing.assert_array_equal(verts, pos[[0, 1, 2, 6]])
    np.testing.assert_array_equal(new_faces, [[0, 1, 2], [1, 2, 3]])
