"""Which neighbourhood an LNS move frees and how large: three selectors with one interface.

An *arm* is a strategy of :func:`solvers.lns.pick_neighbourhood` and a size
(AGVs in the neighbourhood, tasks to free). Each LNS move asks a selector
for an arm (:meth:`Selector.choose`), runs the sub-solve and reports the
reward (:meth:`Selector.update`): the objective gain in per cent of the
incumbent's objective per second of sub-solve (per sub-solve *slice* under
``Budget.deterministic``, so that no clock reading steers the search).

:class:`RoundRobin`
    the strategies in turn; the size grows by one AGV and two tasks after
    ``2 x len(strategies)`` moves in a row without a gain (or after many
    neighbourhoods already tried): the behaviour before this module.
:class:`Thompson`
    Thompson sampling over strategy x size (:data:`SIZE_LEVELS`): a
    Gaussian posterior on each arm's mean reward (prior: the mean of all
    rewards so far with the weight of one observation), no offline training.
:class:`Learned`
    for every arm, the neighbourhood that arm would free is built and
    described by :func:`candidate_features` (strategy, size, share of late
    tasks freed, route lengths, the makespan AGV, instance size and
    settings, the arm's history in this search); a ridge regression of
    ``log1p`` of the reward fitted offline on logged sub-solves (:mod:`solvers.guidance_train`, the model
    in ``solvers/models/lns_guidance.json``) predicts each candidate's
    reward, and the best is taken (a random arm with probability
    :attr:`Learned.epsilon`).

Operator selection in the ``alns`` package (``RouletteWheel``,
``SegmentedRouletteWheel``, ``MABSelector`` over MABWiser) was read: its
schemes score a (destroy, repair) pair by one of four outcome classes
(new best, better, accepted, rejected), take no per-candidate features and
no cost of the move, and draw from a legacy ``RandomState``; the sub-solves
here differ tenfold in time, so the reward is a gain per second, and the
learned selector scores a built neighbourhood, not an operator. The
package (with matplotlib) would add a dependency for a scheme of a few
lines, so the selectors are written here.
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from importlib import resources
from typing import Protocol

import numpy as np

from hybrid_sched.evaluator import balance_gap

SIZE_LEVELS: tuple[tuple[int, int], ...] = ((2, 6), (2, 8), (3, 10), (4, 12))
"""(AGVs, tasks to free) of the arms of :class:`Thompson` and :class:`Learned` (AGVs capped by the instance's)."""
FEATURE_STRATEGIES = ("confidence", "latest", "random")
"""Strategies with a one-hot feature (the strategies of :mod:`solvers.lns`)."""
MODEL_RESOURCE = "models/lns_guidance.json"
"""The shipped model of :class:`Learned`, package data of ``solvers``."""
SELECTORS = ("round-robin", "thompson", "learned")
DEFAULT_SELECTOR = "round-robin"
"""The selector the LNS takes when none is given. On the tuning suites (benchmarks/lns-guidance, 1 s and 10 s)
neither Thompson sampling nor the learned selector beat the round robin significantly (Wilcoxon p 0.14-0.83,
geometric-mean ratios 0.98-1.04), so the round robin stays."""


@dataclass(frozen=True)
class Arm:
    """A strategy and a size: AGVs in the neighbourhood and tasks to free (about; at least one per AGV)."""

    strategy: str
    agvs: int
    free: int


@dataclass(frozen=True)
class Candidate:
    """A neighbourhood an arm would free: its AGVs, per AGV the tasks kept fixed, and its features."""

    arm: Arm
    agvs: list[int]
    keep: dict[int, int]
    features: np.ndarray | None = None


@dataclass
class ArmStats:
    """What one arm did in this search: tries, gains, summed reward."""

    tries: int = 0
    accepted: int = 0
    reward: float = 0.0


@dataclass
class History:
    """The search so far, as the selectors and the features see it."""

    arms: dict[Arm, ArmStats] = field(default_factory=dict)
    moves: int = 0
    accepted: int = 0
    fails_in_row: int = 0
    reward: float = 0.0

    def record(self, arm: Arm, reward: float) -> None:
        """Count a finished move of ``arm`` with ``reward`` (> 0: the move was accepted)."""
        st = self.arms.setdefault(arm, ArmStats())
        st.tries += 1
        st.reward += reward
        self.moves += 1
        self.reward += reward
        if reward > 0:
            st.accepted += 1
            self.accepted += 1
            self.fails_in_row = 0
        else:
            self.fails_in_row += 1


class Context(Protocol):
    """What the LNS loop gives a selector at each move."""

    history: History
    num_agvs: int

    def propose(self, arm: Arm) -> Candidate:
        """The neighbourhood ``arm`` frees from the incumbent now, with its features."""
        ...


class Selector(Protocol):
    """Chooses the next arm; told the reward of each finished move and of each neighbourhood skipped."""

    name: str

    def choose(self, ctx: Context, rng: np.random.Generator) -> Arm | Candidate: ...

    def update(self, arm: Arm, reward: float) -> None: ...

    def skip(self, arm: Arm) -> None: ...

    def exhausted(self, skips: int) -> bool: ...


def level_arms(strategies: Sequence[str], num_agvs: int) -> list[Arm]:
    """Strategy x :data:`SIZE_LEVELS` (AGVs capped by ``num_agvs``; duplicates dropped)."""
    arms = [Arm(s, min(a, num_agvs), f) for s in strategies for a, f in SIZE_LEVELS]
    return list(dict.fromkeys(arms))


class RoundRobin:
    """The strategies in turn; the size grows after failures or skips (see the module docstring).

    Parameters
    ----------
    strategies
        The strategies taken in turn.
    agvs, free
        The first size; it grows by one AGV and two tasks, up to the instance's AGVs and ``max_free``.
    """

    name = "round-robin"

    def __init__(self, strategies: Sequence[str], agvs: int, free: int, num_agvs: int, max_free: int) -> None:
        self.strategies = tuple(strategies)
        self.size, self.free = min(agvs, num_agvs), free
        self.m, self.max_free = num_agvs, max_free
        self.turn = self.fails = self.skips = 0

    def choose(self, ctx: Context, rng: np.random.Generator) -> Arm:
        if self.skips > 8 * len(self.strategies):
            self._grow()
            self.skips = 0
        strategy = self.strategies[self.turn % len(self.strategies)]
        self.turn += 1
        return Arm(strategy, self.size, self.free)

    def _grow(self) -> None:
        self.size, self.free = min(self.m, self.size + 1), min(self.max_free, self.free + 2)

    def update(self, arm: Arm, reward: float) -> None:
        self.skips = 0
        if reward > 0:
            self.fails = 0
            return
        self.fails += 1
        if self.fails >= 2 * len(self.strategies):
            self._grow()
            self.fails = 0

    def skip(self, arm: Arm) -> None:
        self.skips += 1

    def exhausted(self, skips: int) -> bool:
        """No new neighbourhood at the largest size."""
        return self.skips > 8 * len(self.strategies) and self.size >= self.m and self.free >= self.max_free


class Thompson:
    """Thompson sampling over strategy x size with a Gaussian posterior per arm (see the module docstring).

    A skipped arm (its neighbourhood was already tried) counts as a reward
    of 0, so that arms whose neighbourhoods are used up lose weight.
    ``arms`` replaces strategy x :data:`SIZE_LEVELS` (the local search's
    perturbations, :mod:`solvers.local_search`).
    """

    name = "thompson"

    def __init__(self, strategies: Sequence[str], num_agvs: int, prior_weight: float = 1.0,
                 arms: Sequence[Arm] | None = None) -> None:
        self.arms = level_arms(strategies, num_agvs) if arms is None else list(arms)
        self.prior_weight = prior_weight
        self.n = np.zeros(len(self.arms))
        self.total = np.zeros(len(self.arms))
        self.sq = 0.0
        self.index = {a: k for k, a in enumerate(self.arms)}

    def choose(self, ctx: Context, rng: np.random.Generator) -> Arm:
        count = float(self.n.sum())
        mean = float(self.total.sum()) / count if count else 0.0
        var = self.sq / count - mean * mean if count else 0.0
        # the spread of the rewards seen so far sets the width of every posterior; before any
        # reward a unit width (a draw is then uniform over the arms)
        sd = math.sqrt(max(var, 1e-12)) if count > 1 else 1.0
        weight = self.n + self.prior_weight
        post_mean = (self.total + self.prior_weight * mean) / weight
        draw = post_mean + sd / np.sqrt(weight) * rng.standard_normal(len(self.arms))
        return self.arms[int(np.argmax(draw))]

    def update(self, arm: Arm, reward: float) -> None:
        k = self.index[arm]
        self.n[k] += 1
        self.total[k] += reward
        self.sq += reward * reward

    def skip(self, arm: Arm) -> None:
        self.update(arm, 0.0)

    def exhausted(self, skips: int) -> bool:
        return skips > 8 * len(self.arms)


# -- features of a candidate neighbourhood ------------------------------------

BASE_FEATURES = (
    "free_share", "freed_12", "agvs_share", "late_freed_share", "late_covered", "has_makespan_agv",
    "finish_spread", "route_len_ratio", "late_share", "balance_slack", "log_n", "tasks_per_agv", "balance_hard",
    "balance_soft", "deadlines_hard", "deadlines_soft", "valid", "arm_tries", "arm_accept", "arm_reward",
    "fails_in_row", "accept_rate",
)
FEATURE_NAMES = tuple(f"is_{s}" for s in FEATURE_STRATEGIES) + BASE_FEATURES + tuple(
    f"{s}*{f}" for s in FEATURE_STRATEGIES for f in ("free_share", "late_freed_share", "has_makespan_agv"))
"""Names of :func:`candidate_features`' entries, in order (the model file lists them and is checked against them)."""


def candidate_features(ci, ev, routes, arm: Arm, agvs: list[int], keep: dict[int, int], history: History) -> np.ndarray:
    """The features of freeing the suffixes ``routes[a][keep[a]:]`` of ``agvs`` (see :data:`FEATURE_NAMES`).

    Parameters
    ----------
    ci
        The compiled instance.
    ev
        The incumbent's :class:`hybrid_sched.evaluator.Evaluation`.
    routes
        The incumbent's routes.
    arm, agvs, keep
        The arm and the neighbourhood it gave.
    history
        The search so far (the arm's tries, gains and rewards).
    """
    n, m = ci.num_tasks, ci.num_agvs
    freed = [j for a in agvs for j in routes[a][keep[a]:]]
    tard = np.asarray(ev.tardiness, dtype=float)
    late = tard > 1e-9
    late_total = int(late.sum())
    late_freed = int(late[freed].sum()) if freed else 0
    finish = np.asarray(ev.agv_finish, dtype=float)
    top = float(finish.max()) if finish.size else 0.0
    chosen = finish[agvs] if agvs else np.zeros(1)
    lengths = np.asarray([len(r) for r in routes], dtype=float)
    con = ci.instance.constraints
    st = history.arms.get(arm, ArmStats())
    mean_reward = history.reward / history.moves if history.moves else 0.0
    base = {
        "free_share": len(freed) / max(1, n),
        "freed_12": len(freed) / 12.0,
        "agvs_share": len(agvs) / max(1, m),
        "late_freed_share": late_freed / max(1, len(freed)),
        "late_covered": late_freed / max(1, late_total),
        "has_makespan_agv": float(bool(agvs) and int(np.argmax(finish)) in agvs),
        "finish_spread": float(chosen.max() - chosen.min()) / top if top > 0 else 0.0,
        "route_len_ratio": float(lengths[agvs].mean() / max(1e-9, lengths.mean())) if agvs else 0.0,
        "late_share": late_total / max(1, n),
        # T_max - zeta * T_avg (the balance gap, > 0: priced or broken) in units of T_max
        "balance_slack": float(balance_gap(top, float(finish.mean()), con.zeta)) / top
        if top > 0 and con.balance != "off" else 0.0,
        "log_n": math.log(max(1, n)),
        "tasks_per_agv": n / max(1, m) / 10.0,
        "balance_hard": float(con.balance == "hard"),
        "balance_soft": float(con.balance == "soft"),
        "deadlines_hard": float(con.deadlines == "hard"),
        "deadlines_soft": float(con.deadlines == "soft"),
        "valid": float(ev.is_valid),
        "arm_tries": math.log1p(st.tries),
        "arm_accept": (st.accepted + 0.5) / (st.tries + 2.0),
        "arm_reward": (st.reward / st.tries - mean_reward) if st.tries else 0.0,
        "fails_in_row": math.log1p(history.fails_in_row),
        "accept_rate": (history.accepted + 0.5) / (history.moves + 2.0),
    }
    onehot = [float(arm.strategy == s) for s in FEATURE_STRATEGIES]
    cross = [onehot[i] * base[f] for i in range(len(FEATURE_STRATEGIES))
             for f in ("free_share", "late_freed_share", "has_makespan_agv")]
    return np.asarray(onehot + [base[f] for f in BASE_FEATURES] + cross, dtype=float)


# -- the learned model ---------------------------------------------------------

class ModelError(ValueError):
    """A guidance model file that cannot be used (names the file and the field)."""


@dataclass(frozen=True)
class RidgeModel:
    """``y = intercept + ((x - mean) / scale) @ weights``: a ridge regression stored as plain JSON."""

    feature_names: tuple[str, ...]
    mean: np.ndarray
    scale: np.ndarray
    weights: np.ndarray
    intercept: float
    meta: dict = field(default_factory=dict)

    def predict(self, x: np.ndarray) -> np.ndarray:
        """Predicted target (``log1p`` of the reward for a fitted guidance model) of each row of ``x``."""
        return self.intercept + ((np.atleast_2d(x) - self.mean) / self.scale) @ self.weights

    def to_json(self) -> dict:
        return {"format": "hybrid-sched-lns-guidance/1", "kind": "ridge", "feature_names": list(self.feature_names),
                "mean": self.mean.tolist(), "scale": self.scale.tolist(), "weights": self.weights.tolist(),
                "intercept": self.intercept, "meta": self.meta}

    @classmethod
    def from_json(cls, data: dict, source: str = "model") -> RidgeModel:
        """Parse :meth:`to_json`'s dict; :class:`ModelError` naming ``source`` and the field when it does not fit."""
        if not isinstance(data, dict) or data.get("format") != "hybrid-sched-lns-guidance/1":
            raise ModelError(f"{source}: format: expected 'hybrid-sched-lns-guidance/1'")
        names = tuple(data.get("feature_names") or ())
        if names != FEATURE_NAMES:
            raise ModelError(f"{source}: feature_names: do not match solvers.guidance.FEATURE_NAMES "
                             f"({len(names)} names, expected {len(FEATURE_NAMES)})")
        arrays = {}
        for key in ("mean", "scale", "weights"):
            arr = np.asarray(data.get(key), dtype=float)
            if arr.shape != (len(names),) or not np.all(np.isfinite(arr)):
                raise ModelError(f"{source}: {key}: expected {len(names)} finite numbers")
            arrays[key] = arr
        if np.any(arrays["scale"] <= 0):
            raise ModelError(f"{source}: scale: expected positive numbers")
        intercept = data.get("intercept")
        if not isinstance(intercept, (int, float)) or not math.isfinite(intercept):
            raise ModelError(f"{source}: intercept: expected a finite number")
        return cls(names, arrays["mean"], arrays["scale"], arrays["weights"], float(intercept),
                   dict(data.get("meta") or {}))


def fit_ridge(x: np.ndarray, y: np.ndarray, alpha: float = 1.0, meta: dict | None = None) -> RidgeModel:
    """Ridge regression of ``y`` on standardised ``x`` (columns of zero spread get scale 1)."""
    x, y = np.asarray(x, dtype=float), np.asarray(y, dtype=float)
    mean = x.mean(axis=0)
    scale = x.std(axis=0)
    scale[scale < 1e-9] = 1.0
    z = (x - mean) / scale
    intercept = float(y.mean())
    w = np.linalg.solve(z.T @ z + alpha * np.eye(z.shape[1]), z.T @ (y - intercept))
    return RidgeModel(FEATURE_NAMES, mean, scale, w, intercept, dict(meta or {}))


def load_model(path=None) -> RidgeModel:
    """The model at ``path`` (JSON), or the shipped one (:data:`MODEL_RESOURCE`); never unpickled."""
    if path is None:
        text = resources.files("solvers").joinpath(MODEL_RESOURCE).read_text(encoding="utf-8")
        source = f"solvers/{MODEL_RESOURCE}"
    else:
        with open(path, encoding="utf-8") as fh:
            text = fh.read()
        source = str(path)
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise ModelError(f"{source}: line {exc.lineno} column {exc.colno}: {exc.msg}") from None
    return RidgeModel.from_json(data, source)


class Learned:
    """The arm whose neighbourhood the model predicts the highest reward for (see the module docstring).

    Parameters
    ----------
    strategies, num_agvs
        The arms: strategies x :data:`SIZE_LEVELS`.
    model
        A :class:`RidgeModel`; None loads the shipped one.
    epsilon
        Probability of a random arm instead of the model's choice.
    """

    name = "learned"

    def __init__(self, strategies: Sequence[str], num_agvs: int, model: RidgeModel | None = None,
                 epsilon: float = 0.1) -> None:
        self.arms = level_arms(strategies, num_agvs)
        self.model = load_model() if model is None else model
        self.epsilon = epsilon

    def choose(self, ctx: Context, rng: np.random.Generator) -> Arm | Candidate:
        if rng.random() < self.epsilon:
            return self.arms[int(rng.integers(len(self.arms)))]
        cands = [ctx.propose(arm) for arm in self.arms]
        pred = self.model.predict(np.stack([c.features for c in cands]))
        return cands[int(np.argmax(pred))]

    def update(self, arm: Arm, reward: float) -> None:
        pass  # the model's history features read the search's History

    def skip(self, arm: Arm) -> None:
        pass

    def exhausted(self, skips: int) -> bool:
        return skips > 8 * len(self.arms)


def make_selector(name: str, strategies: Sequence[str], num_agvs: int, agvs: int, free: int,
                  max_free: int, model: RidgeModel | None = None) -> Selector:
    """The selector called ``name`` (one of :data:`SELECTORS`) for this search."""
    if name == "round-robin":
        return RoundRobin(strategies, agvs, free, num_agvs, max_free)
    if name == "thompson":
        return Thompson(strategies, num_agvs)
    if name == "learned":
        return Learned(strategies, num_agvs, model)
    raise ValueError(f"selector: expected one of {SELECTORS}, got {name!r}")

