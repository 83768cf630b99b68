"""Tests of the suite sampler (hybrid_sched.suites): seed ranges, coverage of the settings, determinism."""

from __future__ import annotations

import collections
import itertools

import numpy as np
import pytest

from hybrid_sched.errors import InputError
from hybrid_sched.generate import GeneratorConfig, generate_instance, validate_config
from hybrid_sched.suites import (
    SEED_RANGES,
    SETTINGS_COLUMNS,
    SUITES,
    TEST_SEEDS,
    TRAINING_SEEDS,
    TUNING_SEEDS,
    is_test_seed,
    make_suite,
    sample_config,
    settings_row,
    suite_config,
)


def test_seed_ranges_are_disjoint_and_tuning_and_training_never_meet_the_test_range():
    """No seed is in two ranges; is_test_seed agrees with the test range at its ends."""
    for (_, a), (_, b) in itertools.combinations(SEED_RANGES.items(), 2):
        assert a.stop <= b.start or b.stop <= a.start
    for rng in (TUNING_SEEDS, TRAINING_SEEDS):
        assert not is_test_seed(rng.start) and not is_test_seed(rng.stop - 1)
    assert is_test_seed(TEST_SEEDS.start) and is_test_seed(TEST_SEEDS.stop - 1)
    assert not is_test_seed(TEST_SEEDS.stop) and not is_test_seed(TEST_SEEDS.start - 1)


def test_every_suite_draws_its_seeds_from_the_range_of_its_purpose_and_suites_share_no_seed():
    """test/ suites use test seeds only, tuning/ suites tuning seeds only, and no seed is in two suites."""
    seen: set[int] = set()
    for spec in SUITES.values():
        seeds = set(spec.seeds())
        rng = TEST_SEEDS if spec.purpose == "test" else TUNING_SEEDS
        assert spec.purpose in ("test", "tuning")
        assert all(s in rng for s in seeds), spec.name
        assert not seeds & seen, spec.name
        seen |= seeds


def test_sampler_default_seed_is_a_training_seed():
    """Without a seed override, the generator's seed comes from the training range (never a test seed)."""
    for s in range(20):
        cfg = sample_config(np.random.default_rng(s), 10, 3)
        assert cfg.seed in TRAINING_SEEDS


def test_same_rng_seed_same_config():
    """The sampler is a pure function of its rng's state and arguments."""
    a = sample_config(np.random.default_rng(5), (8, 12), (2, 4))
    assert sample_config(np.random.default_rng(5), (8, 12), (2, 4)) == a
    assert sample_config(np.random.default_rng(6), (8, 12), (2, 4)) != a


def test_overrides_win_and_unknown_overrides_are_refused():
    """Overrides replace the drawn value; a name that is not a GeneratorConfig field raises InputError."""
    cfg = sample_config(np.random.default_rng(0), 10, 3, balance="hard", seed=42, k=3.0)
    assert (cfg.balance, cfg.seed, cfg.k) == ("hard", 42, 3.0)
    with pytest.raises(InputError, match="'bogus'"):
        sample_config(np.random.default_rng(0), 10, 3, bogus=1)


def test_sampler_covers_every_setting_and_never_zeroes_every_weight():
    """Over 400 draws every map form, mode, kind of k, weight on/off, return, range and release spread occurs."""
    seen = collections.defaultdict(set)
    for s in range(400):
        cfg = sample_config(np.random.default_rng(s), (8, 12), (2, 4))
        validate_config(cfg)
        assert 8 <= cfg.num_tasks <= 12 and 2 <= cfg.num_agvs <= 4
        assert cfg.w_makespan > 0 or cfg.w_mean_completion > 0 or cfg.w_distance > 0
        seen["map"].add(cfg.map)
        seen["balance"].add(cfg.balance)
        seen["deadlines"].add(cfg.deadlines)
        seen["k"].add("integer" if float(cfg.k).is_integer() else "real")
        seen["k_int"].add(cfg.k if float(cfg.k).is_integer() else None)
        for w in ("w_makespan", "w_mean_completion", "w_distance", "alpha"):
            seen[w].add(getattr(cfg, w) > 0)
        seen["return"].add(cfg.return_to_start)
        seen["range"].add(cfg.max_distance is not None)
        seen["release"].add(cfg.release_horizon > 0)
        seen["due"].add(cfg.tightness is not None)
        seen["speed"].add(cfg.speed[0] != cfg.speed[1])
        seen["avail"].add(cfg.available_at[1] > 0)
        seen["time_unit"].add(cfg.time_unit)
        if cfg.balance == "hard":
            assert cfg.zeta >= 1.5
        if cfg.deadlines == "hard" and cfg.tightness is not None:
            assert cfg.tightness[0] >= 3.0 and cfg.release_horizon > 0
    assert seen["map"] == {"warehouse", "graph", "euclidean"}
    assert seen["balance"] == seen["deadlines"] == {"hard", "soft", "off"}
    assert seen["time_unit"] == {"s", "min", "h"}
    assert seen["k"] == {"integer", "real"} and {1.0, 2.0} <= seen["k_int"]
    for key in ("w_makespan", "w_mean_completion", "w_distance", "alpha", "return", "range", "release", "due",
                "speed", "avail"):
        assert seen[key] == {True, False}, key


@pytest.mark.parametrize("num_tasks,num_agvs", [(10, 3), (50, 8), (200, 20)])
def test_sampled_configs_generate_valid_instances_at_every_size(num_tasks, num_agvs):
    """Configs drawn for each suite size generate (validated, compiled) instances of that size."""
    for s in range(3):
        doc = generate_instance(sample_config(np.random.default_rng(s), num_tasks, num_agvs, seed=s))
        assert len(doc["tasks"]) == num_tasks and len(doc["agvs"]) == num_agvs


def test_suite_config_names_carry_the_suite_index_and_seed():
    """Instance i of a suite has seed first_seed + i, and its name says so."""
    spec = SUITES["test/small"]
    cfg = suite_config(spec, 3)
    assert cfg.seed == spec.first_seed + 3
    assert cfg.name.startswith("test-small-04-") and cfg.name.endswith(f"-s{spec.first_seed + 3}")
    assert isinstance(cfg, GeneratorConfig)


def test_make_suite_writes_instances_and_settings(tmp_path):
    """make_suite writes one file per instance and a settings.csv row for each, equal to settings_row."""
    import csv
    import dataclasses

    spec = dataclasses.replace(SUITES["tuning/small"], count=2)
    paths = make_suite(spec, tmp_path)
    assert len(paths) == 2 and all(p.exists() for p in paths)
    with open(tmp_path / "settings.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert [r["instance"] for r in rows] == [p.stem for p in paths]
    assert tuple(rows[0]) == SETTINGS_COLUMNS
    expected = {k: str(v) for k, v in settings_row(suite_config(spec, 0)).items()}
    assert rows[0] == expected
