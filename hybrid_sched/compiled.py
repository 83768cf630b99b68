"""The compiled instance: travel distances between the nodes that matter, made as needed.

Solvers and the evaluator never look at the map again: they read the
distances between *key nodes* (every AGV start, pickup and delivery) through
``ci.dist``, a :class:`KeyDistances` indexed like a read-only (K, K) numpy
array (``ci.dist[i, j]``, ``ci.dist[I, J]`` with broadcasting, ``np.ix_``).

Nothing is computed when an instance is compiled. Euclidean distances are
computed on demand from the coordinates. Graph and grid distances come in
*rows*: one shortest-path search from a key node over the sparse map
(``scipy.sparse.csgraph``: breadth-first on unit-length maps such as grids,
Dijkstra otherwise; small maps in plain Python, see :data:`PLAIN_BFS_MAX_WORK` and
:data:`PLAIN_GRAPH_MAX_WORK`), of which only the K key columns are kept; a row is made
the first time it is read and cached up to :data:`ROW_CACHE_BYTES`. On an
undirected map a row also serves as a column. No matrix over all map nodes is
ever built, and a full (K, K) matrix only by ``np.asarray(ci.dist)``; a solver
that wants one asks :meth:`KeyDistances.dense_seconds` first. When
``ci.dist.deadline`` (a ``time.monotonic()`` value) has passed, reading a row
not yet made raises :class:`DistanceDeadline` instead of searching.

Reachability (spec section 2: starts, pickups and deliveries mutually
reachable) is checked at compile time with one or two breadth-first
searches and the strong components, without distances. Node paths for
solution files come from one search with predecessors per leg.
"""

from __future__ import annotations

import heapq
import itertools
import math
import re
import time
from dataclasses import dataclass, field
from functools import cached_property
from typing import Any

import numpy as np

from hybrid_sched.errors import HybridSchedError, InvalidInstanceError
from hybrid_sched.model import TIME_UNIT_SECONDS, Instance

_GRID_ID = re.compile(r"r(0|[1-9][0-9]*)c(0|[1-9][0-9]*)\Z")
_GRID_PATH = re.compile(r"r(?:0|[1-9][0-9]*)c(?:0|[1-9][0-9]*)(?: r(?:0|[1-9][0-9]*)c(?:0|[1-9][0-9]*))*")
_DIGITS = re.compile(r"[0-9]+")
ROW_CACHE_BYTES = 1 << 30
"""Most bytes of distance rows kept (1 GiB); older rows are dropped and made again if read again."""
FAST_DENSE_KEYS = 1024
"""Up to this many key nodes the evaluator reads plain nested lists (a dense matrix); above, rows as needed."""
SECONDS_PER_NODE_BFS = 1.0e-7
"""Estimated CPU seconds per map node of one breadth-first row (scipy, quiet machine: 12 ms on 150k nodes)."""
SECONDS_PER_NODE_DIJKSTRA = 4.0e-7
"""Estimated CPU seconds per map node of one Dijkstra row (scipy: 37 ms on 100k nodes)."""
PLAIN_BFS_MAX_WORK = 20_000
"""Grids whose cells times key nodes (at most AGVs + 2 tasks) are at most this are searched in plain
Python, without scipy: importing ``scipy.sparse.csgraph`` takes 0.2 s on a quiet 2-core machine and
0.4-0.9 s on a loaded one, more than every search of such a grid (a 20 x 20 grid with 28 key nodes:
2 ms for all rows); ``solve --time-limit`` counts it. Measured on the loaded machine: all 47 rows of a
2,400-cell grid took 0.56 s in Python, 0.08 s with scipy once imported."""
PLAIN_GRID_MAX_WORK = 300_000
"""Grids above :data:`PLAIN_BFS_MAX_WORK` whose cells times key nodes are at most this (the grids of 50-task
instances: 30 x 60 to 40 x 60 cells, about 110 key nodes) are searched without scipy too: every key row at
once by a bit-parallel breadth-first search in numpy (bit ``k`` of a cell's word: key ``k`` has reached it;
4-6 ms for all rows of a 2,400-cell grid at load 2.7, as fast as scipy's searches once imported), and node paths
by plain breadth-first searches that stop at their target (0.2 ms each at load 3; a solution file of 50 tasks
takes about 100), against 0.2 s (quiet) to 1.3 s (loaded) for importing ``scipy.sparse.csgraph``."""
PLAIN_GRAPH_MAX_WORK = 60_000
"""Graph maps whose (nodes + edges) times key nodes are at most this are searched in plain Python too
(breadth-first, or Dijkstra with a binary heap), without scipy: every row of a small-suite graph (20-30 nodes,
40-60 edges, 11-16 key nodes) took 0.6 ms at load 3.4, against 0.2-0.3 s for the import. The
distances are scipy's (each is the least of ``dist[u] + length`` over the arcs into the node, summed in
the same order); a search for a node path whose shortest paths tie somewhere is left to scipy, whose
Fibonacci heap decides which predecessor a tie keeps."""


class DistanceDeadline(HybridSchedError):
    """A distance row was needed after :attr:`KeyDistances.deadline`; the caller reports ``unknown``."""


def _readonly(a: np.ndarray) -> np.ndarray:
    a.setflags(write=False)
    return a


# --- the sparse map ------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class MapGraph:
    """A graph or grid map as a sparse adjacency matrix (shortest parallel edge kept).

    Grid cell ``r{r}c{c}`` is node ``r * width + c`` (blocked cells are isolated
    nodes); graph node ``i`` is ``map.nodes[i]``.
    """

    _csr: Any
    unit: bool
    symmetric: bool
    width: int = 0
    ids: tuple[str, ...] | None = None
    _index: dict[str, int] | None = None
    free: np.ndarray | None = None  # grids: free-cell mask, row-major
    _edges: dict = field(default_factory=dict, repr=False)  # graphs: (u, v) -> length, made when first asked
    _neighbours: list | None = None  # small maps: each node's out-neighbours, ascending (plain searches)
    _lengths: list | None = None  # small weighted graphs: the arc lengths, parallel to _neighbours
    _arcs: tuple | None = None  # small graphs: the arcs (u, v, length) of the CSR matrix, as arrays
    bit_rows: bool = False  # mid-size grids: key rows by the bit-parallel search (see PLAIN_GRID_MAX_WORK)

    @property
    def csr(self):
        """The adjacency as a ``scipy.sparse`` CSR matrix (a small map's is made when first asked)."""
        if self._csr is None:
            if self.free is not None:
                object.__setattr__(self, "_csr", _grid_csr(self.free.reshape(-1, self.width)))
            else:
                from scipy.sparse import csr_matrix

                u, v, w = self._arcs
                n = len(self._neighbours)
                object.__setattr__(self, "_csr", csr_matrix((w, (u, v)), shape=(n, n)))
        return self._csr

    @property
    def plain(self) -> bool:
        """Whether searches run in plain Python (a small map), without scipy."""
        return self._neighbours is not None

    @property
    def num_nodes(self) -> int:
        if self._neighbours is not None:
            return len(self._neighbours)
        return int(self._csr.shape[0])

    def index(self, node: str) -> int:
        if self._index is not None:
            return self._index[node]
        r, c = node[1:].split("c")
        return int(r) * self.width + int(c)

    def node_id(self, i: int) -> str:
        if self.ids is not None:
            return self.ids[i]
        r, c = divmod(int(i), self.width)
        return f"r{r}c{c}"

    def edge_length(self, u: str, v: str) -> float | None:
        """Length of the (shortest) edge ``u -> v``, None when there is none (constant time)."""
        if self.free is not None:  # a grid: two free 4-neighbour cells
            try:
                (ru, cu), (rv, cv) = (tuple(map(int, x[1:].split("c"))) for x in (u, v))
            except ValueError:
                return None
            w, n = self.width, self.num_nodes
            if not (0 <= cu < w and 0 <= cv < w and 0 <= ru * w + cu < n and 0 <= rv * w + cv < n):
                return None
            if abs(ru - rv) + abs(cu - cv) != 1 or not (self.free[ru * w + cu] and self.free[rv * w + cv]):
                return None
            return 1.0
        if not self._edges:
            if self._arcs is not None:
                au, av, aw = self._arcs
                self._edges.update(zip(zip(au.tolist(), av.tolist()), aw.tolist()))
            else:
                coo = self.csr.tocoo()
                self._edges.update(zip(zip(coo.row.tolist(), coo.col.tolist()), coo.data.tolist()))
        index = self._index or {}
        iu, iv = index.get(u), index.get(v)
        return None if iu is None or iv is None else self._edges.get((iu, iv))

    def path_length(self, path: list[str]) -> tuple[float, tuple[str, str] | None]:
        """Length of a node path, and its first step that is no edge of the map (None when all are).

        A step from a node to itself counts 0 (the format allows a repeated node). On grids the
        check is vectorised (a 2,000-task solution on a 200,000-cell grid has about a million steps).
        """
        if self.free is None:
            total = 0.0
            for u, v in itertools.pairwise(path):
                if u == v:
                    continue
                step = self.edge_length(u, v)
                if step is None:
                    return total, (u, v)
                total += step
            return total, None
        w, n = self.width, self.num_nodes
        joined = " ".join(path)
        if path and _GRID_PATH.fullmatch(joined):  # every id well formed: parse them in one go
            rc = np.array(list(map(int, _DIGITS.findall(joined))), dtype=np.int64).reshape(-1, 2)
            r, c = rc[:, 0], rc[:, 1]
            idx = np.where((c < w) & (r * w + c < n), r * w + c, -1)
        else:
            idx = np.full(len(path), -1, dtype=np.int64)
            for k, x in enumerate(path):
                m = _GRID_ID.match(x)
                if m is not None:
                    rr, cc = int(m.group(1)), int(m.group(2))
                    if cc < w and rr * w + cc < n:
                        idx[k] = rr * w + cc
        valid = idx >= 0
        valid[valid] = self.free[idx[valid]]
        r, c = np.divmod(idx, w)
        unit = (np.abs(np.diff(r)) + np.abs(np.diff(c))) == 1
        same = np.array([u == v for u, v in itertools.pairwise(path)], dtype=bool)
        edge = valid[:-1] & valid[1:] & unit
        bad = np.flatnonzero(~(same | edge))
        if len(bad):
            k = int(bad[0])
            return float(np.count_nonzero(edge[:k])), (path[k], path[k + 1])
        return float(np.count_nonzero(edge & ~same)), None

    def _plain_bfs(self, source: int) -> tuple[np.ndarray, np.ndarray]:
        """Breadth-first ``(order, pred)`` as scipy's ``breadth_first_order`` gives them (neighbours ascending)."""
        nbrs = self._neighbours
        pred = [-9999] * len(nbrs)
        order = [source]
        seen = bytearray(len(nbrs))
        seen[source] = 1
        for u in order:  # the list grows while it is read: a queue
            for v in nbrs[u]:
                if not seen[v]:
                    seen[v] = 1
                    pred[v] = u
                    order.append(v)
        return np.array(order, dtype=np.int32), np.array(pred, dtype=np.int32)

    def plain_path(self, source: int, target: int) -> list[int]:
        """The node path ``source -> target`` of :meth:`_plain_bfs` (a unit map), searching only until the
        target is found: a node's predecessor is fixed when it is found, so the chain is the full search's."""
        nbrs = self._neighbours
        pred = [-1] * len(nbrs)
        pred[source] = source
        queue = [source]
        if source != target:
            for u in queue:  # the list grows while it is read: a queue
                for v in nbrs[u]:
                    if pred[v] < 0:
                        pred[v] = u
                        queue.append(v)
                if pred[target] >= 0:
                    break
        if pred[target] < 0:
            raise ValueError(f"node {self.node_id(target)!r} is unreachable from {self.node_id(source)!r}")
        nodes = [target]
        while nodes[-1] != source:
            nodes.append(pred[nodes[-1]])
        return nodes[::-1]

    def _plain_dijkstra(self, source: int) -> tuple[list[float], list[int], bool]:
        """Dijkstra from ``source``: distances, predecessors (-9999: none) and whether any shortest path ties.

        A predecessor is the first node found at the node's distance; ``tied`` says that some other arc
        reaches a node at exactly its distance (then scipy, whose heap orders ties its own way, may keep
        another predecessor; the distances are the same either way).
        """
        nbrs, lens = self._neighbours, self._lengths
        n = len(nbrs)
        dist = [math.inf] * n
        pred = [-9999] * n
        tie = bytearray(n)
        done = bytearray(n)
        dist[source] = 0.0
        heap = [(0.0, source)]
        while heap:
            d, u = heapq.heappop(heap)
            if done[u]:
                continue
            done[u] = 1
            for v, length in zip(nbrs[u], lens[u]):
                nd = d + length
                dv = dist[v]
                if nd < dv:
                    dist[v] = nd
                    pred[v] = u
                    tie[v] = 0
                    heapq.heappush(heap, (nd, v))
                elif nd == dv:
                    tie[v] = 1
        return dist, pred, any(tie)

    def search(self, source: int, predecessors: bool = False):
        """One search from ``source``: ``(order, pred)`` on unit maps, ``(dist, pred)`` otherwise (``dist``
        alone without ``predecessors``), as scipy's ``breadth_first_order`` and ``dijkstra`` give them."""
        if self._neighbours is not None:
            if self.unit:
                return self._plain_bfs(int(source))
            dist, pred, tied = self._plain_dijkstra(int(source))
            if not predecessors:
                return np.array(dist)
            if not tied:
                return np.array(dist), np.array(pred, dtype=np.int32)
        from scipy.sparse.csgraph import breadth_first_order, dijkstra

        if self.unit:
            return breadth_first_order(self.csr, int(source), directed=True, return_predecessors=True)
        return dijkstra(self.csr, directed=True, indices=int(source), return_predecessors=predecessors)

    def reached(self, source: int) -> np.ndarray:
        """Boolean mask of the nodes reachable from ``source``."""
        mask = np.zeros(self.num_nodes, dtype=bool)
        if self._neighbours is not None:
            mask[self._plain_bfs(int(source))[0]] = True  # the order of a breadth-first search, lengths aside
            return mask
        from scipy.sparse.csgraph import breadth_first_order

        mask[breadth_first_order(self.csr, int(source), directed=True, return_predecessors=False)] = True
        return mask


_ALL_BITS = np.uint64(0xFFFF_FFFF_FFFF_FFFF)


def _grid_key_rows(g: MapGraph, cols: np.ndarray, sources: np.ndarray) -> np.ndarray:
    """Hop counts ``(len(sources), K)`` from the key nodes ``sources`` to every key node of a grid.

    One breadth-first search for all sources together: each cell holds a bit set (``ceil(S / 64)`` words) of
    the sources that have reached it; a step ORs each cell's four neighbours' new bits into it, keeps the
    free cells' bits not set before, and reads the key cells' new bits: those sources are ``step`` away.
    The hop counts are those of any breadth-first search (ties between paths change paths, not lengths).
    """
    w = g.width
    h = g.num_nodes // w
    free = np.zeros((h + 2, w + 2), dtype=bool)  # a blocked border: no wrap-around
    free[1:-1, 1:-1] = g.free.reshape(h, w)
    free_bits = np.where(free, _ALL_BITS, np.uint64(0))
    n_src, n_key = len(sources), len(cols)
    words = (n_src + 63) // 64
    reached = np.zeros((words, h + 2, w + 2), dtype=np.uint64)
    src_cells = cols[sources]
    bit = np.arange(n_src)
    np.bitwise_or.at(reached, (bit // 64, src_cells // w + 1, src_cells % w + 1),
                     np.left_shift(np.uint64(1), (bit % 64).astype(np.uint64)))
    key_r, key_c = cols // w + 1, cols % w + 1
    dist = np.full((n_src, n_key), np.inf)
    dist[cols[sources][:, None] == cols[None, :]] = 0.0
    frontier = reached.copy()
    nxt = np.empty_like(reached)
    step = 0
    while True:
        step += 1
        nxt.fill(0)
        nxt[:, 1:, :] |= frontier[:, :-1, :]
        nxt[:, :-1, :] |= frontier[:, 1:, :]
        nxt[:, :, 1:] |= frontier[:, :, :-1]
        nxt[:, :, :-1] |= frontier[:, :, 1:]
        nxt &= free_bits
        nxt &= ~reached
        if not nxt.any():
            break
        reached |= nxt
        frontier, nxt = nxt, frontier
        hit = frontier[:, key_r, key_c]  # (words, K): the sources first reaching each key cell now
        if hit.any():
            bits = np.unpackbits(np.ascontiguousarray(hit.T).view(np.uint8), axis=1, bitorder="little")
            key, src = np.nonzero(bits[:, :n_src])
            dist[src, key] = float(step)
    return dist


def _grid_edges(free: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Both directions ``(u, v)`` of every edge between free 4-neighbour cells of a grid (row-major cells)."""
    h, w = free.shape
    idx = np.arange(h * w, dtype=np.int64).reshape(h, w)
    right = free[:, :-1] & free[:, 1:]
    down = free[:-1, :] & free[1:, :]
    u = np.concatenate([idx[:, :-1][right], idx[:-1, :][down]])
    v = np.concatenate([idx[:, 1:][right], idx[1:, :][down]])
    return np.concatenate([u, v]), np.concatenate([v, u])


def _grid_csr(free: np.ndarray):
    from scipy.sparse import csr_matrix

    uu, vv = _grid_edges(free)
    return csr_matrix((np.ones(len(uu)), (uu, vv)), shape=(free.size, free.size))


def build_map_graph(inst: Instance) -> MapGraph:
    """The sparse adjacency of a graph or grid map (linear in its size)."""
    mp = inst.map
    if mp.kind == "grid":
        rows = mp.grid or ()
        h, w = len(rows), len(rows[0])
        free = (np.frombuffer("".join(rows).encode("ascii"), dtype=np.uint8) == ord(".")).reshape(h, w)
        work = h * w * (len(inst.agvs) + 2 * len(inst.tasks))
        if work <= PLAIN_GRID_MAX_WORK:  # no scipy; CSR made if asked
            uu, vv = _grid_edges(free)
            order = np.lexsort((vv, uu))
            nbrs: list[list[int]] = [[] for _ in range(h * w)]
            for a, b in zip(uu[order].tolist(), vv[order].tolist()):
                nbrs[a].append(b)
            return MapGraph(None, unit=True, symmetric=True, width=w, free=free.ravel(), _neighbours=nbrs,
                            bit_rows=work > PLAIN_BFS_MAX_WORK)
        return MapGraph(_grid_csr(free), unit=True, symmetric=True, width=w, free=free.ravel())
    if mp.kind != "graph":
        raise ValueError("a euclidean map has no sparse graph")
    ids = tuple(nd.id for nd in mp.nodes)
    index = {k: i for i, k in enumerate(ids)}
    n = len(ids)
    x = np.array([nd.x for nd in mp.nodes], dtype=float)
    y = np.array([nd.y for nd in mp.nodes], dtype=float)
    src = np.array([index[e.source] for e in mp.edges], dtype=np.int64)
    dst = np.array([index[e.target] for e in mp.edges], dtype=np.int64)
    length = np.array([math.nan if e.length is None else e.length for e in mp.edges], dtype=float)
    missing = np.isnan(length)
    if missing.any():  # the Euclidean distance of the ends (math.dist, as the format says)
        length[missing] = [math.dist((x[a], y[a]), (x[b], y[b])) for a, b in zip(src[missing], dst[missing])]
    both = np.array([e.bidirectional for e in mp.edges], dtype=bool)
    u = np.concatenate([src, dst[both]])
    v = np.concatenate([dst, src[both]])
    w = np.concatenate([length, length[both]])
    keep = u != v
    u, v, w = u[keep], v[keep], w[keep]
    order = np.lexsort((w, v, u))  # by (u, v), the shortest parallel edge first
    u, v, w = u[order], v[order], w[order]
    first = np.ones(len(u), dtype=bool)
    first[1:] = (u[1:] != u[:-1]) | (v[1:] != v[:-1])
    u, v, w = u[first], v[first], w[first]
    unit = bool(len(w) == 0 or np.all(w == 1.0))
    if (n + len(w)) * (len(inst.agvs) + 2 * len(inst.tasks)) <= PLAIN_GRAPH_MAX_WORK:  # no scipy
        arcs = dict(zip(zip(u.tolist(), v.tolist()), w.tolist()))
        symmetric = all(arcs.get((b, a)) == length for (a, b), length in arcs.items())
        nbrs: list[list[int]] = [[] for _ in range(n)]
        lens: list[list[float]] = [[] for _ in range(n)]
        for (a, b), length in arcs.items():  # ascending (u, v): scipy's CSR order
            nbrs[a].append(b)
            lens[a].append(length)
        return MapGraph(None, unit=unit, symmetric=symmetric, ids=ids, _index=index, _neighbours=nbrs,
                        _lengths=None if unit else lens, _arcs=(u, v, w))
    from scipy.sparse import csr_matrix

    csr = csr_matrix((w, (u, v)), shape=(n, n))
    symmetric = (csr != csr.T).nnz == 0
    return MapGraph(csr, unit=unit, symmetric=bool(symmetric), ids=ids, _index=index)


def _edge_list(inst: Instance) -> list[tuple[str, str, float]]:
    """Directed edges ``(u, v, length)`` of a graph map as written (both ways for two-way edges; for drawing)."""
    mp = inst.map
    pos = {n.id: (n.x, n.y) for n in mp.nodes}
    out: list[tuple[str, str, float]] = []
    for e in mp.edges:
        length = e.length if e.length is not None else math.dist(pos[e.source], pos[e.target])
        out.append((e.source, e.target, length))
        if e.bidirectional:
            out.append((e.target, e.source, length))
    return out


# --- key-node distances --------------------------------------------------------


def _distinct(idx: np.ndarray, size: int) -> np.ndarray:
    """The distinct values of ``idx`` (in ``0 .. size-1``), ascending: ``np.unique`` without its import of
    ``numpy.ma`` (13 ms of start-up)."""
    seen = np.zeros(size, dtype=bool)
    seen[idx] = True
    return np.flatnonzero(seen)


def _is_int(x: Any) -> bool:
    return isinstance(x, (int, np.integer)) and not isinstance(x, bool)


class KeyDistances:
    """Shortest-path lengths between the key nodes, indexed like a read-only (K, K) array.

    Parameters
    ----------
    num_keys
        K.
    xy
        Euclidean maps: (K, 2) coordinates of the key nodes; distances on demand.
    graph, key_index
        Graph and grid maps: the sparse map and the map index of every key node.
    prefer
        Key nodes whose rows serve best on an undirected map (pickups, starts):
        when neither end of a pair has a row yet, the preferred end gets one.
    """

    ndim = 2
    dtype = np.dtype(float)

    def __init__(self, num_keys: int, *, xy: np.ndarray | None = None, graph: MapGraph | None = None,
                 key_index: np.ndarray | None = None, prefer: np.ndarray | None = None):
        self.shape = (num_keys, num_keys)
        self.size = num_keys * num_keys
        self.deadline: float | None = None
        self.rows_made = 0
        self._graph = graph
        self._key_index = key_index
        self._prefer = np.zeros(num_keys, dtype=bool) if prefer is None else prefer
        self._rows: dict[int, np.ndarray] = {}
        self._max_rows = max(16, ROW_CACHE_BYTES // max(1, 8 * num_keys))
        if xy is not None:
            self._x = np.ascontiguousarray(xy[:, 0], dtype=float)
            self._y = np.ascontiguousarray(xy[:, 1], dtype=float)
            self._xl, self._yl = self._x.tolist(), self._y.tolist()
        else:
            self._x = self._y = None

    # -- what it costs ---------------------------------------------------------
    @property
    def euclidean(self) -> bool:
        return self._x is not None

    @property
    def symmetric(self) -> bool:
        return self.euclidean or bool(self._graph is not None and self._graph.symmetric)

    def row_seconds(self) -> float:
        """Estimated CPU seconds of one row (0 on euclidean maps)."""
        if self._graph is None:
            return 0.0
        per = SECONDS_PER_NODE_BFS if self._graph.unit else SECONDS_PER_NODE_DIJKSTRA
        return per * self._graph.num_nodes

    def dense_seconds(self) -> float:
        """Estimated CPU seconds to make the full (K, K) matrix from what is cached now."""
        k = self.shape[0]
        if self.euclidean:
            return 2e-8 * k * k
        missing = k - len(self._rows)
        if self.symmetric:
            missing = max(0, missing - len(self._rows))  # rows double as columns
        return missing * self.row_seconds() + 1e-9 * k * k

    def dense_bytes(self) -> int:
        return 8 * self.size

    # -- rows -------------------------------------------------------------------
    def _check_deadline(self) -> None:
        if self.deadline is not None and time.monotonic() > self.deadline:
            raise DistanceDeadline("the time limit passed while shortest-path distances were still being computed")

    def _make_rows(self, keys: list[int]) -> None:
        """Compute the rows of ``keys`` (not cached yet) in blocks, checking the deadline before each."""
        g, cols = self._graph, self._key_index
        assert g is not None and cols is not None
        if g.bit_rows:  # every row not made yet, in one search (about as fast as one row)
            self._check_deadline()
            todo = [k for k in range(len(cols)) if k not in self._rows][: self._max_rows]
            for k in keys:
                if k not in todo:
                    todo.append(k)
            for k, row in zip(todo, _grid_key_rows(g, cols, np.asarray(todo, dtype=np.int64))):
                self._store(k, row)
            return
        if g.unit:
            for k in keys:
                self._check_deadline()
                self._store(k, self._bfs_row(int(cols[k])))
            return
        if g.plain:
            for k in keys:
                self._check_deadline()
                dist = g.search(int(cols[k]))
                self._store(k, np.ascontiguousarray(dist[cols]))
            return
        from scipy.sparse.csgraph import dijkstra

        block = max(1, int((1 << 27) // (8 * g.num_nodes)))  # at most 128 MiB of full rows at a time
        for s in range(0, len(keys), block):
            self._check_deadline()
            chunk = keys[s:s + block]
            full = dijkstra(g.csr, directed=True, indices=cols[chunk])
            full = np.atleast_2d(full)
            for k, r in zip(chunk, full[:, cols]):
                self._store(k, np.ascontiguousarray(r))

    def _bfs_row(self, source: int) -> np.ndarray:
        """Hop counts from ``source`` to every key node (breadth-first order and predecessors)."""
        g, cols = self._graph, self._key_index
        assert g is not None and cols is not None
        order, pred = g.search(source)
        n = g.num_nodes
        if len(cols) * 64 <= len(order):  # few targets: walk their predecessor chains together
            cur = cols.copy()
            d = np.zeros(len(cols))
            active = np.flatnonzero(cur != source)
            while len(active):
                cur[active] = pred[cur[active]]
                d[active] += 1.0
                active = active[cur[active] != source]
            return d
        # many targets: depth of every node by pointer doubling (about log2(depth) passes)
        p = pred.astype(np.int64, copy=True)
        ar = np.arange(n, dtype=np.int64)
        p[source] = source
        p[p < 0] = ar[p < 0]
        depth = (p != ar).astype(float)
        while True:
            pp = p[p]
            if np.array_equal(pp, p):
                break
            depth = depth + depth[p]
            p = pp
        return depth[cols]

    def prefetch(self, keys) -> None:
        """Make the rows of ``keys`` now (one batch; graph and grid maps only)."""
        if self.euclidean:
            return
        todo = [k for k in dict.fromkeys(int(k) for k in np.asarray(keys).ravel()) if k not in self._rows]
        if todo:
            self._make_rows(todo[: self._max_rows])

    def _store(self, k: int, row: np.ndarray) -> None:
        if len(self._rows) >= self._max_rows:
            self._rows.pop(next(iter(self._rows)))  # the oldest row goes
        self._rows[k] = _readonly(row)
        self.rows_made += 1

    def row(self, i: int) -> np.ndarray:
        """Distances from key node ``i`` to every key node (read-only, float64)."""
        i = int(i)
        if self.euclidean:
            dx = self._x[i] - self._x
            dy = self._y[i] - self._y
            return _readonly(np.sqrt(dx * dx + dy * dy))
        r = self._rows.get(i)
        if r is None:
            self._make_rows([i])
            r = self._rows[i]
        return r

    def pair(self, i: int, j: int) -> float:
        """``dist[i, j]`` as a Python float."""
        if self._x is not None:
            dx = self._xl[i] - self._xl[j]
            dy = self._yl[i] - self._yl[j]
            return math.sqrt(dx * dx + dy * dy)
        r = self._rows.get(i)
        if r is not None:
            return float(r[j])
        if self.symmetric:
            c = self._rows.get(j)
            if c is not None:
                return float(c[i])
            if self._prefer[j] and not self._prefer[i]:
                return float(self.row(j)[i])
        return float(self.row(i)[j])

    # -- the array interface ----------------------------------------------------
    def __len__(self) -> int:
        return self.shape[0]

    def __getitem__(self, key):
        if not isinstance(key, tuple):
            key = (key, slice(None))
        if len(key) != 2:
            raise IndexError("KeyDistances takes two indices")
        i, j = key
        if _is_int(i) and _is_int(j):
            k = self.shape[0]
            return np.float64(self.pair(int(i) % k, int(j) % k))
        k = self.shape[0]
        ii = np.arange(k)[i] if isinstance(i, slice) else np.asarray(i, dtype=np.int64)
        jj = np.arange(k)[j] if isinstance(j, slice) else np.asarray(j, dtype=np.int64)
        if isinstance(i, slice) and isinstance(j, slice):
            ii = ii[:, None]
        elif isinstance(i, slice):
            ii = ii.reshape((-1,) + (1,) * jj.ndim)
        elif isinstance(j, slice):
            ii = ii[..., None]
        ii = np.where(ii < 0, ii + k, ii)
        jj = np.where(jj < 0, jj + k, jj)
        if ((ii >= k) | (ii < 0)).any() or ((jj >= k) | (jj < 0)).any():
            raise IndexError("key node index out of range")
        ii, jj = np.broadcast_arrays(ii, jj)
        if self._x is not None:
            dx = self._x[ii] - self._x[jj]
            dy = self._y[ii] - self._y[jj]
            return np.sqrt(dx * dx + dy * dy)
        return self._gather(ii, jj)

    def _gather(self, ii: np.ndarray, jj: np.ndarray) -> np.ndarray:
        shape = ii.shape
        fi, fj = ii.ravel(), jj.ravel()
        out = np.empty(fi.shape)
        if not len(fi):
            return out.reshape(shape)
        if self.symmetric:  # read along whichever side needs fewer new rows
            ui, uj = _distinct(fi, self.shape[0]), _distinct(fj, self.shape[0])
            miss_i = sum(1 for k in ui.tolist() if k not in self._rows)
            miss_j = sum(1 for k in uj.tolist() if k not in self._rows)
            if miss_j < miss_i:
                fi, fj = fj, fi
        order = np.argsort(fi, kind="stable")
        sorted_i = fi[order]
        starts = np.flatnonzero(np.r_[True, sorted_i[1:] != sorted_i[:-1]])
        ends = np.r_[starts[1:], len(sorted_i)]
        keys = sorted_i[starts].tolist()
        chunk = max(1, self._max_rows // 2)
        for c in range(0, len(keys), chunk):
            part = keys[c:c + chunk]
            todo = [k for k in part if k not in self._rows]
            if todo:
                self._make_rows(todo)
            for k, s, e in zip(part, starts[c:c + chunk].tolist(), ends[c:c + chunk].tolist()):
                sel = order[s:e]
                out[sel] = self.row(k)[fj[sel]]
        return out.reshape(shape)

    def __array__(self, dtype=None, copy=None):
        k = self.shape[0]
        full = self[np.arange(k)[:, None], np.arange(k)[None, :]]
        return full if dtype is None else full.astype(dtype)

    def tolist(self) -> list:
        return np.asarray(self).tolist()

    def astype(self, dtype, copy: bool = True) -> np.ndarray:
        return np.asarray(self).astype(dtype)

    def __repr__(self) -> str:
        kind = "euclidean" if self.euclidean else f"{len(self._rows)} rows made of {self.shape[0]}"
        return f"KeyDistances({self.shape[0]} key nodes, {kind})"


class _LazyRows:
    """``rows[i][j]`` over a :class:`KeyDistances` (the evaluator's scalar loop above FAST_DENSE_KEYS)."""

    __slots__ = ("_d",)

    def __init__(self, d: KeyDistances):
        self._d = d

    def __getitem__(self, i: int) -> _LazyRow:
        return _LazyRow(self._d, i)

    def __len__(self) -> int:
        return self._d.shape[0]


class _LazyRow:
    __slots__ = ("_d", "_i")

    def __init__(self, d: KeyDistances, i: int):
        self._d, self._i = d, i

    def __getitem__(self, j: int) -> float:
        return self._d.pair(self._i, j)


# --- the compiled instance ------------------------------------------------------


@dataclass(frozen=True, eq=False)
class CompiledInstance:
    """An :class:`Instance` with its key-node distances and task arrays.

    Attributes
    ----------
    instance
        The instance it was compiled from.
    key_nodes
        Node ids of the key nodes; ``dist[i, j]`` is the shortest path length
        from ``key_nodes[i]`` to ``key_nodes[j]``.
    dist
        A :class:`KeyDistances` (or, built by hand, any (K, K) array).
    agv_start, pickup, delivery
        Key-node index of every AGV start, task pickup and task delivery.
    """

    instance: Instance
    key_nodes: tuple[str, ...]
    dist: Any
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
        return _readonly(np.array(self.dist[self.pickup, self.delivery], dtype=float))

    @cached_property
    def fast(self) -> _FastData:
        """Plain-Python copies of the arrays, for the evaluator's scalar loop.

        ``fast.dist[i][j]`` is a nested list up to :data:`FAST_DENSE_KEYS` key nodes
        when the full matrix is cheap; otherwise rows on demand (same indexing).
        """
        inst = self.instance
        d = self.dist
        if not isinstance(d, KeyDistances):
            dist = np.asarray(d, dtype=float).tolist()
        elif d.shape[0] <= FAST_DENSE_KEYS and d.dense_seconds() <= 0.05:
            dist = np.asarray(d).tolist()
        else:
            dist = _LazyRows(d)
        return _FastData(
            dist=dist,
            pickup=self.pickup.tolist(),
            delivery=self.delivery.tolist(),
            release=[t.release for t in inst.tasks],
            pickup_service=[t.pickup_service for t in inst.tasks],
            delivery_service=[t.delivery_service for t in inst.tasks],
            speed=[a.speed for a in inst.agvs],
        )

    @cached_property
    def key_index(self) -> dict[str, int]:
        """Key-node index of every key node id."""
        return {k: i for i, k in enumerate(self.key_nodes)}

    @property
    def num_agvs(self) -> int:
        return len(self.instance.agvs)

    @property
    def num_tasks(self) -> int:
        return len(self.instance.tasks)

    @property
    def seconds_per_time_unit(self) -> float:
        return TIME_UNIT_SECONDS[self.instance.time_unit]

    def dense_ok(self, seconds: float, max_bytes: int = 1 << 28) -> bool:
        """Whether the full key-node matrix costs at most ``seconds`` (estimated) and ``max_bytes``."""
        d = self.dist
        if not isinstance(d, KeyDistances):
            return True
        return d.dense_bytes() <= max_bytes and d.dense_seconds() <= max(seconds, 0.05)

    # -- node paths -------------------------------------------------------------
    @cached_property
    def map_graph(self) -> MapGraph | None:
        """The sparse map (None on euclidean maps)."""
        if self.instance.map.kind == "euclidean":
            return None
        d = self.dist
        g = getattr(d, "_graph", None)
        return g if g is not None else build_map_graph(self.instance)

    @cached_property
    def lanes(self) -> dict[tuple[str, str], tuple[float, ...]] | None:
        """Graph maps: ``(u, v)`` -> the lengths of every edge ``u -> v``, shortest first (conflicts.md section 1).

        A two-way edge is a lane both ways, a one-way edge only from ``from`` to ``to``; an edge from a
        node to itself is no lane. None on grid and euclidean maps (grids: :meth:`lane_lengths`).
        """
        if self.instance.map.kind != "graph":
            return None
        out: dict[tuple[str, str], list[float]] = {}
        for u, v, length in _edge_list(self.instance):
            if u != v:
                out.setdefault((u, v), []).append(float(length))
        return {k: tuple(sorted(v)) for k, v in out.items()}

    def lane_lengths(self, u: str, v: str) -> tuple[float, ...]:
        """Lengths of the map edges ``u -> v`` (grid: 4-neighbours, length 1), shortest first; () when none."""
        lanes = self.lanes
        if lanes is not None:
            return lanes.get((u, v), ())
        g = self.map_graph
        length = None if g is None else g.edge_length(u, v)
        return () if length is None else (float(length),)

    def path(self, source: str, target: str) -> list[str]:
        """A shortest node path from ``source`` to ``target`` (one search with predecessors, cached)."""
        key = (source, target)
        cached = self._paths.get(key)
        if cached is not None:
            return cached
        if self.instance.map.kind == "euclidean" or source == target:
            result = [source] if source == target else [source, target]
        elif self.map_graph.plain and self.map_graph.unit:
            g = self.map_graph
            result = [g.node_id(k) for k in g.plain_path(g.index(source), g.index(target))]
        else:
            g = self.map_graph
            assert g is not None
            s, t = g.index(source), g.index(target)
            last = self._paths.get(None)
            if last is not None and last[0] == s:
                pred = last[1]
            else:
                pred = g.search(s, predecessors=True)[1]
                self._paths[None] = (s, pred)
            nodes = [t]
            while nodes[-1] != s:
                nodes.append(int(pred[nodes[-1]]))
            result = [g.node_id(k) for k in reversed(nodes)]
        self._paths[key] = result
        return result

    def leg_path(self, source: str, pickup: str, delivery: str) -> list[str]:
        """Empty leg then loaded leg, joined at the pickup node (spec section 5)."""
        if self.instance.map.kind == "euclidean":
            return [source, pickup, delivery]
        return self.path(source, pickup) + self.path(pickup, delivery)[1:]


@dataclass(frozen=True)
class _FastData:
    dist: Any
    pickup: list
    delivery: list
    release: list
    pickup_service: list
    delivery_service: list
    speed: list


def _unreachable(inst: Instance, g: MapGraph, key_nodes: list[str], cols: np.ndarray, source: str | None):
    """The reachability error naming the first key pair (in key order) with no path, or None.

    One breadth-first search from key node 0; on a directed map also the strong
    components and one search from the first key node outside key 0's component.
    """
    def first_missing(i: int) -> int | None:
        reach = g.reached(int(cols[i]))[cols]
        bad = np.flatnonzero(~reach)
        return int(bad[0]) if len(bad) else None

    pair = None
    j = first_missing(0)
    if j is not None:
        pair = (0, j)
    elif not g.symmetric:
        if g.plain:  # every key is reached from key 0: its strong component's keys are those that reach key 0
            outside = np.flatnonzero(~_reaching(g, int(cols[0]))[cols])
        else:
            from scipy.sparse.csgraph import connected_components

            _, label = connected_components(g.csr, directed=True, connection="strong")
            outside = np.flatnonzero(label[cols] != label[cols[0]])
        if len(outside):
            i = int(outside[0])
            j = first_missing(i)
            pair = (i, j if j is not None else 0)
    if pair is None:
        return None
    where: dict[str, str] = {}
    for ai, a in enumerate(inst.agvs):
        where.setdefault(a.start, f"agvs[{ai}].start")
    for ti, t in enumerate(inst.tasks):
        where.setdefault(t.pickup, f"tasks[{ti}].pickup")
        where.setdefault(t.delivery, f"tasks[{ti}].delivery")
    a, b = key_nodes[pair[0]], key_nodes[pair[1]]
    return InvalidInstanceError(
        f"map: node {b!r} ({where[b]}) is unreachable from node {a!r} ({where[a]}); "
        "all starts, pickups and deliveries must be mutually reachable",
        source,
    )


def _reaching(g: MapGraph, target: int) -> np.ndarray:
    """Boolean mask of the nodes from which ``target`` is reachable (a plain map: a search over reversed arcs)."""
    into: list[list[int]] = [[] for _ in range(g.num_nodes)]
    for u, out in enumerate(g._neighbours):
        for v in out:
            into[v].append(u)
    mask = np.zeros(g.num_nodes, dtype=bool)
    mask[target] = True
    stack = [target]
    while stack:
        for u in into[stack.pop()]:
            if not mask[u]:
                mask[u] = True
                stack.append(u)
    return mask


def compile_instance(inst: Instance, source: str | None = None) -> CompiledInstance:
    """Index the key nodes and check reachability (spec section 2); no distance is computed yet.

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
    k = len(key_nodes)
    prefer = np.zeros(k, dtype=bool)
    prefer[pickup] = True
    prefer[agv_start] = True
    if inst.map.kind == "euclidean":
        pos = {n.id: (n.x, n.y) for n in inst.map.nodes}
        dist = KeyDistances(k, xy=np.array([pos[n] for n in key_nodes], dtype=float).reshape(k, 2))
    else:
        g = build_map_graph(inst)
        cols = np.array([g.index(n) for n in key_nodes], dtype=np.int64)
        err = _unreachable(inst, g, key_nodes, cols, source)
        if err is not None:
            raise err
        dist = KeyDistances(k, graph=g, key_index=cols, prefer=prefer)
    return CompiledInstance(
        instance=inst,
        key_nodes=tuple(key_nodes),
        dist=dist,
        agv_start=_readonly(agv_start),
        pickup=_readonly(pickup),
        delivery=_readonly(delivery),
    )
