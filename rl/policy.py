"""The attention policy: a transformer encoder over AGV and task tokens, a pointer head, a critic.

Tokens are one global token, one retire token, ``max_agvs`` AGV tokens and
``max_tasks`` task tokens; padded tokens are masked out of attention
(``src_key_padding_mask``), so one network serves any number of AGVs and tasks
up to the padding size. The deciding AGV's encoded token queries the task
tokens and the retire token (pointer-style: ``C tanh(q . k / sqrt(d))``,
Attention Model), masked by the action mask; the critic reads the mean of the
encoded real tokens with the decider's token.

``global_state=False`` is the ablation without the paper's global state
awareness: the deciding AGV sees only its own token, the task tokens and the
episode features (every other AGV token is masked out).
"""

from __future__ import annotations

import math

import torch
from torch import nn
from torch.distributions import Categorical

from rl.config import PolicyConfig  # noqa: F401  (re-exported)
from rl.env import AGV_FEATURES, GLOBAL_FEATURES, TASK_FEATURES


def _layer_init(layer: nn.Linear, std: float = math.sqrt(2), bias: float = 0.0) -> nn.Linear:
    nn.init.orthogonal_(layer.weight, std)
    nn.init.constant_(layer.bias, bias)
    return layer


class Agent(nn.Module):
    """Actor and critic over the observation dict of :mod:`rl.env` (CleanRL interface).

    ``obs`` is a dict of tensors with a leading batch axis: ``agv`` (B, M, Fa),
    ``task`` (B, N, Ft), ``glob`` (B, G), ``agv_mask`` (B, M), ``task_mask``
    (B, N), ``decider`` (B,); ``mask`` is the action mask (B, N + 1), retire last.
    """

    def __init__(self, cfg: PolicyConfig | None = None) -> None:
        super().__init__()
        if cfg is None:
            cfg = PolicyConfig()
        self.cfg = cfg
        d = cfg.d_model
        self.agv_embed = nn.Linear(AGV_FEATURES, d)
        self.task_embed = nn.Linear(TASK_FEATURES, d)
        self.glob_embed = nn.Linear(GLOBAL_FEATURES, d)
        self.retire = nn.Parameter(torch.randn(d) * 0.1)
        layer = nn.TransformerEncoderLayer(d, cfg.num_heads, cfg.ff_mult * d, dropout=0.0, batch_first=True,
                                           norm_first=True)
        self.encoder = nn.TransformerEncoder(layer, cfg.num_layers, enable_nested_tensor=False)
        self.norm = nn.LayerNorm(d)
        self.query = nn.Linear(2 * d, d)
        self.key = nn.Linear(d, d)
        self.critic = nn.Sequential(_layer_init(nn.Linear(3 * d, d)), nn.Tanh(), _layer_init(nn.Linear(d, d)),
                                    nn.Tanh(), _layer_init(nn.Linear(d, 1), std=1.0))

    def _encode(self, obs: dict[str, torch.Tensor]):
        """Encoded tokens: (global (B, d), retire (B, d), AGVs (B, M, d), tasks (B, N, d), decider (B, d), pad)."""
        agv, task = obs["agv"], obs["task"]
        B, M = agv.shape[:2]
        rows = torch.arange(B)
        dec = obs["decider"].long()
        agv_real = obs["agv_mask"].bool()
        if not self.cfg.global_state:
            agv_real = torch.zeros_like(agv_real)
            agv_real[rows, dec] = True
        task_real = obs["task_mask"].bool()
        tokens = torch.cat([self.glob_embed(obs["glob"])[:, None], self.retire.expand(B, 1, -1),
                            self.agv_embed(agv), self.task_embed(task)], dim=1)
        always = torch.ones(B, 2, dtype=torch.bool)
        real = torch.cat([always, agv_real, task_real], dim=1)
        h = self.norm(self.encoder(tokens, src_key_padding_mask=~real))
        h_agv, h_task = h[:, 2:2 + M], h[:, 2 + M:]
        return h[:, 0], h[:, 1], h_agv, h_task, h_agv[rows, dec], real

    def _value(self, h_glob, h_dec, h, real) -> torch.Tensor:
        w = real.float()[:, :, None]
        pooled = (h * w).sum(1) / w.sum(1)
        return self.critic(torch.cat([pooled, h_dec, h_glob], dim=-1))

    def get_value(self, obs: dict[str, torch.Tensor]) -> torch.Tensor:
        """Critic value (B, 1)."""
        h_glob, h_ret, h_agv, h_task, h_dec, real = self._encode(obs)
        h = torch.cat([h_glob[:, None], h_ret[:, None], h_agv, h_task], dim=1)
        return self._value(h_glob, h_dec, h, real)

    def logits(self, obs: dict[str, torch.Tensor], mask: torch.Tensor):
        """Masked pointer logits (B, N + 1) and the value (B, 1)."""
        h_glob, h_ret, h_agv, h_task, h_dec, real = self._encode(obs)
        q = self.query(torch.cat([h_dec, h_glob], dim=-1))  # (B, d)
        k = self.key(torch.cat([h_task, h_ret[:, None]], dim=1))  # (B, N + 1, d), retire last
        score = torch.einsum("bd,bnd->bn", q, k) / math.sqrt(self.cfg.d_model)
        logits = self.cfg.tanh_clip * torch.tanh(score)
        logits = logits.masked_fill(~mask.bool(), torch.finfo(logits.dtype).min)
        h = torch.cat([h_glob[:, None], h_ret[:, None], h_agv, h_task], dim=1)
        return logits, self._value(h_glob, h_dec, h, real)

    def get_action_and_value(self, obs: dict[str, torch.Tensor], action: torch.Tensor | None = None,
                             mask: torch.Tensor | None = None, greedy: bool = False):
        """``(action, log_prob, entropy, value)``; samples (or argmax with ``greedy``) when ``action`` is None."""
        if mask is None:
            raise ValueError("get_action_and_value: the action mask is required")
        logits, value = self.logits(obs, mask)
        dist = Categorical(logits=logits)
        if action is None:
            action = logits.argmax(dim=-1) if greedy else dist.sample()
        return action, dist.log_prob(action), dist.entropy(), value


def obs_to_tensors(obs: dict, device: str | torch.device = "cpu") -> dict[str, torch.Tensor]:
    """Numpy observation batch to tensors."""
    return {k: torch.as_tensor(v, device=device) for k, v in obs.items()}


class ObjectiveAgent(nn.Module):
    """The objective-aware policy over the ``v2`` observation (:mod:`rl.features`): encode once, decode per step.

    The static tokens (one global token with the objective weights and constraint
    modes, one retire token, the AGVs, the tasks) go through the transformer
    encoder once per instance (:meth:`encode`); each decision adds the dynamic
    features to the cached tokens (a two-layer MLP for AGVs and tasks, a linear
    map for the global token), the deciding AGV with the global token forms the
    context, one multi-head glimpse over the pending tasks, the AGVs and the
    retire token refines it, and the pointer ``C tanh(q . k / sqrt(d))`` scores
    the tasks and retiring (Attention Model / POMO decoder). The critic reads the
    mean of the real task tokens, the decider and the global token.
    """

    def __init__(self, cfg: PolicyConfig | None = None) -> None:
        super().__init__()
        from rl import features as f

        if cfg is None:
            cfg = PolicyConfig(arch="v2")
        self.cfg = cfg
        d = cfg.d_model
        self.glob_embed = nn.Linear(f.GLOBAL_STATIC, d)
        self.agv_embed = nn.Linear(f.AGV_STATIC, d)
        self.task_embed = nn.Linear(f.TASK_STATIC, d)
        self.retire = nn.Parameter(torch.randn(d) * 0.1)
        layer = nn.TransformerEncoderLayer(d, cfg.num_heads, cfg.ff_mult * d, dropout=0.0, batch_first=True,
                                           norm_first=True)
        self.encoder = nn.TransformerEncoder(layer, cfg.num_layers, enable_nested_tensor=False)
        self.norm = nn.LayerNorm(d)
        self.agv_dyn = nn.Sequential(nn.Linear(f.AGV_DYNAMIC, d), nn.ReLU(), nn.Linear(d, d))
        self.task_dyn = nn.Sequential(nn.Linear(f.TASK_DYNAMIC, d), nn.ReLU(), nn.Linear(d, d))
        self.glob_dyn = nn.Linear(f.GLOBAL_DYNAMIC, d)
        self.context = nn.Linear(2 * d, d)
        self.glimpse_kv = nn.Linear(d, 2 * d)
        self.glimpse_out = nn.Linear(d, d)
        self.key = nn.Linear(d, d)
        self.critic = nn.Sequential(_layer_init(nn.Linear(3 * d, d)), nn.Tanh(), _layer_init(nn.Linear(d, d)),
                                    nn.Tanh(), _layer_init(nn.Linear(d, 1), std=1.0))

    def encode(self, obs: dict[str, torch.Tensor]) -> torch.Tensor:
        """Encoded static tokens (B, 2 + M + N, d): global, retire, AGVs, tasks."""
        B = obs["agv_s"].shape[0]
        tokens = torch.cat([self.glob_embed(obs["glob_s"])[:, None], self.retire.expand(B, 1, -1),
                            self.agv_embed(obs["agv_s"]), self.task_embed(obs["task_s"])], dim=1)
        real = torch.cat([torch.ones(B, 2, dtype=torch.bool), obs["agv_mask"].bool(), obs["task_mask"].bool()], 1)
        return self.norm(self.encoder(tokens, src_key_padding_mask=~real))

    def _encode_grouped(self, obs: dict[str, torch.Tensor], group: torch.Tensor | None) -> torch.Tensor:
        """:meth:`encode` once per distinct ``group`` id (samples of one instance share it)."""
        if group is None:
            return self.encode(obs)
        uniq, inv = torch.unique(group, return_inverse=True)
        first = torch.full((len(uniq),), len(group), dtype=torch.long)
        first = first.scatter_reduce(0, inv, torch.arange(len(group)), reduce="amin")
        static = {k: obs[k][first] for k in ("glob_s", "agv_s", "task_s", "agv_mask", "task_mask")}
        return self.encode(static)[inv]

    def head(self, h: torch.Tensor, obs: dict[str, torch.Tensor], mask: torch.Tensor):
        """Masked pointer logits (B, N + 1) and value (B, 1) from encoded tokens ``h`` and the dynamic features."""
        M = obs["agv_d"].shape[1]
        B, N = mask.shape[0], mask.shape[1] - 1
        rows = torch.arange(B)
        d, H = self.cfg.d_model, self.cfg.num_heads
        h_glob = h[:, 0] + self.glob_dyn(obs["glob_d"])
        h_ret = h[:, 1]
        h_agv = h[:, 2:2 + M] + self.agv_dyn(obs["agv_d"])
        h_task = h[:, 2 + M:] + self.task_dyn(obs["task_d"])
        h_dec = h_agv[rows, obs["decider"].long()]
        q0 = self.context(torch.cat([h_dec, h_glob], dim=-1))
        tokens = torch.cat([h_task, h_agv, h_ret[:, None]], dim=1)  # (B, N + M + 1, d)
        seen = torch.cat([mask[:, :N].bool(), obs["agv_mask"].bool(), torch.ones(B, 1, dtype=torch.bool)], dim=1)
        k, v = self.glimpse_kv(tokens).split(d, dim=-1)
        hd = d // H
        score = torch.einsum("bhe,bthe->bht", q0.view(B, H, hd), k.view(B, -1, H, hd)) / math.sqrt(hd)
        att = torch.softmax(score.masked_fill(~seen[:, None, :], float("-inf")), dim=-1)
        g = torch.einsum("bht,bthe->bhe", att, v.view(B, -1, H, hd)).reshape(B, d)
        q = q0 + self.glimpse_out(g)
        pk = self.key(torch.cat([h_task, h_ret[:, None]], dim=1))
        logits = self.cfg.tanh_clip * torch.tanh(torch.einsum("bd,bnd->bn", q, pk) / math.sqrt(d))
        logits = logits.masked_fill(~mask.bool(), torch.finfo(logits.dtype).min)
        w = obs["task_mask"].float()[:, :, None]
        pooled = (h_task * w).sum(1) / w.sum(1).clamp_min(1.0)
        return logits, self.critic(torch.cat([pooled, h_dec, h_glob], dim=-1))

    def logits(self, obs: dict[str, torch.Tensor], mask: torch.Tensor, group: torch.Tensor | None = None):
        """Masked pointer logits (B, N + 1) and the value (B, 1); ``group`` shares the encoding (see above)."""
        return self.head(self._encode_grouped(obs, group), obs, mask)

    def get_value(self, obs: dict[str, torch.Tensor], group: torch.Tensor | None = None) -> torch.Tensor:
        """Critic value (B, 1)."""
        N = obs["task_mask"].shape[1]
        pending = ~obs["task_d"][..., 0].bool() & obs["task_mask"].bool()  # slot 9 is the range price in v2r
        mask = torch.cat([pending, torch.ones(len(obs["decider"]), 1, dtype=torch.bool)], 1)
        return self.logits(obs, mask[:, :N + 1], group)[1]

    def get_action_and_value(self, obs: dict[str, torch.Tensor], action: torch.Tensor | None = None,
                             mask: torch.Tensor | None = None, greedy: bool = False,
                             group: torch.Tensor | None = None):
        """``(action, log_prob, entropy, value)``; samples (or argmax with ``greedy``) when ``action`` is None."""
        if mask is None:
            raise ValueError("get_action_and_value: the action mask is required")
        logits, value = self.logits(obs, mask, group)
        dist = Categorical(logits=logits)
        if action is None:
            action = logits.argmax(dim=-1) if greedy else dist.sample()
        return action, dist.log_prob(action), dist.entropy(), value


def make_agent(cfg: PolicyConfig) -> nn.Module:
    """The policy network of ``cfg.arch``: :class:`Agent` (``v1``) or :class:`ObjectiveAgent` (``v2``)."""
    return ObjectiveAgent(cfg) if cfg.arch == "v2" else Agent(cfg)
