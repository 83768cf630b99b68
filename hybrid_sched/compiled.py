"""The compiled instance: shortest travel distances between the nodes that matter.

Solvers and the evaluator never look at the map again: they read the
distance matrix between *key nodes* (every AGV start, pickup and delivery),
computed once with ``scipy.sparse.csgraph.dijkstra`` (euclidean maps: the
straight-line distances). Node paths for solution files come from networkx A*
with an admissible heuristic, cached per pair.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np

from hybrid_sched.errors import InvalidInstanceError
from hybrid_sched.instance import TIME_UNIT_SECONDS, Instance


def _readonly(a: np.ndarray) -> np.ndarray:
    a.setflags(write=False)
    return a


@dataclass(frozen=True, eq=False)
class CompiledInstance:
    """An :class:`Instance` with its key-node distance matrix and task arrays.

    Attributes
    ----------
    instance
        The instance it was compiled from.
    key_nodes
        Node ids of the key nodes; ``dist[i, j]`` is the shortest path length
        from ``key_nodes[i]`` to ``key_nodes[j]``.
    agv_start, pickup, delivery
        Key-node index of every AGV start, task pickup and task delivery.
    """

    instance: Instance
    key_nodes: tuple[str, ...]
    dist: np.ndarray
    agv_start: np.ndarray
    pickup: np.ndarray
    delivery: np.ndarray
    _paths: dict = field(default_factory=dict, repr=False)

    # -- per-AGV and per-task arrays (read-only) ------------------------------
    @cached_property
    def speed(self) -> np.ndarray:
        return _readonly(np.array([a.speed for a in self.instance.agvs], dtype=float))

    @cached_property
    def available_at(self) -> np.ndarray:
        return _readonly(np.array([a.available_at for a in self.instance.agvs], dtype=float))

    @cached_property
    def max_distance(self) -> np.ndarray:
        """Range of every AGV, ``inf`` where unlimited."""
        return _readonly(np.array([math.inf if a.max_distance is None else a.max_distance
                                   for a in self.instance.agvs], dtype=float))

    @cached_property
    def release(self) -> np.ndarray:
        return _readonly(np.array([t.release for t in self.instance.tasks], dtype=float))

    @cached_property
    def due(self) -> np.ndarray:
        """Due time of every task, ``inf`` where it has none."""
        return _readonly(np.array([math.inf if t.due is None else t.due for t in self.instance.tasks], dtype=float))

    @cached_property
    def pickup_service(self) -> np.ndarray:
        return _readonly(np.array([t.pickup_service for t in self.instance.tasks], dtype=float))

    @cached_property
    def delivery_service(self) -> np.ndarray:
        return _readonly(np.array([t.delivery_service for t in self.instance.tasks], dtype=float))

    @cached_property
    def weight(self) -> np.ndarray:
        return _readonly(np.array([t.weight for t in self.instance.tasks], dtype=float))

    @cached_property
    def loaded_dist(self) -> np.ndarray:
        """Length of every task's loaded leg, pickup to delivery."""
        return _readonly(self.dist[self.pickup, self.delivery].copy())

    @cached_property
    def fast(self) -> "_FastData":
        """Plain-Python copies of the arrays, for the evaluator's scalar loop."""
        inst = self.instance
        return _FastData(
            dist=self.dist.tolist(),
            pickup=self.pickup.tolist(),
            delivery=self.delivery.tolist(),
            release=[t.release for t in inst.tasks],
            pickup_service=[t.pickup_service for t in inst.tasks],
            delivery_service=[t.delivery_service for t in inst.tasks],
            speed=[a.speed for a in inst.agvs],
        )

    @property
    def num_agvs(self) -> int:
        return len(self.instance.agvs)

    @property
    def num_tasks(self) -> int:
        return len(self.instance.tasks)

    @property
    def seconds_per_time_unit(self) -> float:
        return TIME_UNIT_SECONDS[self.instance.time_unit]

    # -- node paths -------------------------------------------------------------
    @cached_property
    def _graph(self):
        import networkx as nx

        mp = self.instance.map
        g = nx.DiGraph()
        pos = {n.id: (n.x, n.y) for n in mp.nodes}
        for n in mp.nodes:
            g.add_node(n.id)
        for u, v, length in _edge_list(self.instance):
            if not g.has_edge(u, v) or g[u][v]["length"] > length:
                g.add_edge(u, v, length=length)
        # Admissible heuristic: Euclidean distance times the smallest ratio of
        # edge length to straight-line distance (1 on grids).
        ratio = math.inf
        for u, v, d in g.edges(data=True):
            e = math.dist(pos[u], pos[v])
            if e > 0:
                ratio = min(ratio, d["length"] / e)
        ratio = 0.0 if not math.isfinite(ratio) else min(ratio, 1.0) if mp.kind == "grid" else ratio
        return g, pos, ratio

    def path(self, source: str, target: str) -> list[str]:
        """A shortest node path from ``source`` to ``target`` (A*, cached)."""
        key = (source, target)
        cached = self._paths.get(key)
        if cached is not None:
            return cached
        if self.instance.map.kind == "euclidean" or source == target:
            result = [source] if source == target else [source, target]
        else:
            import networkx as nx

            g, pos, ratio = self._graph
            tx, ty = pos[target]
            if self.instance.map.kind == "grid":

                def h(u: str, _v: str) -> float:  # Manhattan: exact lower bound on a 4-connected grid
                    ux, uy = pos[u]
                    return abs(ux - tx) + abs(uy - ty)
            else:

                def h(u: str, _v: str) -> float:
                    ux, uy = pos[u]
                    return ratio * math.hypot(ux - tx, uy - ty)

            result = nx.astar_path(g, source, target, heuristic=h, weight="length")
        self._paths[key] = result
        return result

    def leg_path(self, source: str, pickup: str, delivery: str) -> list[str]:
        """Empty leg then loaded leg, joined at the pickup node (spec section 5)."""
        if self.instance.map.kind == "euclidean":
            return [source, pickup, delivery]
        return self.path(source, pickup) + self.path(pickup, delivery)[1:]


@dataclass(frozen=True)
class _FastData:
    dist: list
    pickup: list
    delivery: list
    release: list
    pickup_service: list
    delivery_service: list
    speed: list


def _edge_list(inst: Instance) -> list[tuple[str, str, float]]:
    """Directed edges ``(u, v, length)`` of a graph or grid map."""
    mp = inst.map
    out: list[tuple[str, str, float]] = []
    if mp.kind == "grid":
        rows = mp.grid or ()
        h, w = len(rows), len(rows[0])
        for r in range(h):
            for c in range(w):
                if rows[r][c] != ".":
                    continue
                for dr, dc in ((0, 1), (1, 0)):
                    rr, cc = r + dr, c + dc
                    if rr < h and cc < w and rows[rr][cc] == ".":
                        out.append((f"r{r}c{c}", f"r{rr}c{cc}", 1.0))
                        out.append((f"r{rr}c{cc}", f"r{r}c{c}", 1.0))
        return out
    pos = {n.id: (n.x, n.y) for n in mp.nodes}
    for e in mp.edges:
        length = e.length if e.length is not None else math.dist(pos[e.source], pos[e.target])
        out.append((e.source, e.target, length))
        if e.bidirectional:
            out.append((e.target, e.source, length))
    return out


def _key_distances(inst: Instance, key_nodes: list[str]) -> np.ndarray:
    mp = inst.map
    if mp.kind == "euclidean":
        pos = {n.id: (n.x, n.y) for n in mp.nodes}
        xy = np.array([pos[k] for k in key_nodes], dtype=float)
        diff = xy[:, None, :] - xy[None, :, :]
        return np.sqrt((diff**2).sum(axis=2))
    from scipy.sparse import csr_matrix
    from scipy.sparse.csgraph import dijkstra

    if mp.kind == "grid":
        rows = mp.grid or ()
        h, w = len(rows), len(rows[0])
        free = np.array([[ch == "." for ch in row] for row in rows], dtype=bool)
        idx = np.arange(h * w).reshape(h, w)
        us, vs = [], []
        right = free[:, :-1] & free[:, 1:]
        us.append(idx[:, :-1][right]); vs.append(idx[:, 1:][right])
        down = free[:-1, :] & free[1:, :]
        us.append(idx[:-1, :][down]); vs.append(idx[1:, :][down])
        u = np.concatenate(us + vs)
        v = np.concatenate(vs + us)
        graph = csr_matrix((np.ones(len(u)), (u, v)), shape=(h * w, h * w))
        index = {}
        for k in key_nodes:
            r, c = k[1:].split("c")
            index[k] = int(r) * w + int(c)
    else:
        index = {n.id: i for i, n in enumerate(mp.nodes)}
        best: dict[tuple[int, int], float] = {}
        for a, b, length in _edge_list(inst):
            key = (index[a], index[b])
            if a != b and (key not in best or best[key] > length):
                best[key] = length  # parallel edges: the shortest one counts
        n = len(mp.nodes)
        if best:
            u, v = zip(*best.keys())
            data = list(best.values())
            graph = csr_matrix((np.array(data), (np.array(u), np.array(v))), shape=(n, n))
        else:
            graph = csr_matrix((n, n))
    src = np.array([index[k] for k in key_nodes])
    full = dijkstra(graph, directed=True, indices=src)
    return full[:, src]


def compile_instance(inst: Instance, source: str | None = None) -> CompiledInstance:
    """Compute the key-node distance matrix and check reachability (spec section 2).

    Raises
    ------
    InvalidInstanceError
        When a pair of starts, pickups and deliveries is not mutually reachable.
    """
    key_nodes: list[str] = []
    index: dict[str, int] = {}

    def key(node: str) -> int:
        if node not in index:
            index[node] = len(key_nodes)
            key_nodes.append(node)
        return index[node]

    agv_start = np.array([key(a.start) for a in inst.agvs], dtype=np.int64)
    pickup = np.array([key(t.pickup) for t in inst.tasks], dtype=np.int64)
    delivery = np.array([key(t.delivery) for t in inst.tasks], dtype=np.int64)
    dist = _key_distances(inst, key_nodes)
    bad = np.argwhere(~np.isfinite(dist))
    if len(bad):
        i, j = bad[0]
        where = {}
        for ai, a in enumerate(inst.agvs):
            where.setdefault(a.start, f"agvs[{ai}].start")
        for ti, t in enumerate(inst.tasks):
            where.setdefault(t.pickup, f"tasks[{ti}].pickup")
            where.setdefault(t.delivery, f"tasks[{ti}].delivery")
        a, b = key_nodes[i], key_nodes[j]
        raise InvalidInstanceError(
            f"map: node {b!r} ({where[b]}) is unreachable from node {a!r} ({where[a]}); "
            "all starts, pickups and deliveries must be mutually reachable",
            source,
        )
    dist = np.ascontiguousarray(dist, dtype=float)
    return CompiledInstance(
        instance=inst,
        key_nodes=tuple(key_nodes),
        dist=_readonly(dist),
        agv_start=_readonly(agv_start),
        pickup=_readonly(pickup),
        delivery=_readonly(delivery),
    )
