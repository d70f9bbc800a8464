"""The point-triangle kernel (converter.geometry) against hand-computed cases."""

from __future__ import annotations

import numpy as np
import pytest

from converter.geometry import closest_point_on_triangles

A, B, C = np.array([0.0, 0, 0]), np.array([2.0, 0, 0]), np.array([0.0, 2, 0])


@pytest.mark.parametrize(
    ("p", "expected"),
    [
        ([0.5, 0.5, 3.0], [0.5, 0.5, 0.0]),  # above the interior: the foot of the perpendicular
        ([-1.0, -1.0, 0.5], [0.0, 0.0, 0.0]),  # beyond vertex a
        ([3.0, -0.5, 0.0], [2.0, 0.0, 0.0]),  # beyond vertex b
        ([1.0, -2.0, 1.0], [1.0, 0.0, 0.0]),  # beyond edge ab
        ([-3.0, 1.5, 0.0], [0.0, 1.5, 0.0]),  # beyond edge ca
        ([2.0, 2.0, -1.0], [1.0, 1.0, 0.0]),  # beyond edge bc (the hypotenuse)
        ([0.0, 5.0, 0.0], [0.0, 2.0, 0.0]),  # beyond vertex c
    ],
)
def test_closest_point_regions(p, expected) -> None:
    q = closest_point_on_triangles(np.array(p), A, B, C)
    assert np.allclose(q, expected, atol=1e-15)


def test_degenerate_triangle_is_a_segment() -> None:
    # collinear corners: the closest point of the segment [0, 2] on the x axis
    q = closest_point_on_triangles(np.array([[1.5, 1.0, 0.0], [-1.0, 0.0, 0.0]]), A, B, np.array([1.0, 0, 0]))
    assert np.allclose(q, [[1.5, 0, 0], [0, 0, 0]])


def test_broadcast_shapes() -> None:
    p = np.zeros((4, 1, 3)) + [0.5, 0.5, 1.0]
    tri = np.stack([A, B, C])[None, None].repeat(5, axis=1)  # (1, 5, 3, 3)
    q = closest_point_on_triangles(p, tri[:, :, 0], tri[:, :, 1], tri[:, :, 2])
    assert q.shape == (4, 5, 3) and np.allclose(q, [0.5, 0.5, 0.0])
