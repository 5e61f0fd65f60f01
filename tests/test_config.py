"""Tests of the typed training config: published defaults, validation, TOML loading."""

from __future__ import annotations

import dataclasses
import math
import tomllib

import pytest

from jaxswarm.config import (
    KEYS,
    PAPER_AGENT_STEP_BUDGET,
    PRESETS_DIR,
    ConfigError,
    TrainConfig,
    config_from_dict,
    load_config,
)

CONFIGS = PRESETS_DIR


def test_defaults_are_the_published_code_constants():
    cfg = TrainConfig()
    # Config.py of TheMVS/uav_swarm_reinforcement_learning (docs/original-code.md)
    assert cfg.gamma == 0.902865796260127
    assert cfg.epsilon_start == 0.468937067929711
    assert cfg.epsilon_decay == 0.929049010143763
    assert cfg.epsilon_min == 0.05
    assert cfg.memory_size == 60
    assert cfg.batch_size == 63
    assert cfg.epochs == 2
    assert cfg.hidden == 167
    assert (cfg.rows, cfg.cols) == (9, 9)
    # Keras' RMSprop defaults
    assert (cfg.learning_rate, cfg.rms_decay, cfg.rms_eps) == (1e-3, 0.9, 1e-7)
    assert cfg.head == "softmax"
    assert cfg.controller in ("global", "per-uav")
    assert cfg.max_steps is None and cfg.agent_step_budget == PAPER_AGENT_STEP_BUDGET == 1080


def test_frozen_and_replace():
    cfg = TrainConfig()
    with pytest.raises(AttributeError):
        cfg.rows = 5  # type: ignore[misc]
    other = cfg.replace(rows=5)
    assert other.rows == 5 and cfg.rows == 9
    assert set(cfg.to_dict()) == KEYS


def test_num_channels():
    assert TrainConfig().num_channels == 3
    assert TrainConfig(ego_channel=True).num_channels == 4


@pytest.mark.parametrize("k, expected", [(1, 1080), (2, 540), (3, 360), (7, 155), (1080, 1)])
def test_step_budget_from_agent_steps(k, expected):
    cfg = TrainConfig(num_uavs=k)
    assert cfg.step_budget == expected == math.ceil(1080 / k)


def test_step_budget_max_steps_wins():
    assert TrainConfig(num_uavs=3, max_steps=17).step_budget == 17
    assert TrainConfig(num_uavs=2, agent_step_budget=9).step_budget == 5  # ceil(9 / 2)


@pytest.mark.parametrize(
    "changes, words",
    [
        ({"rows": "3"}, ["rows", "'3'"]),
        ({"rows": 1.5}, ["rows", "1.5"]),
        ({"rows": True}, ["rows", "True"]),
        ({"episodes": None}, ["episodes"]),
        ({"terminal_targets": "yes"}, ["terminal_targets", "'yes'"]),
        ({"terminal_targets": 1}, ["terminal_targets"]),
        ({"ego_channel": 0}, ["ego_channel"]),
        ({"gamma": "0.9"}, ["gamma"]),
        ({"learning_rate": True}, ["learning_rate"]),
        ({"max_steps": 2.0}, ["max_steps"]),
        ({"max_steps": False}, ["max_steps"]),
        ({"controller": "both"}, ["controller", "global", "per-uav", "'both'"]),
        ({"target": "mean"}, ["target", "max", "argmax"]),
        ({"head": "relu"}, ["head"]),
        ({"positions_channel": "all"}, ["positions_channel"]),
        ({"train_third_channel": None}, ["train_third_channel"]),
    ],
)
def test_wrong_types_and_literals(changes, words):
    with pytest.raises(ConfigError) as error:
        TrainConfig(**changes)
    message = str(error.value)
    assert "\n" not in message
    for word in words:
        assert word in message


@pytest.mark.parametrize(
    "name",
    [
        "rows",
        "cols",
        "num_uavs",
        "episodes",
        "seeds",
        "hidden",
        "memory_size",
        "batch_size",
        "epochs",
        "agent_step_budget",
    ],
)
@pytest.mark.parametrize("value", [0, -3])
def test_non_positive_counts(name, value):
    with pytest.raises(ConfigError, match=name):
        TrainConfig(**{name: value})


def test_max_steps_zero_or_negative():
    for value in (0, -1):
        with pytest.raises(ConfigError, match="max_steps"):
            TrainConfig(max_steps=value)
    assert TrainConfig(max_steps=1).step_budget == 1


@pytest.mark.parametrize(
    "changes, name",
    [
        ({"seed": -1}, "seed"),
        ({"gamma": 1.5}, "gamma"),
        ({"gamma": -0.1}, "gamma"),
        ({"epsilon_start": 2.0}, "epsilon_start"),
        ({"epsilon_decay": -0.5}, "epsilon_decay"),
        ({"epsilon_min": 1.01}, "epsilon_min"),
        ({"rms_decay": 1.2}, "rms_decay"),
        ({"gamma": float("nan")}, "gamma"),
        ({"learning_rate": 0.0}, "learning_rate"),
        ({"learning_rate": -1e-3}, "learning_rate"),
        ({"rms_eps": 0.0}, "rms_eps"),
    ],
)
def test_out_of_range_numbers(changes, name):
    with pytest.raises(ConfigError, match=name):
        TrainConfig(**changes)


def test_ints_accepted_for_floats_and_edges_of_ranges():
    cfg = TrainConfig(gamma=1, epsilon_start=0, epsilon_min=0, learning_rate=1)
    assert cfg.gamma == 1 and cfg.epsilon_start == 0 and cfg.learning_rate == 1
    assert TrainConfig(seed=0).seed == 0


def test_config_error_is_a_value_error():
    assert issubclass(ConfigError, ValueError)


def test_unknown_key_names_the_key():
    with pytest.raises(ConfigError, match="learnig_rate") as error:
        config_from_dict({"learnig_rate": 0.1})
    assert "\n" not in str(error.value)
    with pytest.raises(ConfigError, match="bogus"):
        config_from_dict({"learner": {"gamma": 0.5, "bogus": 1}})


def test_sections_flattened_and_dashes_allowed():
    cfg = config_from_dict(
        {
            "task": {"rows": 4, "cols": 6, "num-uavs": 2},
            "learner": {"gamma": 0.5, "head": "linear"},
            "episodes": 7,
        }
    )
    assert (cfg.rows, cfg.cols, cfg.num_uavs, cfg.gamma, cfg.head) == (4, 6, 2, 0.5, "linear")
    assert cfg.episodes == 7
    assert cfg.hidden == 167  # untouched keys keep the defaults


def test_base_config_is_kept():
    base = TrainConfig(rows=5, cols=5)
    cfg = config_from_dict({"num_uavs": 2}, base)
    assert (cfg.rows, cfg.cols, cfg.num_uavs) == (5, 5, 2)
    assert base.num_uavs == 3  # the base is not mutated


def test_values_are_validated_after_flattening():
    with pytest.raises(ConfigError, match="rows"):
        config_from_dict({"task": {"rows": 0}})


def test_load_config_toml_sections(tmp_path):
    path = tmp_path / "run.toml"
    path.write_text(
        '[task]\nrows = 3\ncols = 5\nnum_uavs = 2\nmax_steps = 12\n\n[learner]\ntarget = "argmax"\n'
        'terminal_targets = false\nlearning_rate = 0.01\n\n[run]\ncontroller = "per-uav"\n'
    )
    cfg = load_config(path)
    assert (cfg.rows, cfg.cols, cfg.num_uavs, cfg.step_budget) == (3, 5, 2, 12)
    assert cfg.target == "argmax" and cfg.terminal_targets is False
    assert cfg.learning_rate == 0.01 and cfg.controller == "per-uav"


def test_load_config_missing_file(tmp_path):
    path = tmp_path / "nope.toml"
    with pytest.raises(ConfigError) as error:
        load_config(path)
    message = str(error.value)
    assert "\n" not in message and "nope.toml" in message and "not exist" in message


def test_load_config_invalid_toml(tmp_path):
    path = tmp_path / "bad.toml"
    path.write_text("rows = = 3\n[learner\n")
    with pytest.raises(ConfigError) as error:
        load_config(path)
    message = str(error.value)
    assert "\n" not in message and "bad.toml" in message and "TOML" in message


def test_load_config_bad_value_names_file_and_key(tmp_path):
    path = tmp_path / "typo.toml"
    path.write_text('[learner]\ncontroler = "global"\n')
    with pytest.raises(ConfigError) as error:
        load_config(path)
    message = str(error.value)
    assert "\n" not in message and "typo.toml" in message and "controler" in message
    path.write_text("[task]\nrows = 2.5\n")
    with pytest.raises(ConfigError, match="rows"):
        load_config(path)


@pytest.mark.parametrize("name", ["paper", "original-code", "improved"])
def test_presets_load_exactly_what_their_files_say(name):
    """Every value of the preset file (read here with tomllib alone) reaches the config, and
    every key the file leaves out keeps TrainConfig's default."""
    path = CONFIGS / f"{name}.toml"
    raw: dict = {}
    for key, value in tomllib.loads(path.read_text()).items():
        raw.update(value if isinstance(value, dict) else {key: value})
    cfg = load_config(path)
    assert raw, "a preset sets something"
    for key, value in raw.items():
        assert getattr(cfg, key) == value, key
    default = TrainConfig()
    for field in dataclasses.fields(TrainConfig):
        if field.name not in raw:
            assert getattr(cfg, field.name) == getattr(default, field.name), field.name


def test_original_code_preset_selects_the_defects():
    path = CONFIGS / "original-code.toml"
    if not path.is_file():
        pytest.skip(f"preset {path} not present")
    cfg = load_config(path)
    assert cfg.target == "argmax" and cfg.terminal_targets is False  # defects 1, 2
    assert cfg.train_third_channel == "zeros" and cfg.positions_channel == "trail"  # 3, 4
    assert cfg.reset_global_net_each_episode and cfg.persist_revisit_counter  # 6, 7
    assert cfg.head == "softmax"  # 8
