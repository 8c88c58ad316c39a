"""The figures' geometry: an explored edge drawn along the path its primitive walks."""

import numpy as np

from nao_plan.plotting import ARC_POINTS, edge_paths


def test_an_edge_is_the_arc_its_curve_walks_and_a_side_step_is_straight():
    v, w = 0.3, 0.6  # a left curve of radius 0.5 m for 1 s, from (1, 2) facing 0.4 rad
    x0, y0, th0 = 1.0, 2.0, 0.4

    def unicycle(t):
        return np.array([x0 + v / w * (np.sin(th0 + w * t) - np.sin(th0)),
                         y0 + v / w * (np.cos(th0) - np.cos(th0 + w * t))])

    side = np.array([x0 - 0.2 * np.sin(th0), y0 + 0.2 * np.cos(th0)])  # a step to the left
    paths = edge_paths(np.array([[x0, y0, th0], [x0, y0, th0]]), np.stack([unicycle(1.0), side]))
    assert paths.shape == (2, ARC_POINTS, 2)
    np.testing.assert_allclose(paths[0], [unicycle(t) for t in np.linspace(0, 1, ARC_POINTS)], atol=1e-9)
    np.testing.assert_allclose(paths[1], np.linspace([x0, y0], side, ARC_POINTS), atol=1e-9)
