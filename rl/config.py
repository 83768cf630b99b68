"""Training and network configuration, importable without torch.

:class:`Args` (every knob of a training run, paper Tables 2-3 as defaults),
:func:`args_from_dict` (a JSON config checked key by key) and
:class:`PolicyConfig` (the network shape) live here so that loading a
checkpoint's config for inference (:mod:`rl.np_policy`) never imports torch.
:mod:`rl.train` and :mod:`rl.policy` re-export them.
"""

from __future__ import annotations

from dataclasses import dataclass, fields
from typing import Any

from hybrid_sched.errors import InputError
from rl.env import EnvConfig


@dataclass(frozen=True)
class PolicyConfig:
    """Network shape.

    Attributes
    ----------
    d_model, num_heads, num_layers, ff_mult
        Transformer encoder width, heads, layers and feed-forward multiple.
    tanh_clip
        ``C`` of the pointer logits.
    global_state
        Let the decider attend to every AGV (False: the ablation).
    arch
        ``v1``: :class:`rl.policy.Agent` over the ``v1`` observation; ``v2``:
        :class:`rl.policy.ObjectiveAgent` over the objective-aware ``v2`` one.
    """

    d_model: int = 64
    num_heads: int = 4
    num_layers: int = 2
    ff_mult: int = 2
    tanh_clip: float = 10.0
    global_state: bool = True
    arch: str = "v1"


@dataclass
class Args:
    """Every knob of a training run (paper Tables 2-3 as defaults)."""

    seed: int = 1
    """seed of the pool, the rollouts, the network and the minibatches"""
    torch_threads: int = 1
    """torch.set_num_threads (the CPU is shared)"""
    total_timesteps: int = 1_000_000
    """environment decisions in the whole run (Table 3)"""
    learning_rate: float = 3e-4
    """Adam step size (Table 2)"""
    anneal_lr: bool = False
    """linearly decay the learning rate to 0"""
    num_envs: int = 8
    """parallel environments (Table 3)"""
    num_steps: int = 1250
    """decisions per environment per rollout (8 x 1250 = 10,000 per update, Table 3)"""
    gamma: float = 0.99
    """discount (Table 2)"""
    gae_lambda: float = 0.95
    """GAE lambda (Table 2)"""
    num_minibatches: int = 5
    """minibatches per epoch (Table 3)"""
    update_epochs: int = 5
    """epochs per update (Table 3)"""
    norm_adv: bool = True
    """normalise advantages per minibatch"""
    clip_coef: float = 0.2
    """surrogate clip range (Table 2)"""
    ent_coef: float = 0.01
    """entropy bonus (Table 2)"""
    vf_coef: float = 0.5
    """value-loss coefficient (Table 2)"""
    max_grad_norm: float = 0.5
    """gradient-norm clip"""
    loss_limit: float = 1e6
    """a loss or gradient norm above this (or NaN) stops the run"""
    reward_clip: float = 10.0
    """clip each step's (scaled) reward to [-reward_clip, reward_clip] for learning (0: off)"""

    structured_reward: bool = True
    """improvement: paper Table 1 reward (else the objective difference)"""
    terminal_reward: bool = False
    """with structured_reward off: pay -F / scale once at the end instead of per-step differences of F"""
    log_reward: bool = False
    """with terminal_reward: pay -log(F / scale) instead (rl.env LOG_FLOOR keeps F = 0 finite)"""
    dynamic_penalty: bool = True
    """improvement: per-step augmented-Lagrangian penalty on violations"""
    kl_correction: bool = True
    """improvement: beta * KL in the loss and early stop at target_kl"""
    global_state: bool = True
    """improvement: the decider attends to every AGV (global state awareness)"""
    kl_coef: float = 0.1
    """beta of the KL term"""
    target_kl: float = 0.05
    """stop the epochs of an update when the approximate KL passes this"""

    bc_steps: int = 0
    """rule demonstrations (decisions) for a behaviour-cloning warm start, ippo.md Eq. 8-10 (0: none)"""
    bc_epochs: int = 4
    """epochs of the warm start (cross-entropy on the rule's actions + value regression)"""
    bc_teacher: str = "rule"
    """whose actions the warm start clones: 'rule' (bc_steps decisions of the shortest-distance-first rule) or a
    solver name (its plan of every pool instance, bc_teacher_time seconds each, replayed in the MDP; kept in
    RUN_DIR/teacher.jsonl); a solver teacher also warm-starts a fine-tuning run (init_from)"""
    bc_teacher_time: float = 0.25
    """seconds per pool instance for a solver teacher"""

    lambda0: float = 0.0
    """initial multiplier of every constraint"""
    mu0: float = 1.0
    """initial quadratic penalty weight"""
    mu_scale: float = 1.05
    """mu growth per update"""
    mu_max: float = 100.0
    """mu cap"""
    tolerance: float = 0.01
    """allowed rollout-mean violation per constraint (units of the instance time scale)"""

    max_agvs: int = 8
    """padding of AGV tokens"""
    max_tasks: int = 24
    """padding of task tokens"""
    task_min: int = 3
    """fewest tasks of a training instance"""
    task_max: int = 20
    """most tasks of a training instance"""
    agv_min: int = 2
    """fewest AGVs of a training instance"""
    agv_max: int = 5
    """most AGVs of a training instance"""
    pool_size: int = 2000
    """training instances drawn once with the seed"""
    sampler: str = "mix"
    """instance distribution: mix, paper, builtin or wide (see rl.sampling.SamplerSpec)"""
    range_share: float = 0.25
    """wide sampler: the probability of range limits (the test and tuning suites' 0.25)"""
    reward_scale: str = "rule"
    """'rule' (objective of the rule baseline per instance) or a number"""

    features: str = "v1"
    """observation and network: v1 (Agent) or v2 (ObjectiveAgent, objective-aware, encode once; rl.features);
    v2r: v2 with the range price in task slot 9 (rl.features.range_price)"""
    hard_violation_cost: float = 0.0
    """terminal reward: extra -cost (in reward_scale units) per hard constraint the finished plan breaks"""
    source: str = ""
    """training instances: '' (the sampler above), a folder of instance files or a JSON generator configuration"""
    feasibility_masks: bool = False
    """mask the actions that break a hard deadline for sure (and with range_mask the tasks past the decider's range)"""
    range_mask: bool = True
    """with feasibility_masks: the range layer too (rl.env.feasibility_masks)"""
    init_from: str = ""
    """a checkpoint stem (or run folder) whose weights start a new run (fine-tuning; no warm start then)"""
    d_model: int = 32
    """encoder width"""
    num_heads: int = 4
    """attention heads"""
    num_layers: int = 2
    """encoder layers"""
    ff_mult: int = 2
    """feed-forward width multiple"""

    eval_every: int = 5
    """updates between validation runs (0: never)"""
    val_size: int = 32
    """seeded validation instances when instances/small/ is absent"""
    val_seed: int = 12345
    """seed of the validation set"""
    val_dir: str = "instances/small"
    """validation suite (with optima.csv) if it exists"""
    checkpoint_every: int = 1
    """updates between checkpoints"""

    @property
    def batch_size(self) -> int:
        return self.num_envs * self.num_steps

    @property
    def minibatch_size(self) -> int:
        return self.batch_size // self.num_minibatches

    @property
    def num_updates(self) -> int:
        return max(1, self.total_timesteps // self.batch_size)

    def env_config(self) -> EnvConfig:
        scale: Any = self.reward_scale if self.reward_scale == "rule" else float(self.reward_scale)
        return EnvConfig(max_agvs=self.max_agvs, max_tasks=self.max_tasks,
                         reward_mode="structured" if self.structured_reward else
                         ("log_terminal" if self.log_reward else "terminal") if self.terminal_reward else "objective",
                         reward_scale=scale, dynamic_penalty=self.dynamic_penalty, features=self.features,
                         hard_violation_cost=self.hard_violation_cost, feasibility_masks=self.feasibility_masks,
                         range_mask=self.range_mask or not self.feasibility_masks)  # off: the default MDP

    def policy_config(self) -> PolicyConfig:
        return PolicyConfig(d_model=self.d_model, num_heads=self.num_heads, num_layers=self.num_layers,
                            ff_mult=self.ff_mult, global_state=self.global_state,
                            arch="v2" if self.features == "v2r" else self.features)  # v2r: v2's network


def args_from_dict(doc: dict[str, Any], source: str | None = None) -> Args:
    """Build :class:`Args` from a config dict; unknown keys and wrong types are errors naming the key."""
    if not isinstance(doc, dict):
        raise InputError("config: expected a JSON object", source)
    known = {f.name: f for f in fields(Args)}
    kwargs = {}
    for key, value in doc.items():
        if key not in known:
            raise InputError(f"config: unknown key {key!r}", source)
        default = getattr(Args(), key)
        if isinstance(default, bool):
            ok = isinstance(value, bool)
        elif isinstance(default, int):
            ok = isinstance(value, int) and not isinstance(value, bool)
        elif isinstance(default, float):
            ok = isinstance(value, (int, float)) and not isinstance(value, bool)
            value = float(value) if ok else value
        else:
            ok = isinstance(value, str)
        if not ok:
            raise InputError(f"config: {key}: expected {type(default).__name__}, got {value!r}", source)
        kwargs[key] = value
    args = Args(**kwargs)
    if args.batch_size % args.num_minibatches:
        raise InputError(f"config: num_envs * num_steps ({args.batch_size}) must be divisible by "
                         f"num_minibatches ({args.num_minibatches})", source)
    from rl.sampling import SOURCES

    if args.sampler not in SOURCES:
        raise InputError(f"config: sampler: expected one of {SOURCES}, got {args.sampler!r}", source)
    if args.bc_teacher != "rule":
        from solvers import available

        if args.bc_teacher not in available():
            raise InputError(f"config: bc_teacher: expected 'rule' or a solver name, got {args.bc_teacher!r}", source)
    if not args.bc_teacher_time > 0:
        raise InputError(f"config: bc_teacher_time: must be > 0, got {args.bc_teacher_time!r}", source)
    if not 0.0 <= args.range_share <= 1.0:
        raise InputError(f"config: range_share: expected a probability in [0, 1], got {args.range_share!r}", source)
    from rl.env import FEATURE_SETS

    if args.features not in FEATURE_SETS:
        raise InputError(f"config: features: expected one of {FEATURE_SETS}, got {args.features!r}", source)
    if args.reward_scale != "rule":
        try:
            if not float(args.reward_scale) > 0:
                raise ValueError
        except ValueError:
            raise InputError(f"config: reward_scale: expected 'rule' or a number > 0, got {args.reward_scale!r}",
                             source) from None
    return args
