"""The MovingAI converter: a hand-made map and scenario, malformed files, the CLI round trip."""

from __future__ import annotations

import json

import numpy as np
import pytest

from hybrid_sched import cli
from hybrid_sched.errors import InputError
from hybrid_sched.generate import check_instance
from hybrid_sched.instance import load_instance
from hybrid_sched.movingai import ConvertConfig, convert, convert_files, parse_map, parse_scenario

# x = column, y = row. The wall T T T in row 1 and the shelf @ at (1, 2) force detours.
MAP = """type octile
height 4
width 5
map
.....
.TTT.
.@..G
S....
"""
SCEN = """version 1
0\ttiny.map\t5\t4\t0\t0\t2\t2\t6.0
1\ttiny.map\t5\t4\t4\t0\t0\t3\t7
2\ttiny.map\t5\t4\t3\t3\t4\t2\t2
3\ttiny.map\t5\t4\t1\t0\t1\t3\t4
"""


@pytest.fixture
def files(tmp_path):
    m, s = tmp_path / "tiny.map", tmp_path / "tiny.scen"
    m.write_text(MAP)
    s.write_text(SCEN)
    return m, s


def _write(tmp_path, name, text):
    p = tmp_path / name
    p.write_text(text)
    return str(p)


def test_map_becomes_the_grid_and_rows_become_tasks_and_agvs(files):
    doc = convert_files(*files, ConvertConfig(num_tasks=2, num_agvs=2, seed=3))
    assert doc["map"] == {"grid": [".....", ".@@@.", ".@...", "....."]}
    assert [(t["pickup"], t["delivery"]) for t in doc["tasks"]] == [("r0c0", "r2c2"), ("r0c4", "r3c0")]
    assert [a["start"] for a in doc["agvs"]] == ["r3c3", "r0c1"]
    assert doc["objective"]["tardiness"] == {"alpha": 1.0, "k": 2}
    assert doc["constraints"]["zeta"] == 1.2 and doc["constraints"]["penalty"] == {"mu": 100.0, "a": 2, "b": 2}


def test_distances_are_4_connected_shortest_paths_around_obstacles(files):
    ci = check_instance(convert_files(*files, ConvertConfig(num_tasks=2, num_agvs=2)))
    # (0,0) -> (2,2): down the left column, along the bottom row, up one: 6 (Manhattan says 4).
    assert ci.dist[ci.pickup[0], ci.delivery[0]] == 6
    assert ci.dist[ci.pickup[1], ci.delivery[1]] == 7
    assert ci.dist[ci.agv_start[0], ci.pickup[0]] == 6  # (3,3) -> (0,3) -> (0,0)
    assert ci.dist[ci.agv_start[1], ci.pickup[1]] == 3  # (1,0) -> (4,0)
    np.testing.assert_array_equal(ci.loaded_dist, [6, 7])


def test_times_follow_the_documented_rule_and_the_seed(files):
    cfg = ConvertConfig(num_tasks=2, num_agvs=2, seed=5)
    doc = convert_files(*files, cfg)
    tasks = doc["tasks"]
    own = np.array([t["pickup_service"] + t["delivery_service"] for t in tasks]) + np.array([6.0, 7.0])
    horizon = round(2 * own.mean() / 2, 1)
    releases = [t["release"] for t in tasks]
    assert releases == sorted(releases) and all(0 <= r <= horizon for r in releases)
    for t, s in zip(tasks, own):
        assert 1.0 <= t["pickup_service"] <= 3.0 and 1.0 <= t["delivery_service"] <= 3.0
        assert t["release"] + 1.2 * s - 1e-9 <= t["due"] <= t["release"] + 2.0 * s + 0.1 + 1e-9
    assert convert_files(*files, cfg) == doc
    assert convert_files(*files, ConvertConfig(num_tasks=2, num_agvs=2, seed=6))["tasks"] != tasks
    fixed = convert_files(*files, ConvertConfig(num_tasks=2, num_agvs=2, release_horizon=0.0, tightness=None))
    assert all(t["release"] == 0.0 and t["due"] is None for t in fixed["tasks"])


def test_skip_and_buckets_select_rows(files):
    doc = convert_files(*files, ConvertConfig(num_tasks=1, num_agvs=1, skip=1, buckets=(2, 3)))
    assert doc["tasks"][0]["pickup"] == "r3c3" and doc["agvs"][0]["start"] == "r0c1"
    assert doc["name"] == "tiny-b2-3-k1-t1a1-s0"
    with pytest.raises(InputError, match=r"--tasks/--agvs: 2 usable scenario rows .* need 3"):
        convert_files(*files, ConvertConfig(num_tasks=2, num_agvs=1, buckets=(2, 3)))


def test_cli_round_trip_through_the_validator(files, tmp_path, capsys):
    out = tmp_path / "inst.json"
    code = cli.main(["convert-movingai", str(files[0]), str(files[1]), "--tasks", "2", "--agvs", "2",
                     "--seed", "1", "--due-tightness", "1.5,3", "--out", str(out)])
    assert code == 0
    assert cli.main(["validate", str(out)]) == 0
    ci = load_instance(str(out))
    assert ci.num_tasks == 2 and ci.num_agvs == 2
    assert json.loads(out.read_text()) == convert_files(*files, ConvertConfig(num_tasks=2, num_agvs=2, seed=1,
                                                                                 tightness=(1.5, 3.0)))
    capsys.readouterr()
    assert cli.main(["convert-movingai", str(files[0]), str(files[1]), "--tasks", "1", "--agvs", "1"]) == 0
    assert json.loads(capsys.readouterr().out)["format"] == "hybrid-sched/instance@1"


BAD_MAPS = [
    ("type octile\nheight x\nwidth 5\nmap\n", r"line 2 \(height\): expected an integer"),
    ("type octile\nwidth 5\nheight 4\nmap\n", r"line 2 \(height\): expected 'height N'"),
    ("type octile\nheight 2\nwidth 3\nmap\n...\n..\n", r"line 6 \(map row y=1\): has 2 characters, expected width 3"),
    ("type octile\nheight 2\nwidth 3\nmap\n...\n.X.\n", r"line 6 \(map row y=1\): character 'X' at x=1"),
    ("type octile\nheight 3\nwidth 3\nmap\n...\n...\n", r"line 7: the map has 2 rows, expected height 3"),
    ("type octile\nheight 2\nwidth 2\nplan\n..\n..\n", r"line 4: expected 'map'"),
    ("type octile\nheight 2000\nwidth 1000\nmap\n", r"2,000,000 cells, above the cap of 1,000,000"),
    ("", r"line 1 \(type\)"),
]


@pytest.mark.parametrize("text,message", BAD_MAPS)
def test_malformed_map_names_the_line(tmp_path, files, capsys, text, message):
    path = _write(tmp_path, "bad.map", text)
    with pytest.raises(InputError, match=message):
        parse_map(text, path)
    assert cli.main(["convert-movingai", path, str(files[1]), "--tasks", "1", "--agvs", "1"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and path in err and "Traceback" not in err


BAD_SCENS = [
    ("vers 1\n", r"line 1 \(version\)"),
    ("version 1\n0\ttiny.map\t5\t4\t0\t0\t2\t2\n", r"line 2: expected 9 tab-separated fields"),
    ("version 1\n0\ttiny.map\t5\t4\t0\t0\t2\t2\t6\n0\ttiny.map\t5\t4\t5\t0\t2\t2\t6\n",
     r"line 3 field 5 \(start_x\): 5 is outside the map \(width 5\)"),
    ("version 1\n0\ttiny.map\t5\t4\t0\t0\t2\t-1\t6\n", r"line 2 field 8 \(goal_y\): -1 is outside"),
    ("version 1\n0\ttiny.map\t5\t4\t0\t0\t1\t2\t6\n", r"line 2 \(goal_x, goal_y\): cell \(x=1, y=2\) is blocked"),
    ("version 1\n0\ttiny.map\t6\t4\t0\t0\t2\t2\t6\n", r"line 2 field 3 \(width\): 6, but the map"),
    ("version 1\n0\ttiny.map\t5\t4\tzero\t0\t2\t2\t6\n", r"line 2 field 5 \(start_x\): expected an integer"),
    ("version 1\n0\ttiny.map\t5\t4\t0\t0\t2\t2\tnan\n", r"line 2 field 9 \(optimal_length\)"),
    ("version 1\n\n", r"no scenario rows"),
]


@pytest.mark.parametrize("text,message", BAD_SCENS)
def test_malformed_scenario_names_the_line_and_field(tmp_path, files, capsys, text, message):
    path = _write(tmp_path, "bad.scen", text)
    with pytest.raises(InputError, match=message):
        parse_scenario(text, parse_map(MAP, str(files[0])), path)
    assert cli.main(["convert-movingai", str(files[0]), path, "--tasks", "1", "--agvs", "1"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and path in err and "Traceback" not in err


def test_disconnected_cell_names_the_scenario_line():
    mp = parse_map("type octile\nheight 3\nwidth 3\nmap\n.T.\n.T.\n.T.\n", "wall.map")
    rows = parse_scenario("version 1\n0\tw\t3\t3\t0\t0\t0\t2\t2\n0\tw\t3\t3\t0\t1\t2\t1\t9\n"
                          "0\tw\t3\t3\t0\t2\t0\t0\t2\n", mp, "wall.scen")
    with pytest.raises(InputError, match=r"wall.scen: line 3 \(goal\): cell \(x=2, y=1\) is not 4-connected"):
        convert(mp, rows, ConvertConfig(num_tasks=2, num_agvs=1), "wall.scen")
    doc = convert(mp, rows[:1] + rows[2:], ConvertConfig(num_tasks=1, num_agvs=1), "wall.scen")
    assert doc["agvs"][0]["start"] == "r2c0"


def test_missing_file_and_bad_options_exit_2(files, tmp_path, capsys):
    missing = str(tmp_path / "nope.map")
    assert cli.main(["convert-movingai", missing, str(files[1]), "--tasks", "1", "--agvs", "1"]) == 2
    assert f"{missing}: cannot read: no such file" in capsys.readouterr().err
    for extra, message in ((["--tasks", "0", "--agvs", "1"], "--tasks: must be >= 1"),
                           (["--tasks", "1", "--agvs", "1", "--k", "0.5"], "--k: must be >= 1"),
                           (["--tasks", "1", "--agvs", "1", "--service", "3,1"], "--service: expected 0 <= LO <= HI"),
                           (["--tasks", "1", "--agvs", "1", "--buckets", "a,b"], "--buckets: expected a number")):
        assert cli.main(["convert-movingai", str(files[0]), str(files[1]), *extra]) == 2
        err = capsys.readouterr().err
        assert message in err and err.count("\n") == 1


def test_crlf_files_and_no_due_times(tmp_path):
    m = _write(tmp_path, "crlf.map", MAP.replace("\n", "\r\n"))
    sc = _write(tmp_path, "crlf.scen", SCEN.replace("\n", "\r\n"))
    doc = convert_files(m, sc, ConvertConfig(num_tasks=2, num_agvs=2, tightness=None))
    assert doc["map"]["grid"][1] == ".@@@." and all(t["due"] is None for t in doc["tasks"])
    assert cli.main(["convert-movingai", m, sc, "--tasks", "2", "--agvs", "1", "--due-tightness", "none",
                     "--out", str(tmp_path / "x.json")]) == 0
