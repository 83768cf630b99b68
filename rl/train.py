"""IPPO: PPO with the paper's improvements, each behind a flag (CleanRL ``ppo.py`` style).

``hybrid-sched train --config FILE --out RUN_DIR [--resume]`` (or ``python -m rl.train_cli``;
the command line lives in :mod:`rl.train_cli`, loading a trained model in :mod:`rl.agent_io`). With every flag
off (``structured_reward``, ``dynamic_penalty``, ``kl_correction``,
``global_state``) this is plain masked PPO on the objective-difference reward.

Algorithm 1 of ``ippo.md`` with its fixes: each update collects
``num_envs x num_steps`` decisions from :class:`rl.env.DispatchVectorEnv`
(autoreset ``SAME_STEP``: ``dones[t]`` marks that ``obs[t]`` starts a new
episode, so GAE cuts there; the rollout is bootstrapped with the critic at its
end), computes GAE, runs ``update_epochs`` epochs of ``num_minibatches``
minibatches of the clipped surrogate with value loss, entropy bonus and (with
``kl_correction``) a ``beta * KL`` term plus early stop at ``target_kl``, then
updates the augmented-Lagrangian multipliers from the rollout-mean violation
of each constraint: ``lambda <- max(0, lambda + mu (c_bar - tol))``,
``mu <- min(mu_max, mu * scale)``. The multipliers reach the policy through
the dynamic-penalty reward only (never a second time in the loss).

The minibatch forwards (PPO and the warm start) go through
:func:`evaluate_grouped`: the samples are grouped by task count and each group
runs with its padding cut to its largest instance, which gives the same
log-probabilities, entropies, values and gradients as the full padding (up to
floating-point summation order; tested) with less work.

Every rollout starts from ``env.reset(seed=f(seed, update))`` and the
checkpoint holds weights, Adam state, multipliers and every RNG state, so
``--resume`` continues exactly where the last checkpoint left off.
"""

from __future__ import annotations

import csv
import dataclasses
import json
import logging
import random
import sys
import time
from dataclasses import asdict
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn
from torch.distributions import Categorical

from hybrid_sched.errors import HybridSchedError, InputError
from rl.checkpoint import load_checkpoint, model_state, restore_optimizer, save_checkpoint
from rl.config import Args, PolicyConfig, args_from_dict  # noqa: F401  (re-exported)
from rl.env import CONSTRAINTS, EPISODE_KEYS, DispatchVectorEnv
from rl.policy import Agent, make_agent, obs_to_tensors
from rl.sampling import SamplerSpec, sample_pool, source_pool

log = logging.getLogger(__name__)


class TrainingDivergedError(HybridSchedError, RuntimeError):
    """The loss or the gradient became NaN or exploded; the last good checkpoint is kept."""


# -- validation ---------------------------------------------------------------------
def validation_set(args: Args) -> tuple[list, list[float | None], list[float]]:
    """(instances, proven optima or None, rule objectives) of the validation suite."""
    from hybrid_sched.evaluator import evaluate
    from solvers.rule import dispatch_shortest_first

    folder = Path(args.val_dir)
    instances, optima = [], []
    if folder.is_dir() and any(folder.glob("*.json")):
        from hybrid_sched.instance import load_instance
        from hybrid_sched.references import read_optima  # the one reader of optima tables

        table = folder / "optima.csv"
        known = read_optima(table) if table.is_file() else {}
        for path in sorted(folder.glob("*.json")):
            try:
                ci = load_instance(path)
            except InputError:
                continue
            if ci.num_agvs > args.max_agvs * 4 or ci.num_tasks > args.max_tasks * 4:
                continue
            instances.append(ci)
            optima.append(known.get(ci.instance.name, known.get(path.stem)))
    if not instances:
        spec = SamplerSpec((args.task_min, args.task_max), (args.agv_min, args.agv_max), args.sampler,
                       args.range_share)
        instances = sample_pool(args.val_seed, args.val_size, spec)
        optima = [None] * len(instances)
    rule = [evaluate(ci, dispatch_shortest_first(ci)).objective for ci in instances]
    return instances, optima, rule


def validate(agent: Agent, args: Args, val) -> dict[str, float]:
    """Greedy decoding on the validation set: mean objective, ratio to rule, gap to proven optima."""
    from rl.decode import decode

    instances, optima, rule = val
    res = decode(agent, instances, args.env_config(), greedy=True, samples=0, seed=0)
    obj = np.array([r.objective for r in res])
    out = {"val/objective": float(obj.mean()), "val/rule_objective": float(np.mean(rule)),
           "val/ratio_to_rule": float(obj.mean() / max(1e-12, np.mean(rule)))}
    gaps = [(o - opt) / opt for o, opt in zip(obj, optima) if opt is not None and opt > 0]
    out["val/gap_to_optimum"] = float(np.mean(gaps)) if gaps else float("nan")
    agent.train()
    return out


# -- padding-trimmed forwards ---------------------------------------------------------------
def _trimmed(obs: dict[str, torch.Tensor], mask: torch.Tensor, n_agv: int, n_task: int):
    """The observation and action mask cut to the first ``n_agv`` AGV and ``n_task`` task tokens.

    Real tokens are a prefix (``agv_mask`` / ``task_mask``), padded tokens are masked
    out of attention and of the pointer, so a sample's logits over its real tasks
    and retire, its log-probabilities, entropy and value are the same as with the
    full padding (up to floating-point summation order). Retire moves from index
    ``max_tasks`` to ``n_task``.
    """
    out = dict(obs)
    out["agv"], out["agv_mask"] = obs["agv"][:, :n_agv], obs["agv_mask"][:, :n_agv]
    out["task"], out["task_mask"] = obs["task"][:, :n_task], obs["task_mask"][:, :n_task]
    return out, torch.cat([mask[:, :n_task], mask[:, -1:]], dim=1)


def evaluate_grouped(agent: Agent, obs: dict[str, torch.Tensor], action: torch.Tensor, mask: torch.Tensor,
                     bucket: int = 3):
    """``(log_prob, entropy, value, greedy_hit)`` of given actions, the samples grouped by task count.

    Samples whose real task count rounds up to the same multiple of ``bucket``
    share one forward with the padding cut to that group's largest instance;
    the outputs are put back in the input order (``greedy_hit``: the action is
    the argmax of the logits). Equal to one full-padding
    ``agent.get_action_and_value(obs, action, mask)`` up to floating-point
    summation order (a test holds them together), with a fraction of the
    attention and feed-forward work when the instances differ in size (the
    training pool has 3-20 tasks): on a 2,000-sample minibatch of the ``mix``
    pool, forward + backward took 0.78 s instead of 1.22 s (benchmarks/rl/training.md).
    """
    n_task = obs["task_mask"].sum(1)
    n_agv = obs["agv_mask"].sum(1)
    retire = mask.shape[1] - 1
    key = torch.clamp((n_task + bucket - 1) // bucket, min=1)
    parts_idx, lp, ent, val, hit = [], [], [], [], []
    for g in torch.unique(key).tolist():
        idx = torch.nonzero(key == g)[:, 0]
        nt = max(1, int(n_task[idx].max()))
        na = max(1, int(n_agv[idx].max()))
        o, m = _trimmed({k: v[idx] for k, v in obs.items()}, mask[idx], na, nt)
        a = torch.where(action[idx] == retire, nt, action[idx])
        logits, value = agent.logits(o, m)  # as in Agent.get_action_and_value
        dist = Categorical(logits=logits)
        parts_idx.append(idx)
        lp.append(dist.log_prob(a))
        ent.append(dist.entropy())
        val.append(value)
        hit.append(logits.detach().argmax(-1) == a)
    order = torch.argsort(torch.cat(parts_idx))
    return torch.cat(lp)[order], torch.cat(ent)[order], torch.cat(val)[order], torch.cat(hit)[order]


def _act(agent, obs: dict, mask: np.ndarray, enc: torch.Tensor | None, reset: np.ndarray | None):
    """Sample an action per slot: ``(action, log_prob, value, encodings)``. The ``v2`` policy's static
    encodings ``enc`` are kept across steps and recomputed only for the slots that started a new
    episode (``reset``; the weights do not change within a rollout)."""
    t_obs, t_mask = obs_to_tensors(obs), torch.as_tensor(mask)
    if isinstance(agent, Agent):
        action, logprob, _, value = agent.get_action_and_value(t_obs, mask=t_mask)
        return action, logprob, value, None
    if enc is None:
        enc = agent.encode(t_obs)
    elif reset is not None and reset.any():
        rows = torch.as_tensor(np.flatnonzero(reset))
        enc = enc.clone()
        enc[rows] = agent.encode({k: v[rows] for k, v in t_obs.items()})
    logits, value = agent.head(enc, t_obs, t_mask)
    dist = Categorical(logits=logits)
    action = dist.sample()
    return action, dist.log_prob(action), value, enc


def score_actions(agent, obs: dict[str, torch.Tensor], action: torch.Tensor, mask: torch.Tensor,
                  group: torch.Tensor):
    """``(log_prob, entropy, value, greedy_hit)`` of given actions: :func:`evaluate_grouped` for the ``v1``
    :class:`Agent`; for the ``v2`` :class:`rl.policy.ObjectiveAgent` one forward in which the samples of
    one pool instance (``group``) share one encoding of its static tokens."""
    if isinstance(agent, Agent):
        return evaluate_grouped(agent, obs, action, mask)
    logits, value = agent.logits(obs, mask, group)
    dist = Categorical(logits=logits)
    return dist.log_prob(action), dist.entropy(), value, logits.detach().argmax(-1) == action


# -- the run ----------------------------------------------------------------------------
def _rng_state(np_rng: np.random.Generator) -> dict[str, Any]:
    return {"numpy": np_rng.bit_generator.state, "torch": torch.get_rng_state().tolist(),
            "python": [random.getstate()[0], list(random.getstate()[1]), random.getstate()[2]]}


def _set_rng_state(np_rng: np.random.Generator, state: dict[str, Any]) -> None:
    np_rng.bit_generator.state = state["numpy"]
    torch.set_rng_state(torch.tensor(state["torch"], dtype=torch.uint8))
    v, internal, gauss = state["python"]
    random.setstate((v, tuple(internal), gauss))


def _rollout_seed(seed: int, update: int) -> int:
    return int(np.random.SeedSequence([seed, update]).generate_state(1)[0])


CSV_FIELDS = (["update", "global_step", "sps", "time/rollout_s", "time/update_s", "time/cpu_s",
               "time/validation_s"]
              + [f"episode/{k}" for k in EPISODE_KEYS] + ["episode/count"]
              + [f"lambda/{c}" for c in CONSTRAINTS] + ["mu"] + [f"violation/{c}" for c in CONSTRAINTS]
              + ["losses/pg", "losses/value", "losses/entropy", "losses/approx_kl", "losses/clipfrac",
                 "losses/explained_variance", "losses/epochs_run"]
              + ["val/objective", "val/rule_objective", "val/ratio_to_rule", "val/gap_to_optimum"])


def train(args: Args, out_dir: str | Path, *, resume: bool = False, progress: bool = True) -> Path:
    """Run (or resume) training into ``out_dir``; returns the path stem of the final model.

    Raises
    ------
    TrainingDivergedError
        On a NaN or exploding loss; ``out_dir/checkpoints/last`` stays the last good state.
    """
    out = Path(out_dir)
    ckpt = out / "checkpoints" / "last"
    torch.set_num_threads(args.torch_threads)
    np_rng = np.random.default_rng(args.seed)
    random.seed(args.seed)
    torch.manual_seed(args.seed)

    agent = make_agent(args.policy_config())
    optimizer = torch.optim.Adam(agent.parameters(), lr=args.learning_rate, eps=1e-5)
    lam = np.full(len(CONSTRAINTS), args.lambda0)
    mu = args.mu0
    start_update, global_step = 1, 0
    if resume:
        tensors, meta = load_checkpoint(ckpt)
        agent.load_state_dict(model_state(tensors))
        restore_optimizer(optimizer, tensors, meta)
        lam, mu = np.array(meta["multipliers"]["lambda"], dtype=float), float(meta["multipliers"]["mu"])
        start_update, global_step = int(meta["update"]) + 1, int(meta["global_step"])
        _set_rng_state(np_rng, meta["rng"])
        log.info("resuming %s at update %d (step %d)", out, start_update, global_step)
    elif ckpt.with_suffix(".json").exists():
        raise InputError(f"--out: {out} already holds a run; pass --resume to continue it", str(out))
    elif args.init_from:  # fine-tuning: the weights of another run, a fresh optimizer and multipliers
        from rl.checkpoint import resolve_model

        tensors, src_meta = load_checkpoint(resolve_model(args.init_from))
        try:
            agent.load_state_dict(model_state(tensors))
        except RuntimeError as exc:
            raise InputError(f"config: init_from: the checkpoint does not fit the network ({exc})".splitlines()[0],
                             args.init_from) from None
        if args.features == "v2r" and src_meta.get("config", {}).get("features") == "v2":
            from rl.features import RANGE_SLOT

            with torch.no_grad():  # v2 never read the range slot: start as the v2 policy, learn its weight
                agent.task_dyn[0].weight[:, RANGE_SLOT] = 0.0
            log.info("init_from: a v2 checkpoint; the range slot's input weights start at 0")
    out.mkdir(parents=True, exist_ok=True)
    (out / "config.json").write_text(json.dumps(asdict(args), indent=1) + "\n", encoding="utf-8")

    spec = SamplerSpec((args.task_min, args.task_max), (args.agv_min, args.agv_max), args.sampler,
                       args.range_share)
    pool = source_pool(args.source, args.seed, args.pool_size, spec) if args.source else \
        sample_pool(args.seed, args.pool_size, spec)
    log.info("training pool: %d instances from %s", len(pool), args.source or f"the {args.sampler} sampler")
    need_m, need_n = max(ci.num_agvs for ci in pool), max(ci.num_tasks for ci in pool)
    if need_m > args.max_agvs or need_n > args.max_tasks:  # a user's source may hold larger instances
        args = dataclasses.replace(args, max_agvs=max(args.max_agvs, need_m), max_tasks=max(args.max_tasks, need_n))
        log.info("padding grown to the source: max_agvs %d, max_tasks %d", args.max_agvs, args.max_tasks)
        (out / "config.json").write_text(json.dumps(asdict(args), indent=1) + "\n", encoding="utf-8")
    envs = DispatchVectorEnv(pool, args.num_envs, config=args.env_config())
    val = validation_set(args) if args.eval_every > 0 else None

    if not resume and args.bc_teacher != "rule":  # a solver's plans: a warm start worth having after init_from too
        bc = clone_teacher(agent, optimizer, pool, teacher_plans(pool, args, out), args, np_rng)
        (out / "bc.json").write_text(json.dumps(bc, indent=1) + "\n", encoding="utf-8")
        log.info("behaviour cloning on the %s teacher: %s", args.bc_teacher, bc)
    elif not resume and args.bc_steps > 0 and not args.init_from:
        bc = behaviour_clone(agent, optimizer, pool, args, np_rng)
        if val is not None:
            bc.update(validate(agent, args, val))
        (out / "bc.json").write_text(json.dumps(bc, indent=1) + "\n", encoding="utf-8")
        log.info("behaviour cloning: %s", bc)

    csv_path = out / "log.csv"
    rows: list[dict] = []
    if resume and csv_path.exists():
        with open(csv_path, newline="", encoding="utf-8") as fh:
            rows = [r for r in csv.DictReader(fh) if int(r["update"]) < start_update]
    with open(csv_path, "w", newline="", encoding="utf-8") as fh:
        writer = csv.DictWriter(fh, fieldnames=CSV_FIELDS)
        writer.writeheader()
        writer.writerows(rows)

    T, B = args.num_steps, args.num_envs
    space = envs.single_observation_space
    obs_buf = {k: np.zeros((T, B) + s.shape, dtype=s.dtype) for k, s in space.spaces.items()}
    mask_buf = np.zeros((T, B, args.max_tasks + 1), dtype=bool)
    actions = np.zeros((T, B), dtype=np.int64)
    groups = np.zeros((T, B), dtype=np.int64)  # the pool instance of each observation (shares its encoding)
    logprobs, rewards, values = np.zeros((T, B)), np.zeros((T, B)), np.zeros((T, B))
    dones = np.zeros((T, B))
    viol = np.zeros((T, B, len(CONSTRAINTS)))

    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=args.num_updates * args.batch_size, initial=global_step, unit="step", file=sys.stderr,
                   dynamic_ncols=True)
    for update in range(start_update, args.num_updates + 1):
        t0, cpu0 = time.perf_counter(), time.process_time()
        if args.anneal_lr:
            optimizer.param_groups[0]["lr"] = args.learning_rate * (1.0 - (update - 1.0) / args.num_updates)
        if args.dynamic_penalty:
            envs.set_multipliers(lam, mu)
        next_obs, info = envs.reset(seed=_rollout_seed(args.seed, update))
        next_done = np.zeros(B)
        episodes = {k: [] for k in EPISODE_KEYS}
        agent.eval()
        enc, term = None, None
        for step in range(T):
            for k in obs_buf:
                obs_buf[k][step] = next_obs[k]
            mask_buf[step] = info["action_mask"]
            groups[step] = envs.slot_instance
            dones[step] = next_done
            with torch.no_grad():
                action, logprob, value, enc = _act(agent, next_obs, info["action_mask"], enc,
                                                   None if step == 0 else term)
            actions[step], logprobs[step], values[step] = action.numpy(), logprob.numpy(), value[:, 0].numpy()
            next_obs, reward, term, trunc, info = envs.step(actions[step])
            rewards[step] = np.clip(reward, -args.reward_clip, args.reward_clip) if args.reward_clip > 0 else reward
            viol[step] = info["violations"]
            next_done = (term | trunc).astype(float)
            if "final_info" in info:
                fin = info["_final_info"]
                for k in EPISODE_KEYS:
                    episodes[k].extend(info["final_info"][k][fin].tolist())
        global_step += T * B
        t_rollout = time.perf_counter()

        # GAE (obs[t] with dones[t] = 1 starts a new episode)
        with torch.no_grad():
            next_value = agent.get_value(obs_to_tensors(next_obs))[:, 0].numpy()
        advantages = np.zeros((T, B))
        lastgaelam = np.zeros(B)
        for t in reversed(range(T)):
            if t == T - 1:
                nextnonterminal, nextvalues = 1.0 - next_done, next_value
            else:
                nextnonterminal, nextvalues = 1.0 - dones[t + 1], values[t + 1]
            delta = rewards[t] + args.gamma * nextvalues * nextnonterminal - values[t]
            lastgaelam = delta + args.gamma * args.gae_lambda * nextnonterminal * lastgaelam
            advantages[t] = lastgaelam
        returns = advantages + values

        b_obs = {k: torch.as_tensor(v.reshape((T * B,) + v.shape[2:])) for k, v in obs_buf.items()}
        b_mask = torch.as_tensor(mask_buf.reshape(T * B, -1))
        b_actions = torch.as_tensor(actions.reshape(-1))
        b_groups = torch.as_tensor(groups.reshape(-1))
        b_logprobs = torch.as_tensor(logprobs.reshape(-1), dtype=torch.float32)
        b_adv = torch.as_tensor(advantages.reshape(-1), dtype=torch.float32)
        b_returns = torch.as_tensor(returns.reshape(-1), dtype=torch.float32)
        b_values = values.reshape(-1)

        agent.train()
        clipfracs, approx_kl, epochs_run = [], torch.zeros(()), 0
        pg_loss = v_loss = entropy_loss = torch.zeros(())
        for epoch in range(args.update_epochs):
            perm = np_rng.permutation(args.batch_size)
            for start in range(0, args.batch_size, args.minibatch_size):
                mb = torch.as_tensor(perm[start:start + args.minibatch_size])
                newlogprob, entropy, newvalue, _ = score_actions(
                    agent, {k: v[mb] for k, v in b_obs.items()}, b_actions[mb], b_mask[mb], b_groups[mb])
                logratio = newlogprob - b_logprobs[mb]
                ratio = logratio.exp()
                with torch.no_grad():
                    clipfracs.append(((ratio - 1.0).abs() > args.clip_coef).float().mean().item())
                approx_kl_t = ((ratio - 1) - logratio).mean()  # k3 estimator, differentiable
                approx_kl = approx_kl_t.detach()
                mb_adv = b_adv[mb]
                if args.norm_adv:
                    mb_adv = (mb_adv - mb_adv.mean()) / (mb_adv.std() + 1e-8)
                pg_loss = torch.max(-mb_adv * ratio,
                                    -mb_adv * torch.clamp(ratio, 1 - args.clip_coef, 1 + args.clip_coef)).mean()
                v_loss = 0.5 * ((newvalue[:, 0] - b_returns[mb]) ** 2).mean()
                entropy_loss = entropy.mean()
                loss = pg_loss - args.ent_coef * entropy_loss + args.vf_coef * v_loss
                if args.kl_correction:
                    loss = loss + args.kl_coef * approx_kl_t
                optimizer.zero_grad()
                loss.backward()
                grad_norm = nn.utils.clip_grad_norm_(agent.parameters(), args.max_grad_norm)
                if not (torch.isfinite(loss) and torch.isfinite(grad_norm)) or \
                        abs(loss.item()) > args.loss_limit or grad_norm.item() > args.loss_limit:
                    where = f"{ckpt} (update {start_update - 1 if update == start_update else update - 1})"
                    raise TrainingDivergedError(
                        f"training diverged at update {update}, epoch {epoch}: loss {loss.item():.6g}, "
                        f"gradient norm {grad_norm.item():.6g}; the last good checkpoint is {where}")
                optimizer.step()
            epochs_run = epoch + 1
            if args.kl_correction and approx_kl.item() > args.target_kl:
                break

        # Augmented-Lagrangian multipliers from the rollout-mean violations.
        c_bar = viol.reshape(-1, len(CONSTRAINTS)).mean(axis=0)
        lam = np.maximum(0.0, lam + mu * (c_bar - args.tolerance))
        mu = min(args.mu_max, mu * args.mu_scale)

        t_update = time.perf_counter()
        var_y = np.var(returns)
        explained = float("nan") if var_y == 0 else 1 - np.var(returns.reshape(-1) - b_values) / var_y
        row: dict[str, Any] = {"update": update, "global_step": global_step,
                               "sps": round(T * B / (time.perf_counter() - t0), 1)}
        for k in EPISODE_KEYS:
            row[f"episode/{k}"] = float(np.mean(episodes[k])) if episodes[k] else float("nan")
        row["episode/count"] = len(episodes["return"])
        for i, c in enumerate(CONSTRAINTS):
            row[f"lambda/{c}"] = float(lam[i])
            row[f"violation/{c}"] = float(c_bar[i])
        row["mu"] = mu
        row.update({"losses/pg": pg_loss.item(), "losses/value": v_loss.item(),
                    "losses/entropy": entropy_loss.item(), "losses/approx_kl": approx_kl.item(),
                    "losses/clipfrac": float(np.mean(clipfracs)), "losses/explained_variance": explained,
                    "losses/epochs_run": epochs_run})
        row["time/rollout_s"], row["time/update_s"] = round(t_rollout - t0, 2), round(t_update - t_rollout, 2)
        row["time/cpu_s"] = round(time.process_time() - cpu0, 2)  # this process's CPU seconds (shared machine)
        if val is not None and (update % args.eval_every == 0 or update == args.num_updates):
            row.update(validate(agent, args, val))
            row["time/validation_s"] = round(time.perf_counter() - t_update, 2)
        with open(csv_path, "a", newline="", encoding="utf-8") as fh:
            csv.DictWriter(fh, fieldnames=CSV_FIELDS).writerow(row)
        if update % args.checkpoint_every == 0 or update == args.num_updates:
            meta = {"config": asdict(args), "update": update, "global_step": global_step,
                    "multipliers": {"lambda": lam.tolist(), "mu": mu, "constraints": list(CONSTRAINTS)},
                    "rng": _rng_state(np_rng)}
            save_checkpoint(ckpt, agent, meta, optimizer)
        if bar is not None:
            bar.update(T * B)
            bar.set_postfix({"steps/s": row["sps"], "rel_obj": f"{row['episode/rel_objective']:.3f}",
                             "val": f"{row.get('val/ratio_to_rule', float('nan')):.3f}"})
        log.info("update %d: %s", update, row)
    if bar is not None:
        bar.close()
    final = out / "model"
    save_checkpoint(final, agent, {"config": asdict(args), "update": args.num_updates, "global_step": global_step,
                                   "multipliers": {"lambda": lam.tolist(), "mu": mu,
                                                   "constraints": list(CONSTRAINTS)}})
    try:
        from rl.plots import plot_training

        plot_training(csv_path, out / "curves.png")
    except ImportError:  # matplotlib is optional at run time
        log.warning("matplotlib missing: no curves.png")
    return final


def behaviour_clone(agent: Agent, optimizer: torch.optim.Optimizer, pool, args: Args,
                    np_rng: np.random.Generator) -> dict[str, float]:
    """Warm start on the shortest-distance-first rule (ippo.md: Eq. 8-10 as behaviour cloning).

    Rolls the rule out in the vector env for ``bc_steps`` decisions, then fits
    the actor by cross-entropy on the rule's actions and the critic on the
    discounted returns of those episodes (same reward as PPO).
    """
    slots = 64
    T = max(1, args.bc_steps // slots)
    envs = DispatchVectorEnv(pool, slots, config=dataclasses.replace(args.env_config(), dynamic_penalty=False))
    obs, info = envs.reset(seed=_rollout_seed(args.seed, 0))
    space = envs.single_observation_space
    obs_buf = {k: np.zeros((T, slots) + sp.shape, dtype=sp.dtype) for k, sp in space.spaces.items()}
    masks = np.zeros((T, slots, args.max_tasks + 1), dtype=bool)
    acts = np.zeros((T, slots), dtype=np.int64)
    grp = np.zeros((T, slots), dtype=np.int64)
    rew, done = np.zeros((T, slots)), np.zeros((T, slots))
    for t in range(T):
        for k in obs_buf:
            obs_buf[k][t] = obs[k]
        masks[t] = info["action_mask"]
        acts[t] = envs.rule_actions()
        grp[t] = envs.slot_instance
        obs, r, term, _, info = envs.step(acts[t])
        rew[t] = np.clip(r, -args.reward_clip, args.reward_clip) if args.reward_clip > 0 else r
        done[t] = term
    ret, running = np.zeros((T, slots)), np.zeros(slots)
    for t in reversed(range(T)):
        running = rew[t] + args.gamma * running * (1.0 - done[t])
        ret[t] = running
    n = T * slots
    b_obs = {k: v.reshape((n,) + v.shape[2:]) for k, v in obs_buf.items()}
    return _fit_clone(agent, optimizer, b_obs, masks.reshape(n, -1), acts.reshape(-1), grp.reshape(-1),
                      ret.reshape(-1), args, np_rng)


def read_teacher_plans(path: Path, pool, args: Args) -> dict[int, tuple[tuple[int, ...], ...]]:
    """The plans in ``path`` (``teacher.jsonl``) of ``args``'s teacher and time, by pool index, for the pool
    instances they name (a smaller pool's plans are its first instances' plans)."""
    plans: dict[int, tuple] = {}
    if path.exists():
        for line in path.read_text(encoding="utf-8").splitlines():
            rec = json.loads(line)
            if (rec["teacher"] == args.bc_teacher and rec.get("time_s") == args.bc_teacher_time
                    and rec["index"] < len(pool) and rec["instance"] == pool[rec["index"]].instance.name):
                plans[rec["index"]] = tuple(tuple(r) for r in rec["routes"])
    return plans


def teacher_plans(pool, args: Args, out: Path, *, indices=None,
                  name: str = "teacher.jsonl") -> list[tuple[tuple[int, ...], ...]]:
    """The ``bc_teacher`` solver's plan (task indices per AGV) of every pool instance (or of ``indices`` only),
    ``bc_teacher_time`` seconds each, appended to ``OUT/NAME`` as they come: a rerun reads the plans there (of the
    same teacher, time and instance) and solves only the rest. ``benchmarks/rl-range-features/teacher_plans.py``
    splits a pool's plans over processes, each with its own file."""
    from solvers import Budget, get_solver

    path = out / name
    plans = read_teacher_plans(path, pool, args)
    wanted = range(len(pool)) if indices is None else indices
    todo = [i for i in wanted if i not in plans]
    solver = get_solver(args.bc_teacher) if todo else None
    t0 = time.perf_counter()
    with open(path, "a", encoding="utf-8") as fh:
        for done, i in enumerate(todo, 1):
            ci = pool[i]
            sol = solver.solve(ci, Budget(time_limit_s=args.bc_teacher_time, workers=1), seed=args.seed + i)
            if sol.routes is None or sum(len(r) for r in sol.routes) != len(ci.instance.tasks):
                raise RuntimeError(f"teacher {args.bc_teacher} has no plan of every task of {ci.instance.name} "
                                   f"in {args.bc_teacher_time} s (status {sol.status}): raise bc_teacher_time")
            routes = tuple(tuple(int(j) for j in r) for r in sol.routes)
            plans[i] = routes
            fh.write(json.dumps({"index": i, "instance": ci.instance.name, "teacher": args.bc_teacher,
                                 "time_s": args.bc_teacher_time, "objective": sol.objective, "routes": routes}) + "\n")
            fh.flush()
            if done % 100 == 0 or done == len(todo):
                log.info("teacher %s: %d of %d plans (%.0f s)", args.bc_teacher, done, len(todo),
                         time.perf_counter() - t0)
    return [plans[i] for i in wanted]


def teacher_decisions(pool, plans, args: Args) -> tuple[dict, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Every decision of the teacher's plans replayed in the MDP (the decoding one: no feasibility masks): each
    decider takes the next task of its route, or retires when its route is done. ``(obs, masks, actions,
    instance index, discounted return)`` per decision, the returns of the training reward."""
    cfg = dataclasses.replace(args.env_config(), dynamic_penalty=False, feasibility_masks=False)
    N = cfg.max_tasks
    rec: dict[str, list] = {"obs": [], "mask": [], "act": [], "grp": [], "ret": []}
    for lo in range(0, len(pool), 64):
        idx = np.arange(lo, min(lo + 64, len(pool)))
        B = len(idx)
        envs = DispatchVectorEnv(pool, B, config=cfg)
        obs, info = envs.reset(seed=_rollout_seed(args.seed, lo), options={"instances": idx})
        nxt = np.zeros((B, cfg.max_agvs), dtype=np.int64)
        live = np.ones(B, dtype=bool)
        steps: list[tuple] = []
        while live.any():
            d = obs["decider"]
            acts = envs.rule_actions()
            for r in np.flatnonzero(live).tolist():
                route = plans[idx[r]][d[r]]
                k = nxt[r, d[r]]
                acts[r] = route[k] if k < len(route) else N
                if not info["action_mask"][r, acts[r]]:
                    raise RuntimeError(f"teacher plan of {pool[idx[r]].instance.name}: action {acts[r]} not allowed")
            rows = np.flatnonzero(live)
            steps.append((rows, {k: v[rows].copy() for k, v in obs.items()}, info["action_mask"][rows].copy(),
                          acts[rows].copy()))
            obs, rew, term, _, info = envs.step(acts)
            nxt[rows, d[rows]] += acts[rows] != N
            steps[-1] += (rew[rows].copy(),)
            live &= ~term
        running = np.zeros(B)
        rets = []
        for rows, _, _, _, r in reversed(steps):  # the return of each decision
            running[rows] = r + args.gamma * running[rows]
            rets.append(running[rows].copy())
        for (rows, o, m, a, _), g in zip(steps, reversed(rets)):  # in the order of the decisions
            rec["ret"].append(g)
            rec["obs"].append(o)
            rec["mask"].append(m)
            rec["act"].append(a)
            rec["grp"].append(idx[rows])
    b_obs = {k: np.concatenate([o[k] for o in rec["obs"]]) for k in rec["obs"][0]}
    return (b_obs, np.concatenate(rec["mask"]), np.concatenate(rec["act"]), np.concatenate(rec["grp"]),
            np.concatenate(rec["ret"]))


def clone_teacher(agent, optimizer: torch.optim.Optimizer, pool, plans, args: Args,
                  np_rng: np.random.Generator) -> dict[str, float]:
    """Behaviour cloning on a solver's plans (:func:`teacher_decisions`), ``bc_epochs`` epochs."""
    b_obs, masks, acts, grp, ret = teacher_decisions(pool, plans, args)
    return _fit_clone(agent, optimizer, b_obs, masks, acts, grp, ret, args, np_rng)


def _fit_clone(agent, optimizer: torch.optim.Optimizer, obs: dict, masks: np.ndarray, acts: np.ndarray,
               grp: np.ndarray, ret: np.ndarray, args: Args, np_rng: np.random.Generator) -> dict[str, float]:
    """Cross-entropy on the demonstrated actions + value regression on their returns, ``bc_epochs`` epochs."""
    n = len(acts)
    b_obs = {k: torch.as_tensor(v) for k, v in obs.items()}
    b_mask = torch.as_tensor(masks)
    b_act = torch.as_tensor(acts)
    b_grp = torch.as_tensor(grp)
    b_ret = torch.as_tensor(ret, dtype=torch.float32)
    agent.train()
    mb_size = max(1, args.minibatch_size)
    ce = acc = torch.zeros(())
    for _ in range(args.bc_epochs):
        perm = np_rng.permutation(n)
        for start in range(0, n, mb_size):
            mb = torch.as_tensor(perm[start:start + mb_size])
            logprob, _, value, hit = score_actions(agent, {k: v[mb] for k, v in b_obs.items()}, b_act[mb],
                                                   b_mask[mb], b_grp[mb])
            ce = -logprob.mean()  # cross-entropy on the rule's actions
            loss = ce + args.vf_coef * 0.5 * ((value[:, 0] - b_ret[mb]) ** 2).mean()
            optimizer.zero_grad()
            loss.backward()
            nn.utils.clip_grad_norm_(agent.parameters(), args.max_grad_norm)
            optimizer.step()
            acc = hit.float().mean()
    return {"bc/decisions": n, "bc/cross_entropy": float(ce.item()), "bc/accuracy": float(acc.item())}
