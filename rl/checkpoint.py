"""Checkpoints: safetensors for tensors, JSON for everything else; never pickle.

A checkpoint ``STEM`` is two files: ``STEM.safetensors`` (model weights,
optionally the Adam state under ``optim/...``) and ``STEM.json`` (config,
step, multipliers, RNG states). Both are written to a temporary file in the
same folder and moved into place with :func:`os.replace`, so a crash never
leaves a half-written checkpoint. Loading goes through
:func:`safetensors.torch.load_file` (or :func:`safetensors.numpy.load_file`,
:func:`load_checkpoint_arrays`, which never imports torch) and the guarded
JSON reader :func:`hybrid_sched.jsonio.read_json_file` only: a pickle
payload is refused without being run.
Torch is imported only by the functions that need it (writing, torch
tensors, the optimizer state).
"""

from __future__ import annotations

import json
import os
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any

from safetensors import SafetensorError

from hybrid_sched.errors import InputError
from hybrid_sched.jsonio import read_json_file

if TYPE_CHECKING:
    import numpy as np
    import torch

FORMAT = "hybrid-sched/rl-checkpoint@1"


class CheckpointError(InputError):
    """A checkpoint that cannot be read (missing, not safetensors, inconsistent)."""


def _atomic_write(path: Path, write) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    os.close(fd)
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(tmp, 0o666 & ~umask)  # mkstemp creates 0600; a checkpoint is an ordinary file
    try:
        write(tmp)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def _optim_tensors(optimizer: torch.optim.Optimizer) -> tuple[dict[str, torch.Tensor], dict[str, Any]]:
    """Adam state as named tensors plus its JSON-able remainder."""
    import torch

    sd = optimizer.state_dict()
    tensors: dict[str, torch.Tensor] = {}
    scalars: dict[str, Any] = {"param_groups": sd["param_groups"], "state": {}}
    for idx, st in sd["state"].items():
        scalars["state"][str(idx)] = {}
        for key, val in st.items():
            if torch.is_tensor(val):
                tensors[f"optim/{idx}/{key}"] = val.detach().clone().contiguous()
            else:
                scalars["state"][str(idx)][key] = val
    return tensors, scalars


def save_checkpoint(stem: str | os.PathLike, model: torch.nn.Module, meta: dict[str, Any],
                    optimizer: torch.optim.Optimizer | None = None) -> None:
    """Write ``stem.safetensors`` and ``stem.json`` atomically (weights first, then metadata)."""
    from safetensors.torch import save_file

    stem = Path(stem)
    tensors = {f"model/{k}": v.detach().clone().contiguous() for k, v in model.state_dict().items()}
    doc = dict(meta, format=FORMAT)
    if optimizer is not None:
        opt_tensors, opt_rest = _optim_tensors(optimizer)
        tensors.update(opt_tensors)
        doc["optimizer"] = opt_rest
    _atomic_write(stem.with_suffix(".safetensors"), lambda p: save_file(tensors, p))

    def write_json(p: str) -> None:
        with open(p, "w", encoding="utf-8") as fh:
            json.dump(doc, fh, indent=1, allow_nan=False)

    _atomic_write(stem.with_suffix(".json"), write_json)


def load_checkpoint(stem: str | os.PathLike) -> tuple[dict[str, torch.Tensor], dict[str, Any]]:
    """Read a checkpoint as torch tensors without unpickling anything.

    Returns
    -------
    tuple
        ``(tensors, meta)``: every tensor by name and the JSON metadata.

    Raises
    ------
    CheckpointError
        When a file is missing, is not safetensors / JSON, or has another format.
    """
    from safetensors.torch import load_file

    return _load(stem, load_file)


def load_checkpoint_arrays(stem: str | os.PathLike) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
    """:func:`load_checkpoint` with numpy arrays (:func:`safetensors.numpy.load_file`); never imports torch."""
    from safetensors.numpy import load_file

    return _load(stem, load_file)


def _load(stem: str | os.PathLike, load_file: Callable[[str], dict]) -> tuple[dict, dict[str, Any]]:
    stem = Path(stem)
    if stem.suffix in (".safetensors", ".json"):
        stem = stem.with_suffix("")
    weights, meta_path = stem.with_suffix(".safetensors"), stem.with_suffix(".json")
    for p in (weights, meta_path):
        if not p.is_file():
            raise CheckpointError("checkpoint: file does not exist", str(p))
    try:
        tensors = load_file(str(weights))
    except (SafetensorError, OSError, ValueError) as exc:
        raise CheckpointError(f"checkpoint: not a safetensors file ({exc}); "
                              "checkpoints are never unpickled", str(weights)) from None
    try:
        meta = read_json_file(meta_path)  # the guarded reader of every JSON file: caps, finite numbers, unique keys
    except InputError as exc:
        raise CheckpointError(f"checkpoint: {exc.message}", exc.source) from None
    if not isinstance(meta, dict) or meta.get("format") != FORMAT:
        raise CheckpointError(f"checkpoint: format must be {FORMAT!r}", str(meta_path))
    return tensors, meta


def model_state(tensors: dict[str, Any]) -> dict[str, Any]:
    """The ``model/`` tensors with their prefix stripped."""
    return {k[len("model/"):]: v for k, v in tensors.items() if k.startswith("model/")}


def restore_optimizer(optimizer: torch.optim.Optimizer, tensors: dict[str, torch.Tensor], meta: dict) -> None:
    """Load the Adam state saved by :func:`save_checkpoint`."""
    rest = meta.get("optimizer")
    if rest is None:
        raise CheckpointError("checkpoint: no optimizer state to resume from")
    state: dict[int, dict[str, Any]] = {}
    for idx, scalars in rest["state"].items():
        state[int(idx)] = dict(scalars)
    for name, val in tensors.items():
        if name.startswith("optim/"):
            _, idx, key = name.split("/", 2)
            state.setdefault(int(idx), {})[key] = val
    optimizer.load_state_dict({"state": state, "param_groups": rest["param_groups"]})


MODEL_STEM = "model"
"""The model a ``hybrid-sched train`` run folder holds (``DIR/model.safetensors`` + ``DIR/model.json``)."""


def resolve_model(model_dir: str | Path) -> Path:
    """The checkpoint stem of ``solve --model DIR``: ``DIR/model`` for a run folder, else ``DIR`` as a stem.

    Raises
    ------
    InputError
        When neither ``DIR/model.safetensors`` nor ``DIR.safetensors`` (or ``DIR`` itself) exists.
    """
    path = Path(model_dir)
    if path.is_dir():
        stem = path / MODEL_STEM
        if not stem.with_suffix(".safetensors").is_file():
            raise InputError(f"--model: the folder holds no {MODEL_STEM}.safetensors (a `hybrid-sched train` run "
                             "folder has one when the run finished)", str(path))
        return stem
    if path.suffix in (".safetensors", ".json"):
        path = path.with_suffix("")
    if not path.with_suffix(".safetensors").is_file():
        raise InputError("--model: no such model folder or checkpoint", str(model_dir))
    return path
