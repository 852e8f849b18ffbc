"""Camera helpers: projection, OpenGL -> OpenCV, intrinsics under crop + resize."""
import cv2
import numpy as np
import pytest
import torch

from hogan.render import (crop_affine, crop_intrinsics, opengl_to_opencv_points, opengl_to_opencv_pose,
                          project, rasterize, square_box)

K = torch.tensor([[600.0, 0.0, 320.0], [0.0, 610.0, 240.0], [0.0, 0.0, 1.0]])


def test_project_known_values():
    pts = torch.tensor([[[0.0, 0.0, 2.0], [0.1, -0.2, 0.5]]])
    out = project(pts, K)
    # On the optical axis: the OpenCV principal point (320, 240) is the centre of pixel (240, 320),
    # i.e. (320.5, 240.5) in the rasterizer convention.
    torch.testing.assert_close(out[0, 0], torch.tensor([320.5, 240.5, 2.0]))
    torch.testing.assert_close(out[0, 1], torch.tensor([600 * 0.2 + 320.5, 610 * -0.4 + 240.5, 0.5]))


def test_projected_point_is_rasterized_in_the_expected_pixel():
    # A small triangle around a 3D point: the covered pixel is the one OpenCV names (u, v).
    c = torch.tensor([0.05, -18.0 / 610.0, 1.0], dtype=torch.float64)
    u, v = 600 * 0.05 + 320, -18.0 + 240  # OpenCV pixel coordinates (centre at integers): 350, 222
    # Offsets of about +-0.4 px around c: the triangle covers exactly one pixel centre.
    tri = c + torch.tensor([[-0.4 / 600, -0.4 / 610, 0.0], [0.45 / 600, -0.4 / 610, 0.0], [-0.4 / 600, 0.45 / 610, 0.0]],
                           dtype=torch.float64)
    frag = rasterize(project(tri[None], K.double()), torch.tensor([[0, 1, 2]]), (480, 640))
    ii, jj = torch.nonzero(frag.mask[0], as_tuple=True)
    assert ii.numel() == 1 and (ii.item(), jj.item()) == (round(v), round(u))


def test_opengl_to_opencv():
    np.testing.assert_allclose(opengl_to_opencv_points(np.array([0.1, 0.2, -0.5])), [0.1, -0.2, 0.5])
    torch.testing.assert_close(opengl_to_opencv_points(torch.tensor([[0.1, 0.2, -0.5]])),
                               torch.tensor([[0.1, -0.2, 0.5]]))
    r = cv2.Rodrigues(np.array([0.3, -0.2, 0.5]))[0]
    t = np.array([0.1, 0.2, -0.5])
    r2, t2 = opengl_to_opencv_pose(r, t)
    x = np.array([0.01, 0.02, 0.03])
    np.testing.assert_allclose(r2 @ x + t2, opengl_to_opencv_points(r @ x + t))
    assert np.isclose(np.linalg.det(r2), 1.0)


@pytest.mark.parametrize("box", [(100.0, 50.0, 200.0, 200.0), (-20.5, 300.25, 150.0, 150.0), (10.0, 20.0, 300.0, 150.0)])
def test_crop_intrinsics_agree_with_crop_affine(box):
    pts = torch.tensor([[0.05, -0.03, 0.9], [-0.1, 0.08, 1.3], [0.0, 0.0, 1.0]])
    pts = pts.double()
    uv = (pts @ K.double().T)[:, :2] / pts[:, 2:]  # OpenCV pixel coordinates in the full image
    A = crop_affine(box, (128, 96))
    mapped = uv.double().numpy() @ A[:, :2].T + A[:, 2]
    K2 = crop_intrinsics(K.double(), box, (128, 96))
    uv2 = (pts @ K2.T)[:, :2] / pts[:, 2:]
    np.testing.assert_allclose(uv2.numpy(), mapped, atol=1e-9)
    # The crop box's top-left corner (continuous coordinate (x0, y0)) maps to the output's (0, 0),
    # i.e. OpenCV coordinate (-0.5, -0.5).
    corner = np.array([box[0] - 0.5, box[1] - 0.5])
    np.testing.assert_allclose(A[:, :2] @ corner + A[:, 2], [-0.5, -0.5], atol=1e-9)


def test_crop_affine_moves_a_dot_where_crop_intrinsics_predict():
    img = np.zeros((480, 640, 3), np.uint8)
    pt = torch.tensor([[0.04, 0.02, 0.8]])
    u, v = ((pt @ K.T)[0, :2] / pt[0, 2]).tolist()
    cv2.circle(img, (int(round(u)), int(round(v))), 3, (255, 255, 255), -1)
    box = square_box(np.array([[u - 40, v - 30], [u + 50, v + 20]]), scale=1.2)
    crop = cv2.warpAffine(img, crop_affine(box, 64), (64, 64), flags=cv2.INTER_LINEAR)
    K2 = crop_intrinsics(K, box, 64)
    p = project(pt[None], K2)[0, 0]
    i, j = int(p[1]), int(p[0])  # rasterizer convention: pixel (i, j) spans [j, j+1) x [i, i+1)
    assert crop[i, j].max() > 200
    assert crop[:max(i - 3, 0)].max() < 50  # and nothing bright far above it


def test_square_box():
    x0, y0, w, h = square_box(np.array([[10.0, 20.0], [30.0, 60.0]]), scale=1.0)
    assert (w, h) == (40.0, 40.0) and (x0, y0) == (0.0, 20.0)
    with pytest.raises(ValueError):
        square_box(np.full((2, 2), np.nan))


def test_project_checks_shapes():
    with pytest.raises(ValueError, match="points"):
        project(torch.rand(4, 3), K)
    with pytest.raises(ValueError, match="K"):
        project(torch.rand(2, 4, 3), torch.rand(3, 3, 3))
