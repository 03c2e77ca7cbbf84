"""The vertex graph of a triangulation (`pbd_vs_fem.meshgraph`)."""

import numpy as np

from pbd_vs_fem.meshgraph import vertex_graph


def test_vertex_graph_of_two_triangles_by_hand():
    # 0-1-2 and 1-3-2: vertices 0 and 3 are not neighbours
    t = np.array([[0, 1], [1, 3], [2, 2]])
    ptr, ind = vertex_graph(t, 4, False)
    rows = [ind[ptr[v]:ptr[v + 1]].tolist() for v in range(4)]
    assert rows == [[1, 2], [0, 2, 3], [0, 1, 3], [1, 2]]
    ptr, ind = vertex_graph(t, 4, True)
    rows = [ind[ptr[v]:ptr[v + 1]].tolist() for v in range(4)]
    assert rows == [[0, 1, 2], [0, 1, 2, 3], [0, 1, 2, 3], [1, 2, 3]]
    assert ptr.dtype == np.int64 and ind.dtype == np.int32


def test_an_isolated_vertex_has_an_empty_row():
    ptr, ind = vertex_graph(np.array([[0], [1], [2]]), 5, False)
    assert np.diff(ptr).tolist() == [2, 2, 2, 0, 0]
