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
