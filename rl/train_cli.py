"""``hybrid-sched train``: its arguments and entry point, without importing torch at parse time.

``hybrid-sched train --source SOURCE --out DIR`` trains the objective-aware policy on a user's
own distribution: SOURCE is a folder of instance files (their map, their task stream) or a JSON
generator configuration (:func:`rl.sampling.config_source_sampler`: ``GeneratorConfig`` fields,
each fixed or ``{"choice": [...]}`` / ``{"uniform": [lo, hi]}`` / ``{"integers": [lo, hi]}``),
with the shipped model's training config (:data:`DEFAULT_CONFIG`) unless ``--config`` names
another; ``hybrid-sched solve INSTANCE --solver rl --model DIR`` then uses the trained model.
``python -m rl.train_cli`` runs the same command without the ``hybrid-sched`` front end.
The trainer (:mod:`rl.train`) never imports this module back.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import logging
import sys
from pathlib import Path

from hybrid_sched.errors import InputError

DEFAULT_CONFIG = Path(__file__).resolve().parent / "configs" / "objective.json"
"""The training config of the shipped model (``rl/models/default``)."""


def add_train_arguments(p: argparse.ArgumentParser) -> None:
    """Arguments of ``hybrid-sched train``."""
    p.add_argument("--config", default=None,
                   help="JSON file of rl.train.Args fields (default: rl/configs/objective.json, the shipped model's)")
    p.add_argument("--source", default=None, help="training instances: a folder of instance files, or a JSON "
                   "generator configuration (GeneratorConfig fields, each a value or {choice|uniform|integers: "
                   "[...]}); default: the config's sampler")
    p.add_argument("--out", required=True, help="run folder: config.json, log.csv, checkpoints/, model.*, curves.png")
    p.add_argument("--resume", action="store_true",
                   help="continue the run in --out from its last checkpoint (its saved config wins)")
    p.add_argument("--total-timesteps", type=int, default=None, help="override total_timesteps of the config")
    p.add_argument("--no-progress", action="store_true", help="no tqdm progress bar")


def cmd_train(a: argparse.Namespace) -> int:
    """Entry of ``hybrid-sched train``: prints the final model path as JSON on stdout."""
    from hybrid_sched.jsonio import read_json_file
    from rl.train import args_from_dict, train

    saved = Path(a.out) / "config.json"
    source = str(saved) if a.resume and saved.is_file() else str(a.config or DEFAULT_CONFIG)
    args = args_from_dict(read_json_file(source), source)
    if a.source is not None and not a.resume:
        if not Path(a.source).exists():
            raise InputError("--source: no such file or folder", a.source)
        args = dataclasses.replace(args, source=str(Path(a.source).resolve()))
    if a.total_timesteps is not None:
        if a.total_timesteps <= 0:
            raise InputError(f"--total-timesteps: must be > 0, got {a.total_timesteps}")
        args = dataclasses.replace(args, total_timesteps=a.total_timesteps)
    stem = train(args, a.out, resume=a.resume, progress=not a.no_progress)
    print(json.dumps({"model": str(stem) + ".safetensors", "run": str(a.out)}))
    return 0


def main(argv=None) -> int:
    """``python -m rl.train_cli --config FILE --out DIR``."""
    p = argparse.ArgumentParser(prog="python -m rl.train_cli", description="Train the IPPO dispatch policy.")
    add_train_arguments(p)
    logging.basicConfig(level=logging.WARNING, stream=sys.stderr)
    try:
        return cmd_train(p.parse_args(argv))
    except InputError as exc:
        print(f"rl.train_cli: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    raise SystemExit(main())
