"""GridNodes.position / node_positions: the coordinates of a grid's cells read from their ids."""

from __future__ import annotations

import pytest

from hybrid_sched.model import GridNodes, Node, node_positions

ROWS = ("..#.", "#...", "...#")


def test_positions_equal_the_nodes_own_coordinates():
    nodes = GridNodes(ROWS)
    ids = [nd.id for nd in nodes]
    assert node_positions(nodes, ids) == [(nd.x, nd.y) for nd in nodes]
    assert node_positions(tuple(nodes), ids[::-1]) == [(nd.x, nd.y) for nd in reversed(list(nodes))]


@pytest.mark.parametrize("bad", ["r0c2", "r1c0", "r9c0", "r0c9", "x0c0", "r0", "rc1", "r-1c0", "r0c1c"])
def test_a_wall_or_an_id_outside_the_grid_is_not_a_node(bad):
    with pytest.raises(KeyError):
        GridNodes(ROWS).position(bad)


def test_a_plain_node_list_is_looked_up_by_id():
    nodes = (Node("A", 1.0, 2.0), Node("B", 3.0, 4.0))
    assert node_positions(nodes, ["B", "A"]) == [(3.0, 4.0), (1.0, 2.0)]
