"""The bench's Ray backend: the same cells and summary as the process backend, resume, the watchdog.

A local Ray cluster (2 CPUs) is started once for the module in this process;
each ``hybrid-sched bench --backend ray`` joins it with ``--address``. The
local-cluster default (no ``--address``) is the same code apart from
:func:`ray.init`'s arguments, which a test holds here; the full runs of both
kinds are in ``benchmarks/ray-vs-process/``.
"""

from __future__ import annotations

import json
import logging
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from collections import Counter
from pathlib import Path

import pytest
import ray

from hybrid_sched.bench import compare, ray_backend

pytestmark = pytest.mark.xdist_group("bench_ray")  # with pytest -n N --dist loadgroup: one cluster, not one per worker

ROOT = Path(__file__).resolve().parents[2]
TINY = ROOT / "instances" / "tiny"
INSTANCES = [str(TINY / f"{n}.json") for n in ("tiny-01-wh-t3a1", "tiny-13-graph-t3a1",
                                                 "tiny-23-wh-t2a3-infeasible-balance")]
GRID = ("--solvers", "rule,brute", "--time-limit", "5", "--watchdog-grace", "45", "--jobs", "2", "--no-plots")
"""Cells that end by themselves in well under a second of solving; the long grace keeps a cell whose fresh
interpreter starts slowly (the rest of the suite shares the two cores) from being killed."""
HANG = ("--solvers", "hang,segv", "--time-limit", "1", "--watchdog-grace", "40", "--jobs", "2", "--no-plots")
"""A hanging cell, killed 1.5 x 1 + 40 = 41.5 s after it started (room for a fresh interpreter's imports under load),
and a crashing one."""

HANG_SOLVER = '''
import faulthandler, os, time


class Hang:
    name = "hang"

    def solve(self, ci, budget, seed=0):
        faulthandler.cancel_dump_traceback_later()  # no backstop either: only the watchdog can end this cell
        open(os.path.join(os.environ["HYBRID_SCHED_TEST_PIDS"], str(os.getpid())), "w").close()
        while True:  # ignores its budget
            time.sleep(0.05)


class Segv:
    name = "segv"

    def solve(self, ci, budget, seed=0):
        import signal

        os.kill(os.getpid(), signal.SIGSEGV)
'''


def _bench(*args: str, env: dict | None = None) -> subprocess.CompletedProcess:
    cmd = [sys.executable, "-m", "hybrid_sched.cli", "bench", *args, "--no-progress"]
    return subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=600)


def _lines(out: Path) -> list[str]:
    return [ln for ln in (out / "results.jsonl").read_text().splitlines() if ln.strip()]


def _alive(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/stat", encoding="ascii") as fh:
            return fh.read().rsplit(")", 1)[1].split()[0] != "Z"
    except (OSError, IndexError):
        return False


def _env(tmp: Path, name: str) -> dict:
    """The bench's environment: the hanging solver registered; its pid written into ``tmp/name/``."""
    (tmp / "fake_ray_hang.py").write_text(HANG_SOLVER)
    pids = tmp / name
    pids.mkdir()
    return dict(os.environ, PYTHONPATH=os.pathsep.join([str(tmp), os.environ.get("PYTHONPATH", "")]),
                HYBRID_SCHED_EXTRA_SOLVERS="hang=fake_ray_hang:Hang,segv=fake_ray_hang:Segv",
                HYBRID_SCHED_TEST_PIDS=str(pids))


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """The grid (3 tiny instances x rule, brute) and one hanging cell, by each backend.

    The process runs go on while this process starts a local Ray cluster
    (2 CPUs; about 10-20 s on the 2-core machine). The Ray output folder
    starts with the process run's first three lines: the Ray run must add
    the other cells only.
    """
    tmp = tmp_path_factory.mktemp("ray")
    env_p, env_r = _env(tmp, "pids-process"), _env(tmp, "pids-ray")
    proc, rayd = tmp / "process", tmp / "ray"
    results: dict[str, subprocess.CompletedProcess] = {}

    def process_runs() -> None:
        results["process-grid"] = _bench(*INSTANCES, *GRID, "--out", str(proc), env=env_p)
        results["process-hang"] = _bench(INSTANCES[0], *HANG, "--out", str(proc), env=env_p)

    background = threading.Thread(target=process_runs)
    background.start()
    ctx = ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False,
                   object_store_memory=ray_backend.OBJECT_STORE_BYTES, logging_level=logging.WARNING)
    try:
        address = ctx.address_info["gcs_address"]
        background.join()
        assert results["process-grid"].returncode == 0, results["process-grid"].stderr
        assert results["process-hang"].returncode == 1, results["process-hang"].stderr
        rayd.mkdir()
        seeded = _lines(proc)[:3]
        (rayd / "results.jsonl").write_text("\n".join(seeded) + "\n")
        for name, insts, args in (("grid", INSTANCES, GRID), ("hang", INSTANCES[:1], HANG)):
            results[name] = _bench(*insts, *args, "--backend", "ray", "--address", address, "--out", str(rayd),
                                   env=env_r)
    finally:
        background.join()
        ray.shutdown()
    yield {"process": proc, "ray": rayd, "seeded": seeded, "results": results,
           "pids": Path(env_r["HYBRID_SCHED_TEST_PIDS"])}
    for pid in [int(p.name) for e in (env_p, env_r) for p in Path(e["HYBRID_SCHED_TEST_PIDS"]).iterdir()]:
        if _alive(pid):  # a failed test must not leave a spinning process behind
            os.kill(pid, signal.SIGKILL)


def test_ray_gives_the_cells_and_summary_of_the_process_backend(runs):
    """Every record field and every summary row agree apart from the timing fields, the crashed and
    the killed cell's included."""
    res = runs["results"]["grid"]
    assert res.returncode == 0, res.stderr
    assert runs["results"]["hang"].returncode == 1
    assert compare.differences(runs["process"], runs["ray"]) == []
    recs = [json.loads(ln) for ln in _lines(runs["ray"])]
    assert len(recs) == 8
    (crash,) = [r for r in recs if r["solver"] == "segv"]
    assert crash["status"] == "error"
    assert crash["error"].startswith("worker killed by SIGSEGV: Fatal Python error: Segmentation fault | File ")
    assert "fake_ray_hang.py" in crash["error"] and "in solve" in crash["error"]
    # a crashed cell's log comes back to the driver (a cancelled one's dies with its Ray worker)
    (log,) = (runs["ray"] / ".cells").glob("*.log")
    assert "Segmentation fault" in log.read_text()
    brute = Counter(r["status"] for r in recs if r["solver"] == "brute")
    assert brute == {"optimal": 2, "infeasible": 1}  # proofs, not only agreement
    for f in compare.SUMMARY_FILES:
        assert (runs["ray"] / f).stat().st_size > 0


def test_resume_runs_only_the_missing_cells(runs):
    """The three seeded lines stay first and unchanged; every cell is recorded once; a rerun adds nothing."""
    lines = _lines(runs["ray"])
    assert lines[:3] == runs["seeded"]
    keys = Counter(json.loads(ln)["key"] for ln in lines)
    assert len(keys) == 8 and set(keys.values()) == {1}
    before = (runs["ray"] / "results.jsonl").read_bytes()
    res = _bench(*INSTANCES, *GRID, "--backend", "ray", "--out", str(runs["ray"]))  # nothing to run: no cluster
    assert res.returncode == 0, res.stderr
    assert (runs["ray"] / "results.jsonl").read_bytes() == before


def test_watchdog_cancels_a_hanging_cell(runs):
    """The hanging cell is cancelled at its limit, recorded as the process backend records it, and its
    process (which disarmed its own backstop) is gone: it dies with its cancelled Ray worker."""
    res = runs["results"]["hang"]
    assert res.returncode == 1 and "hang" in res.stderr
    (rec,) = [json.loads(ln) for ln in _lines(runs["ray"]) if json.loads(ln)["solver"] == "hang"]
    assert rec["status"] == "timeout"
    assert rec["error"] == "no result within the watchdog limit of 41.5 s (1.5 x time limit + 40 s); killed"
    assert rec["wall_s"] >= 41.5
    pids = [int(p.name) for p in runs["pids"].iterdir()]
    assert len(pids) == 1, "the hanging solver ran once"
    t_end = time.monotonic() + 3.0
    while _alive(pids[0]) and time.monotonic() < t_end:
        time.sleep(0.05)
    assert not _alive(pids[0]), "the cancelled cell's process outlived its Ray task"


def test_without_ray_the_backend_is_a_usage_error(tmp_path):
    """`--backend ray` without the package: exit 2, one line naming the extra, nothing written."""
    fake = tmp_path / "noray" / "ray"
    fake.mkdir(parents=True)
    (fake / "__init__.py").write_text('raise ImportError("no ray here")\n')
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(fake.parent), os.environ.get("PYTHONPATH", "")]))
    out = tmp_path / "out"
    res = _bench(INSTANCES[0], "--backend", "ray", "--out", str(out), env=env)
    assert res.returncode == 2
    assert res.stderr.strip().splitlines() == [
        "hybrid-sched: error: --backend ray: the ray package is not installed (pip install 'hybrid-sched[ray]')"]
    assert not out.exists()
    res = _bench(INSTANCES[0], "--address", "127.0.0.1:1", "--out", str(out))
    assert res.returncode == 2 and "--address: only with --backend ray" in res.stderr


def test_an_address_where_nothing_listens_is_a_usage_error(tmp_path):
    """`--address HOST:PORT` with no cluster there: exit 2 within seconds (ray.init would retry for
    minutes), one line naming the flag, nothing written."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]  # free once closed: nothing listens there
    out = tmp_path / "out"
    res = _bench(INSTANCES[0], "--backend", "ray", "--address", f"127.0.0.1:{port}", "--out", str(out))
    assert res.returncode == 2
    assert res.stderr.strip().splitlines() == [
        f"hybrid-sched: error: --address: no Ray cluster answers at 127.0.0.1:{port} (Connection refused)"]
    assert not out.exists()


def test_local_cluster_arguments():
    """Without --address the backend starts a local cluster of --jobs CPUs, no dashboard, a small object
    store, worker output not forwarded; with it, it joins the cluster and takes at most its CPU count."""
    calls = []

    class FakeRay:
        def init(self, **kwargs):
            calls.append(kwargs)

        def cluster_resources(self):
            return {"CPU": 3.0}

    fake = FakeRay()
    ray_backend._init(fake, None, 2)
    ray_backend._init(fake, "head:6379", 8)
    assert calls == [{"num_cpus": 2, "include_dashboard": False, "object_store_memory": 200 * 1024**2,
                      "log_to_driver": False, "logging_level": logging.WARNING},
                     {"address": "head:6379", "log_to_driver": False, "logging_level": logging.WARNING}]
    assert ray_backend._slots(fake, None, 2) == 2
    assert ray_backend._slots(fake, "head:6379", 8) == 3
    assert ray_backend._slots(fake, "head:6379", 2) == 2


def test_compare_reports_a_difference(runs, tmp_path):
    """The comparison is not blind: a changed objective, or a missing cell, is reported."""
    copy = tmp_path / "copy"
    copy.mkdir()
    for f in compare.SUMMARY_FILES:
        (copy / f).write_bytes((runs["ray"] / f).read_bytes())
    recs = [json.loads(ln) for ln in _lines(runs["ray"])]
    i = next(i for i, r in enumerate(recs) if i > 0 and r["objective"] is not None)
    recs[i]["objective"] += 1.0
    recs[i]["wall_s"] += 123.0
    (copy / "results.jsonl").write_text("".join(json.dumps(r) + "\n" for r in recs[1:]))
    found = compare.differences(runs["ray"], copy)
    assert f"cell only in {runs['ray']}: {recs[0]['key']}" in found
    assert any(d.startswith(f"{recs[i]['key']}: objective: ") for d in found)
    assert not any("wall_s" in d for d in found)
