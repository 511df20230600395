"""core.rig.landmark_placement: a rig's landmark vertices from detected points."""

from __future__ import annotations

import numpy as np
import pytest

from fpc.core.rig import landmark_placement as lp


def _grid_points() -> np.ndarray:
    """68 detected points 10 px apart; the outer eye corners 36 and 45 are 90 px apart."""
    points = np.stack([np.arange(68) % 10 * 10.0 + 100, np.arange(68) // 10 * 10.0 + 100], 1)
    points[36], points[45] = (100.0, 300.0), (190.0, 300.0)
    return points


def test_connected_components_label_each_piece_by_its_smallest_vertex():
    labels = lp.connected_components(np.array([[1, 2], [2, 0], [4, 3]]), 6)
    np.testing.assert_array_equal(labels, [0, 0, 0, 3, 3, 5])


def test_each_point_takes_the_front_vertex_under_it_not_one_behind_or_excluded():
    points = _grid_points()
    front = points + 0.5  # the skin, 0.5 px off each point
    behind = points + 0.1  # nearer in the image but 1 unit behind the skin (an eyeball)
    excluded = points.copy()  # exactly on the points, not a candidate (a lash)
    pixels = np.concatenate([front, behind, excluded])
    depth = np.concatenate([np.full(68, 10.0), np.full(68, 11.0), np.full(68, 9.0)])
    candidates = np.r_[np.ones(136, bool), np.zeros(68, bool)]
    placement = lp.choose_vertices(points, pixels, depth, candidates, depth_tolerance=0.2)
    np.testing.assert_array_equal(placement.vertices, np.arange(68))
    np.testing.assert_allclose(placement.residual, np.hypot(0.5, 0.5))
    assert placement.inter_ocular == pytest.approx(90.0)
    np.testing.assert_allclose(placement.relative_residual(), np.hypot(0.5, 0.5) / 90.0)
    # with a tolerance that reaches the layer behind, the nearer point there wins
    loose = lp.choose_vertices(points, pixels, depth, candidates, depth_tolerance=2.0)
    np.testing.assert_array_equal(loose.vertices, np.arange(68, 136))


def test_two_points_on_one_vertex_get_distinct_vertices_the_surer_first():
    points = _grid_points()
    points[62] = points[66] + (0.0, 0.3)  # closed inner lips: two points almost together
    pixels = np.concatenate([points, [points[66] + (0.0, 1.0)]])  # one spare vertex near
    pixels[62] = (500.0, 500.0)  # no vertex of its own under point 62
    depth = np.full(len(pixels), 10.0)
    placement = lp.choose_vertices(points, pixels, depth, np.ones(len(pixels), bool), 0.2)
    assert len(set(placement.vertices.tolist())) == 68
    assert placement.vertices[66] == 66  # exactly under it: it chooses first
    assert placement.vertices[62] == 68  # the spare vertex, 0.7 px from it
    assert placement.residual[62] == pytest.approx(0.7)


def test_the_skin_is_the_piece_under_the_nose_tip_and_every_open_piece():
    # pieces: 0 (vertices 0, 2, 3: a closed head), 1 (vertex 1, in front under the tip),
    # 5 (vertices 5, 6: an open lid), 7 (vertex 7: a closed eyeball)
    pixels = np.array(
        [[10.0, 10], [11, 10], [12, 10], [10, 11], [50, 50], [30, 30], [31, 30], [40, 40]]
    )
    depth = np.array([5.0, 3.0, 5.0, 5.0, 5.0, 5.0, 5.0, 5.0])
    facing = np.array([True, True, True, False, True, True, True, True])
    labels = np.array([0, 1, 0, 0, 4, 5, 5, 7])
    edges = np.array([[0, 2], [2, 3], [5, 6], [7, 7]])
    faces_per_edge = np.array([2, 2, 1, 2])  # only the lid has a border
    open_piece = lp.open_pieces(labels, edges, faces_per_edge)
    np.testing.assert_array_equal(open_piece, [0, 0, 0, 0, 0, 1, 1, 0])
    skin = lp.skin_candidates(pixels, depth, facing, labels, open_piece, np.array([10.0, 10.0]))
    np.testing.assert_array_equal(skin, [0, 1, 0, 0, 0, 1, 1, 0])
    # the front-most vertex near the tip decides: vertex 1 hides vertex 0 behind it
    depth[1] = 9.0
    skin = lp.skin_candidates(pixels, depth, facing, labels, open_piece, np.array([10.0, 10.0]))
    np.testing.assert_array_equal(skin, [1, 0, 1, 0, 0, 1, 1, 0])
    with pytest.raises(lp.PlacementError, match="faces the camera"):
        lp.skin_candidates(pixels, depth, np.zeros(8, bool), labels, open_piece, pixels[0])


def test_too_few_vertices_or_bad_points_are_refused():
    points = _grid_points()
    pixels = points[:60]
    with pytest.raises(lp.PlacementError, match="only 60 vertices"):
        lp.choose_vertices(points, pixels, np.ones(60), np.ones(60, bool), 0.1)
    bad = points.copy()
    bad[3] = np.nan
    with pytest.raises(lp.PlacementError, match="68 finite"):
        lp.choose_vertices(bad, points, np.ones(68), np.ones(68, bool), 0.1)


def test_each_point_can_have_its_own_depth_tolerance():
    points = _grid_points()
    pixels = np.concatenate([points + 0.5, points + 0.1])  # the skin, and a layer behind
    depth = np.concatenate([np.full(68, 10.0), np.full(68, 11.0)])
    tolerance = np.full(68, 0.2)
    tolerance[60:68] = 2.0  # the inner lips see behind the front
    placement = lp.choose_vertices(points, pixels, depth, np.ones(136, bool), tolerance)
    np.testing.assert_array_equal(placement.vertices[:60], np.arange(60))
    np.testing.assert_array_equal(placement.vertices[60:], np.arange(128, 136))
