"""Tests of the seeded instance generators, the ``generate`` command and the shipped suites."""

from __future__ import annotations

import csv
import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import connected_components

from hybrid_sched.cli import main
from hybrid_sched.errors import InputError
from hybrid_sched.generate import (
    GeneratorConfig,
    check_instance,
    generate_instance,
    paper_config,
    rack_blocks,
    validate_config,
    warehouse_grid,
)
from hybrid_sched.instance import instance_to_dict, parse_instance

INSTANCES = Path(__file__).resolve().parents[2] / "instances"

CONFIGS = {
    "warehouse": GeneratorConfig(map="warehouse", rows=12, cols=15, num_tasks=8, num_agvs=3),
    "warehouse-storage": GeneratorConfig(map="warehouse", rows=16, cols=16, num_tasks=12, num_agvs=2,
                                         storage_fraction=0.6, speed=(0.5, 1.5), available_at=(0, 10),
                                         max_distance=80.0, weight=(1, 3)),
    "graph": GeneratorConfig(map="graph", num_nodes=25, num_tasks=6, num_agvs=2),
    "graph-one-way": GeneratorConfig(map="graph", num_nodes=40, num_tasks=10, num_agvs=3, one_way=0.5,
                                     detour=(1.0, 1.4)),
    "euclidean": GeneratorConfig(map="euclidean", num_nodes=15, num_tasks=5, num_agvs=2, tightness=None),
}


EXPECTED_NAMES = {
    "warehouse": "wh12x15-t8-a3-s{seed}", "warehouse-storage": "wh16x16-t12-a2-s{seed}",
    "graph": "graph25-t6-a2-s{seed}", "graph-one-way": "graph40-t10-a3-s{seed}",
    "euclidean": "euclid15-t5-a2-s{seed}",
}


@pytest.mark.parametrize("key", sorted(CONFIGS))
def test_same_seed_same_instance_different_seed_different(key):
    """The generator is a pure function of its config; the seed changes the instance."""
    cfg = CONFIGS[key]
    a = generate_instance(cfg)
    assert generate_instance(cfg) == a
    assert json.dumps(generate_instance(cfg)) == json.dumps(a)
    b = generate_instance(dataclasses.replace(cfg, seed=cfg.seed + 1))
    assert b["map"] != a["map"] or b["tasks"] != a["tasks"]


@pytest.mark.parametrize("key", sorted(CONFIGS))
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_generated_instances_parse_compile_and_round_trip(key, seed):
    """Every map form gives an instance that parses, compiles and writes back to the same dict."""
    cfg = dataclasses.replace(CONFIGS[key], seed=seed)
    doc = generate_instance(cfg)
    ci = check_instance(doc)
    assert ci.num_tasks == cfg.num_tasks and ci.num_agvs == cfg.num_agvs
    assert np.isfinite(ci.dist).all()
    assert instance_to_dict(parse_instance(doc)) == doc
    assert doc["name"] == EXPECTED_NAMES[key].format(seed=seed)


def test_same_seed_same_map_whatever_the_task_count():
    """Map, fleet and tasks draw from separate streams: the map depends on the seed only."""
    a = generate_instance(GeneratorConfig(num_tasks=3, num_agvs=2, seed=4))
    b = generate_instance(GeneratorConfig(num_tasks=20, num_agvs=2, seed=4))
    assert a["map"] == b["map"] and a["agvs"] == b["agvs"]


@pytest.mark.parametrize("rows,cols,density", [(20, 20, 0.25), (12, 30, 0.3), (40, 60, 0.35), (9, 9, 0.0)])
def test_warehouse_grid_border_free_density_and_connected(rows, cols, density):
    """The border ring is free, the shelf share is near the target, all free cells are connected."""
    shelf = warehouse_grid(rows, cols, np.random.default_rng(3), density)
    assert not shelf[0].any() and not shelf[-1].any() and not shelf[:, 0].any() and not shelf[:, -1].any()
    largest_block = max((r1 - r0) * (c1 - c0) for r0, r1, c0, c1 in rack_blocks(rows, cols))
    assert abs(shelf.sum() - density * rows * cols) <= largest_block / 2
    free = ~shelf
    idx = -np.ones(shelf.shape, dtype=int)
    idx[free] = np.arange(free.sum())
    us, vs = [], []
    for a, b in (((slice(None), slice(None, -1)), (slice(None), slice(1, None))),
                 ((slice(None, -1), slice(None)), (slice(1, None), slice(None)))):
        both = free[a] & free[b]
        us.append(idx[a][both])
        vs.append(idx[b][both])
    u, v = np.concatenate(us), np.concatenate(vs)
    g = csr_matrix((np.ones(len(u)), (u, v)), shape=(free.sum(),) * 2)
    assert connected_components(g, directed=False)[0] == 1


def test_warehouse_stations_and_depots_on_the_border():
    """Pickups, deliveries (without storage work) and AGV starts are free border cells."""
    doc = generate_instance(GeneratorConfig(rows=14, cols=18, num_tasks=30, num_agvs=7, seed=5))
    rows = doc["map"]["grid"]
    for node in [t["pickup"] for t in doc["tasks"]] + [t["delivery"] for t in doc["tasks"]] + \
            [a["start"] for a in doc["agvs"]]:
        r, c = map(int, node[1:].split("c"))
        assert r in (0, len(rows) - 1) or c in (0, len(rows[0]) - 1)
        assert rows[r][c] == "."
    assert not {t["pickup"] for t in doc["tasks"]} & {t["delivery"] for t in doc["tasks"]}


def test_one_way_graph_stays_strongly_connected():
    """One-way edges never break strong connectivity (the spanning tree stays two-way)."""
    doc = generate_instance(GeneratorConfig(map="graph", num_nodes=60, num_tasks=4, num_agvs=1, one_way=1.0))
    edges = doc["map"]["edges"]
    assert any(not e["bidirectional"] for e in edges)
    ids = {n["id"]: i for i, n in enumerate(doc["map"]["nodes"])}
    u = [ids[e["from"]] for e in edges] + [ids[e["to"]] for e in edges if e["bidirectional"]]
    v = [ids[e["to"]] for e in edges] + [ids[e["from"]] for e in edges if e["bidirectional"]]
    g = csr_matrix((np.ones(len(u)), (u, v)), shape=(len(ids),) * 2)
    assert connected_components(g, directed=True, connection="strong")[0] == 1


def test_due_times_follow_the_tightness_of_the_own_service_time():
    """due - release lies in [lo, hi] x (services + loaded distance / fastest speed), rounded up to 0.1."""
    lo, hi = 1.5, 3.0
    cfg = dataclasses.replace(CONFIGS["warehouse-storage"], tightness=(lo, hi), num_tasks=40)
    ci = check_instance(generate_instance(cfg))
    own = ci.pickup_service + ci.delivery_service + ci.loaded_dist / ci.speed.max()
    slack = ci.due - ci.release
    assert (slack >= lo * own - 1e-9).all() and (slack <= hi * own + 0.1 + 1e-9).all()
    assert (np.diff(ci.release) >= 0).all() and ci.release.max() <= cfg.release_horizon
    assert len(set(ci.speed)) > 1 and ((ci.speed >= 0.5) & (ci.speed <= 1.5)).all()
    assert (ci.max_distance == 80.0).all()
    no_due = generate_instance(CONFIGS["euclidean"])
    assert all(t["due"] is None for t in no_due["tasks"])


@pytest.mark.parametrize("num_tasks", [3, 5, 10, 15, 20])
def test_paper_preset_matches_its_stated_parameters(num_tasks):
    """ippo.md section 4: 20x20 grid, ~25 % shelves, 5 AGVs at speed 1, releases in 60 s, paper weights."""
    doc = generate_instance(paper_config(num_tasks, seed=1))
    grid = doc["map"]["grid"]
    assert len(grid) == 20 and all(len(r) == 20 for r in grid)
    assert abs(sum(r.count("@") for r in grid) / 400 - 0.25) <= 0.02
    assert len(doc["agvs"]) == 5 and all(a["speed"] == 1.0 and a["available_at"] == 0.0 for a in doc["agvs"])
    assert len(doc["tasks"]) == num_tasks
    assert all(0.0 <= t["release"] <= 60.0 for t in doc["tasks"])
    ci = check_instance(doc)
    own = ci.pickup_service + ci.delivery_service + ci.loaded_dist
    ratio = (ci.due - ci.release) / own
    assert ((ratio >= 1.2 - 1e-9) & (ratio <= 2.0 + 0.1 / own + 1e-9)).all()
    assert doc["objective"] == {"makespan": 1.0, "mean_completion": 0.0, "distance": 0.0,
                                "tardiness": {"alpha": 1.0, "k": 2}}
    assert doc["constraints"] == {"zeta": 1.2, "balance": "soft", "deadlines": "soft", "return_to_start": False,
                                  "penalty": {"mu": 100.0, "a": 2, "b": 2}}
    assert doc["name"] == f"paper-t{num_tasks}-s1"


def test_cli_generate_round_trip(tmp_path, capsys):
    """`generate -o` writes the generator's dict, and `validate` accepts the file."""
    path = tmp_path / "x.json"
    argv = ["generate", "--map", "graph", "--tasks", "6", "--agvs", "2", "--seed", "3", "--nodes", "20",
            "--one-way", "0.3", "--speed", "0.8,1.2", "--zeta", "1.3", "--balance", "hard", "--k", "2",
            "--tightness", "1.5,2.5", "--return-to-start", "--time-unit", "min", "--name", "rt", "--output", str(path)]
    assert main(argv) == 0
    assert main(["validate", str(path)]) == 0
    cfg = GeneratorConfig(map="graph", num_tasks=6, num_agvs=2, seed=3, num_nodes=20, one_way=0.3,
                          speed=(0.8, 1.2), zeta=1.3, balance="hard", k=2.0, tightness=(1.5, 2.5),
                          return_to_start=True, time_unit="min", name="rt")
    assert json.loads(path.read_text()) == generate_instance(cfg)
    assert json.loads(path.read_text())["time_unit"] == "min"
    capsys.readouterr()
    assert main(["generate", "--preset", "paper", "--tasks", "3", "--seed", "2"]) == 0
    assert json.loads(capsys.readouterr().out) == generate_instance(paper_config(3, 2))


def test_cli_generate_count_writes_one_file_per_seed(tmp_path):
    """`--count K --out-dir D` writes seeds S..S+K-1, each named after its seed."""
    assert main(["generate", "--map", "euclidean", "--tasks", "4", "--seed", "5", "--count", "3",
                 "--out-dir", str(tmp_path / "suite")]) == 0
    names = sorted(p.name for p in (tmp_path / "suite").iterdir())
    assert names == [f"euclid30-t4-a3-s{s}.json" for s in (5, 6, 7)]
    assert main(["validate", *map(str, sorted((tmp_path / "suite").iterdir()))]) == 0


@pytest.mark.parametrize("argv,option", [
    (["--tasks", "0"], "--tasks"),
    (["--agvs", "-1"], "--agvs"),
    (["--tightness", "2,1"], "--tightness"),
    (["--tightness", "fast"], "--tightness"),
    (["--speed", "0"], "--speed"),
    (["--service", "1,2,3"], "--service"),
    (["--shelf-density", "0.8"], "--shelf-density"),
    (["--rows", "3"], "--rows"),
    (["--stations", "100"], "--stations"),
    (["--zeta", "0.5"], "--zeta"),
    (["--k", "0.5"], "--k"),
    (["--map", "graph", "--one-way", "2"], "--one-way"),
    (["--map", "hexagon"], "--map"),
    (["--balance", "maybe"], "--balance"),
    (["--count", "2"], "--count"),
    (["--max-distance", "0"], "--max-distance"),
])
def test_bad_options_exit_2_with_one_line_naming_the_option(argv, option, capsys):
    """A bad option is exit 2 and one stderr line that names it, no traceback."""
    try:
        code = main(["generate", *argv])
    except SystemExit as exc:  # argparse's own checks (choices, types) exit from parse_args
        code = exc.code
    assert code == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and option in err and "Traceback" not in err


def test_validate_config_raises_input_error_naming_the_option():
    """The library call raises InputError (not a bare ValueError from deep inside)."""
    with pytest.raises(InputError, match="--release-horizon"):
        validate_config(GeneratorConfig(release_horizon=-1.0))
    with pytest.raises(InputError, match="--weight"):
        generate_instance(GeneratorConfig(weight=(0.0, 1.0)))
    with pytest.raises(InputError, match="--time-unit: must be one of s, min, h"):
        validate_config(GeneratorConfig(time_unit="day"))


# --- the shipped suites ----------------------------------------------------------

HELD_OUT = ("tuning/small", "tuning/small-range", "tuning/small-range2", "tuning/t50", "tuning/t200", "test/small",
            "test/t50", "test/t200", "test/t1000")
SUITES = ("demo", "tiny", "small", "paper", "medium", "large") + HELD_OUT


@pytest.mark.parametrize("suite", SUITES)
def test_shipped_suite_is_valid_and_documented(suite):
    """Every shipped instance parses and compiles, and its folder says how it was made."""
    folder = INSTANCES / suite
    files = sorted(folder.glob("*.json"))
    assert files and (folder / "README.md").is_file()
    for path in files:
        assert main(["validate", str(path)]) == 0


@pytest.mark.parametrize("suite", HELD_OUT)
def test_sampled_suite_is_reproduced_by_the_sampler_with_its_seeds(suite):
    """instances/tuning and instances/test hold exactly what hybrid_sched.suites makes from the suite's seeds,
    a settings.csv row per instance and a make.sh that calls the sampler; test suites use test seeds only."""
    from hybrid_sched.suites import SUITES as SPECS
    from hybrid_sched.suites import TEST_SEEDS, TUNING_SEEDS, settings_row, suite_config

    spec, folder = SPECS[suite], INSTANCES / suite
    files = sorted(folder.glob("*.json"))
    assert len(files) == spec.count
    assert f"python -m hybrid_sched.suites make {suite} instances/{suite}" in (folder / "make.sh").read_text()
    with open(folder / "settings.csv", newline="") as fh:
        settings_rows = {r["instance"]: r for r in csv.DictReader(fh)}
    seeds = TEST_SEEDS if suite.startswith("test/") else TUNING_SEEDS
    for index in range(spec.count):
        cfg = suite_config(spec, index)
        assert cfg.seed in seeds
        doc = json.loads((folder / f"{cfg.name}.json").read_text())
        assert doc == generate_instance(cfg)
        assert settings_rows[cfg.name] == {k: str(v) for k, v in settings_row(cfg).items()}


@pytest.mark.parametrize("suite,table", [(s, "optima.csv") for s in HELD_OUT if "/small" in s]
                         + [(s, "reference.csv") for s in HELD_OUT if s.startswith("test/t")])
def test_sampled_suite_reference_table_covers_every_instance(suite, table):
    """optima.csv / reference.csv name each instance once, are read by the one reader, and a proven optimum
    is never above the table's best value nor below its bound."""
    from hybrid_sched.references import read_reference_table

    folder = INSTANCES / suite
    refs = read_reference_table(folder / table)
    assert set(refs) == {p.stem for p in folder.glob("*.json")}
    with open(folder / table, newline="") as fh:
        rows = list(csv.DictReader(fh))
    for row in rows:
        ref = refs[row["instance"]]
        bound = row.get("bound") or row.get("lower_bound") or ""
        if ref.optimal is not None and bound:
            assert float(bound) <= ref.optimal * (1 + 1e-6) + 1e-6
        if ref.best_known is not None and bound:
            assert float(bound) <= ref.best_known * (1 + 1e-6) + 1e-6


def test_paper_suite_is_reproduced_by_its_command():
    """instances/paper holds exactly paper_config(n, s) for n in {3,5,10,15,20} and seeds 0-3."""
    files = sorted((INSTANCES / "paper").glob("*.json"))
    expected = {f"paper-t{n}-s{s}.json": (n, s) for n in (3, 5, 10, 15, 20) for s in range(4)}
    assert sorted(p.name for p in files) == sorted(expected)
    for path in files:
        n, s = expected[path.name]
        assert json.loads(path.read_text()) == generate_instance(paper_config(n, s))


def test_tiny_optima_table_covers_the_suite_and_small_ones_recheck():
    """optima.csv has one row per tiny instance; the cheapest rows are re-proved by brute force."""
    from solvers.base import Budget
    from solvers.brute import BruteForceSolver, num_plans

    rows = list(csv.DictReader((INSTANCES / "tiny" / "optima.csv").open()))
    names = {p.stem for p in (INSTANCES / "tiny").glob("*.json")}
    assert {r["instance"] for r in rows} == names and len(rows) >= 20
    assert {r["status"] for r in rows} <= {"optimal", "infeasible"} and "infeasible" in {r["status"] for r in rows}
    cheap = [r for r in rows if num_plans(int(r["num_tasks"]), int(r["num_agvs"])) <= 800]
    assert len(cheap) >= 5
    for r in cheap:
        ci = check_instance(json.loads((INSTANCES / "tiny" / f"{r['instance']}.json").read_text()))
        sol = BruteForceSolver().solve(ci, Budget(time_limit_s=60.0), seed=0)
        assert sol.status == r["status"]
        if sol.status == "optimal":
            assert sol.evaluation.objective == pytest.approx(float(r["optimal_objective"]), rel=1e-9, abs=1e-9)


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    kind=st.sampled_from(["warehouse", "graph", "euclidean"]),
    rows=st.integers(4, 14), cols=st.integers(4, 14), density=st.floats(0.0, 0.4),
    depth=st.integers(1, 3), block=st.integers(1, 6), storage=st.floats(0.0, 1.0),
    nodes=st.integers(2, 16), one_way=st.floats(0.0, 1.0),
    tasks=st.integers(1, 8), agvs=st.integers(1, 4), seed=st.integers(0, 2**32),
    speed_lo=st.floats(0.1, 2.0), speed_span=st.floats(0.0, 1.0), tight=st.floats(0.0, 3.0),
)
def test_any_accepted_config_gives_a_valid_instance(kind, rows, cols, density, depth, block, storage, nodes,
                                                     one_way, tasks, agvs, seed, speed_lo, speed_span, tight):
    """Every config either is refused with an error naming an option, or yields a valid instance."""
    cfg = GeneratorConfig(map=kind, rows=rows, cols=cols, shelf_density=density, shelf_depth=depth,
                          block_len=block, storage_fraction=storage, num_nodes=nodes, one_way=one_way,
                          num_tasks=tasks, num_agvs=agvs, seed=seed, speed=(speed_lo, speed_lo + speed_span),
                          tightness=(tight, tight + 0.5))
    try:
        doc = generate_instance(cfg)
    except InputError as exc:
        assert str(exc).startswith("--")
        return
    ci = check_instance(doc)
    assert ci.num_tasks == tasks and ci.num_agvs == agvs
    assert ((ci.speed >= speed_lo) & (ci.speed <= speed_lo + speed_span)).all()
    assert instance_to_dict(parse_instance(doc)) == doc
