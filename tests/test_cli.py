"""Command-line tools: argument errors, the run folder, determinism, presets, fields, plans.

The mains are called in-process (``capsys``); the square runs and one error go through the real
console behaviour in a subprocess (the runs share a persistent compilation cache: one compile).
Training runs are tiny (2x3 / field 6x7, 2 seeds, 1-2 episodes, short budgets); tests that only
need argument handling replace ``cli.run_training`` by a stub that raises ``TrainingStarted``, so a
missed check can never start a long default run.
"""

from __future__ import annotations

import contextlib
import csv
import io
import json
import math
import signal
import subprocess
import sys
import time
import tomllib
from pathlib import Path

import numpy as np
import pytest

from jaxswarm.classic import planner as baselines
from jaxswarm.cli import common
from jaxswarm.cli import export as export_cli
from jaxswarm.cli import plan as plan_cli
from jaxswarm.cli import train as cli
from jaxswarm.config import PAPER_AGENT_STEP_BUDGET, TrainConfig, flatten_sections, preset_path
from jaxswarm.geo import drone
from jaxswarm.runtime.tasks import FieldOptions, build_task, field_grid
from jaxswarm.store import checkpoint as ckpt
from jaxswarm.store.runs import config_to_toml
from tests.conftest import REPO
from tests.conftest import subprocess_env as _subprocess_env

DATA = REPO / "tests" / "data"
NL_FIELD = DATA / "nl_field_188.wkt"
CORUNA = DATA / "original_data.json"  # the published code's data.json: 3 drones

SQUARE_ARGS = [
    "--config",
    "improved",
    "--map",
    "2x3",
    "--uavs",
    "2",
    "--seeds",
    "2",
    "--episodes",
    "2",
]
SQUARE_ARGS += ["--max-steps", "20", "--quiet"]
ONE_DRONE_TOML = """\
[[drone]]
name = "test drone"
battery_min = 20
speed_m_s = 10
image_width_px = 4000
image_height_px = 3000
view_angle_deg = 90
height_m = 30
"""
BAD_DRONE_TOML = ONE_DRONE_TOML.replace("speed_m_s = 10", "speed_m_s = -5")
SUMMARY_KEYS = {
    "solutions_per_seed_mean",
    "solutions_per_seed_ci95",
    "best_makespan",
    "median_makespan",
    "makespan_lower_bound",
    "pa_mean",
    "agent_steps",
    "agent_steps_per_s",
    "compile_s",
    "wasted_share",
}
PLAN_FILES = ("uav0.plan", "uav0.geojson", "uav0.kml", "uav0.waypoints")
PLAN_FILES += ("swarm.geojson", "swarm.png")


class TrainingStarted(BaseException):
    """Raised by the stub in place of training: the CLI got past its argument checks (a
    BaseException, so the CLI's report of internal errors lets it through)."""


@pytest.fixture
def no_training(monkeypatch, tmp_path):
    def stub(*args, **kwargs):
        raise TrainingStarted

    monkeypatch.setattr(cli, "run_training", stub)
    monkeypatch.chdir(tmp_path)  # the default run folder is relative: keep it out of the repo


def _error_line(capsys, prog: str) -> str:
    """The single stderr line of a user error, checked for form; returns it."""
    captured = capsys.readouterr()
    assert "Traceback" not in captured.err
    lines = captured.err.strip().splitlines()
    assert len(lines) == 1, captured.err
    assert lines[0].startswith(f"jaxswarm-{prog}: error: "), lines[0]
    return lines[0]


def _run_main(main, argv: list[str]) -> tuple[int, str, str]:
    """Call a main in-process (for module-scoped fixtures, where capsys is unavailable)."""
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = main(argv)
    return code, out.getvalue(), err.getvalue()


def _console(main: str, argv: list[str], cwd: Path, **env: str) -> subprocess.CompletedProcess:
    """Run ``jaxswarm.cli.<main>`` as the console script does: exit code from SystemExit."""
    module = main.removesuffix("_main")
    code = f"from jaxswarm.cli.{module} import {main}; raise SystemExit({main}({argv!r}))"
    return subprocess.run(
        [sys.executable, "-c", code],
        cwd=cwd,
        env=_subprocess_env(**env),
        capture_output=True,
        text=True,
        timeout=300,
    )


def _parse(argv: list[str]):
    return cli.train_parser().parse_args(argv)


def _task(args):
    """The config and task ``jaxswarm-train`` would train for parsed flags."""
    cfg = cli.resolve_config(args)
    return build_task(cfg, common.field_options(args, (cfg.rows, cfg.cols) if args.map else None))


def _read_csv(path: Path) -> tuple[list[str], list[dict[str, str]]]:
    with open(path, newline="") as f:
        reader = csv.DictReader(f)
        return list(reader.fieldnames or []), list(reader)


def _plan_coordinates(path: Path) -> list[tuple[int, list[float]]]:
    items = json.loads(path.read_text())["mission"]["items"]
    return [(item["command"], item["params"]) for item in items]


# ------------------------------------------------------------------------- argument errors ---


@pytest.fixture
def bad_files(tmp_path: Path) -> dict[str, str]:
    files = {
        "unknown": ("unknown.toml", "episodes = 3\nbogus_key = 1\n"),
        "wrongtype": ("wrongtype.toml", 'episodes = "ten"\n'),
        "bowtie": ("bowtie.wkt", "POLYGON ((5 50, 5.01 50.01, 5.01 50, 5 50.01, 5 50))\n"),
        "baddrone": ("bad_drone.toml", BAD_DRONE_TOML),
    }
    paths = {}
    for key, (name, text) in files.items():
        (tmp_path / name).write_text(text)
        paths[key] = str(tmp_path / name)
    paths["field"] = str(NL_FIELD)
    paths["missing"] = str(tmp_path / "no_such_field.wkt")
    paths["nodrones"] = str(tmp_path / "no_such_drones.toml")
    return paths


TRAIN_ERRORS = [
    (["--map", "9x"], "'9x'"),
    (["--map", "0x5"], "'0x5'"),
    (["--map", "abc"], "'abc'"),
    (["--uavs", "0"], "--uavs"),
    (["--seeds", "-1"], "--seeds"),
    (["--seeds", "0"], "--seeds"),
    (["--episodes", "0"], "--episodes"),
    (["--max-steps", "0"], "--max-steps"),
    (["--seed", "-3"], "--seed"),
    (["--controller", "both"], "'both'"),
    (["--config", "missing.toml"], "missing.toml"),
    (["--config", "{unknown}"], "bogus_key"),
    (["--config", "{wrongtype}"], "episodes"),
    (["--field", "{missing}"], "no_such_field.wkt"),
    (["--field", "{bowtie}"], "self-intersection"),
    (["--field", "{field}", "--drones", "{baddrone}"], "speed_m_s"),
    (["--field", "{field}", "--drones", "{nodrones}"], "no_such_drones.toml"),
    (["--field", "{field}", "--cell-size", "-1"], "--cell-size"),
    (["--drones", "{baddrone}"], "--drones needs --field"),
    (["--cell-size", "5"], "--cell-size needs --field"),
    (["--map", "3x3", "--no-such-flag"], "--no-such-flag"),
]


@pytest.mark.parametrize(
    ("argv", "named"), TRAIN_ERRORS, ids=[" ".join(a) for a, _ in TRAIN_ERRORS]
)
def test_train_bad_arguments_exit_2_with_one_line(argv, named, bad_files, capsys, no_training):
    argv = [arg.format(**bad_files) for arg in argv]
    assert cli.train_main(argv) == 2
    line = _error_line(capsys, "train")
    assert named.lower() in line.lower(), line


def test_config_error_names_the_file_and_key(tmp_path, capsys, no_training):
    bad = tmp_path / "neg.toml"
    bad.write_text("[run]\nepisodes = 0\n")
    assert cli.train_main(["--config", str(bad)]) == 2
    line = _error_line(capsys, "train")
    assert "neg.toml" in line and "episodes" in line


def test_export_not_a_run_folder(tmp_path, capsys):
    assert export_cli.export_main([str(tmp_path)]) == 2
    assert "not a jaxswarm run folder" in _error_line(capsys, "export")


@pytest.mark.slow
def test_export_square_run_needs_field(square_run, capsys):
    out, _, _ = square_run
    assert export_cli.export_main([str(out)]) == 2
    assert "--field" in _error_line(capsys, "export")
    assert not (out / "plans").exists()


@pytest.mark.slow
def test_export_seed_out_of_range(field_run, tmp_path, capsys):
    out, _, _ = field_run
    assert export_cli.export_main([str(out), "--seed", "2", "--out", str(tmp_path)]) == 2
    assert "--seed 2" in _error_line(capsys, "export")


PLAN_ERRORS = [
    ([], "exactly one of --map"),
    (["--map", "3x3", "--field", str(NL_FIELD)], "exactly one of --map"),
    (["--map", "3x3", "--uavs", "0"], "--uavs"),
    (["--map", "3x"], "'3x'"),
]


@pytest.mark.parametrize(("argv", "named"), PLAN_ERRORS, ids=[" ".join(a) for a, _ in PLAN_ERRORS])
def test_plan_bad_arguments_exit_2_with_one_line(argv, named, capsys):
    assert plan_cli.plan_main(argv) == 2
    assert named in _error_line(capsys, "plan")


@pytest.mark.slow
def test_console_error_is_one_line_without_traceback(tmp_path):
    result = _console("train_main", ["--map", "9x"], tmp_path)
    assert result.returncode == 2
    assert "Traceback" not in result.stderr
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("jaxswarm-train: error: bad map '9x'")
    assert result.stdout == ""


# ------------------------------------------------------------------ flags that are ignored ---


def test_train_rotated_needs_field(capsys, no_training):
    assert cli.train_main(["--map", "3x3", "--rotated", "--quiet"]) == 2
    assert "--rotated needs --field" in _error_line(capsys, "train")


@pytest.mark.parametrize("flag", [["--cell-size", "5"], ["--drones", "x.toml"], ["--rotated"]])
def test_plan_field_flags_need_field(flag, capsys):
    assert plan_cli.plan_main(["--map", "3x3", *flag]) == 2
    assert "needs --field" in _error_line(capsys, "plan")


def test_train_out_is_a_file_fails_before_training(tmp_path, capsys, no_training):
    taken = tmp_path / "taken"
    taken.write_text("not a folder")
    assert cli.train_main([*SQUARE_ARGS, "--out", str(taken)]) == 2
    assert str(taken) in _error_line(capsys, "train")


# -------------------------------------------------------------------- config resolution ---


def test_default_job_resolves_to_default_run():
    args = _parse([])
    cfg = cli.resolve_config(args)
    assert cfg == TrainConfig(**cli.DEFAULT_RUN)
    for key, value in cli.DEFAULT_RUN.items():
        assert getattr(cfg, key) == value, key
    assert cfg.controller == "global" and cfg.max_steps is None
    assert cfg.step_budget == math.ceil(PAPER_AGENT_STEP_BUDGET / cfg.num_uavs)
    cfg, task = build_task(cfg, common.field_options(args, None))
    assert task.grid.shape == (cfg.rows, cfg.cols) and task.drones == ()
    assert "agent-steps" in task.budget_note and task.recipe["kind"] == "square"


def test_default_job_banner_without_training(capsys, no_training):
    with pytest.raises(TrainingStarted):
        cli.train_main([])
    out = capsys.readouterr().out
    d = cli.DEFAULT_RUN
    banner = f"{d['rows']}x{d['cols']} map, {d['num_uavs']} UAV(s), global; "
    assert banner + f"{d['seeds']} seeds x {d['episodes']} episodes" in out
    budget = math.ceil(PAPER_AGENT_STEP_BUDGET / d["num_uavs"])
    assert f"step budget: {budget} steps per episode" in out


def test_flags_override_config_file_over_defaults(tmp_path):
    path = tmp_path / "mine.toml"
    path.write_text('[run]\nepisodes = 5\nseeds = 3\ncontroller = "per-uav"\n')
    cfg = cli.resolve_config(_parse(["--config", str(path), "--episodes", "7", "--map", "2x3"]))
    assert (cfg.episodes, cfg.seeds, cfg.controller) == (7, 3, "per-uav")
    assert (cfg.rows, cfg.cols) == (2, 3)  # the flag
    assert cfg.num_uavs == cli.DEFAULT_RUN["num_uavs"]


def documented_switches() -> dict[str, dict[str, object]]:
    """docs/original-code.md's table "Which preset sets which switch", per preset: what users
    read, written independently of the preset files."""
    table = (REPO / "docs" / "original-code.md").read_text()
    table = table.split("## Which preset sets which switch", 1)[1].split("\n## ", 1)[0]
    lines = [line for line in table.splitlines() if line.startswith("| ")]
    presets = [cell.strip(" `") for cell in lines[0].strip("|").split("|")[1:4]]

    def parse(cell: str):
        if cell in ("true", "false"):
            return cell == "true"
        try:
            return float(cell)
        except ValueError:
            return cell

    out: dict[str, dict[str, object]] = {name: {} for name in presets}
    for line in lines[1:]:
        cells = [cell.strip() for cell in line.strip("|").split("|")]
        for name, cell in zip(presets, cells[1:4], strict=True):
            out[name][cells[0].strip("`")] = parse(cell)
    return out


DEFAULT_REWARDS = {  # a preset that sets no reward plays the task's: the published code's
    "new_cell_reward": 358.736076826821,
    "revisit_reward": -31.1376955791041,
    "invalid_reward": -225.171111437135,
}


@pytest.mark.parametrize("preset", common.PAPER_PRESETS)
def test_preset_resolves_to_its_switches(preset, tmp_path):
    cfg = cli.resolve_config(_parse(["--config", preset, "--episodes", "3"]))
    written = tomllib.loads(config_to_toml(cfg))  # what the run folder's config.toml holds
    documented = documented_switches()[preset]
    assert len(documented) >= 17  # every switch and constant of the table
    for key, value in documented.items():
        assert written.get(key, DEFAULT_REWARDS.get(key)) == value, key
    # and the preset file sets each of them itself (a default cannot move a preset)
    from_file = flatten_sections(tomllib.loads(preset_path(preset).read_text()))
    constants = {"gamma", "epsilon_start", "epsilon_decay", *DEFAULT_REWARDS}
    missing = set(documented) - set(from_file) - (constants if preset == "original-code" else set())
    assert not missing, missing
    for key in ("rows", "cols", "num_uavs", "seeds"):
        assert written[key] == cli.DEFAULT_RUN[key], key  # the main job's defaults are kept
    assert written["episodes"] == 3  # the flag wins over the preset
    (tmp_path / "again.toml").write_text(config_to_toml(cfg))
    assert cli.resolve_config(_parse(["--config", str(tmp_path / "again.toml")])) == cfg


def test_presets_differ():
    configs = [cli.resolve_config(_parse(["--config", p])) for p in common.PAPER_PRESETS]
    assert len(set(configs)) == len(common.PAPER_PRESETS)


# ------------------------------------------------------------------------- a square run ---


@pytest.fixture(scope="module")
def jax_cache(tmp_path_factory) -> dict[str, str]:
    """Environment for console runs that share a persistent compilation cache (one compile)."""
    return {
        "JAX_COMPILATION_CACHE_DIR": str(tmp_path_factory.mktemp("jax-cache")),
        "JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS": "0",
        "JAX_PERSISTENT_CACHE_MIN_ENTRY_SIZE_BYTES": "0",
    }


@pytest.fixture(scope="module")
def square_run(tmp_path_factory, jax_cache):
    """A tiny run through the console entry point (its compile is reused by the reruns)."""
    root = tmp_path_factory.mktemp("square")
    out = root / "run"
    result = _console("train_main", [*SQUARE_ARGS, "--out", str(out)], root, **jax_cache)
    assert result.returncode == 0, result.stderr
    return out, result.stdout, result.stderr


@pytest.mark.slow
def test_square_run_writes_the_run_folder(square_run):
    out, stdout, stderr = square_run
    names = {p.name for p in out.iterdir()}
    expected = {"config.toml", "task.json", "metrics.csv", "summary.json", "paths.npz"}
    assert names == expected | {"params.msgpack"}  # no .tmp leftovers, no plans/
    assert "Traceback" not in stderr
    assert "2x3 map, 2 UAV(s), global: 2 seeds" in stdout
    for row in ("solutions per seed", "best makespan (steps)", "lower bound", "PA = VA / TA"):
        assert row in stdout
    assert f"run folder: {out}" in stdout
    assert json.loads((out / "task.json").read_text()) == {"kind": "square", "rows": 2, "cols": 3}


@pytest.mark.slow
def test_square_run_config_loads_back(square_run):
    out, _, _ = square_run
    original = cli.resolve_config(_parse(SQUARE_ARGS))
    reloaded = cli.resolve_config(_parse(["--config", str(out / "config.toml")]))
    assert original.forward == "auto"  # the run folder records what ran: the kernel here
    assert reloaded == original.replace(forward="kernel")
    assert (reloaded.rows, reloaded.cols, reloaded.max_steps, reloaded.episodes) == (2, 3, 20, 2)
    written = tomllib.loads((out / "config.toml").read_text())
    for key, value in documented_switches()["improved"].items():
        assert written.get(key, DEFAULT_REWARDS.get(key)) == value, key


@pytest.mark.slow
def test_square_run_metrics_and_summary_agree(square_run):
    out, _, _ = square_run
    seeds, episodes, k, budget = 2, 2, 2, 20
    header, rows = _read_csv(out / "metrics.csv")
    expected = ["seed", "episode", "solved", "steps", "visited", "epsilon", "loss", "nonfinite"]
    expected += ["va", "ta", "pa", "reward", "va_0", "va_1", "ta_0", "ta_1"]
    expected += ["reward_0", "reward_1"]
    assert header == expected
    assert len(rows) == seeds * episodes
    assert [(int(r["seed"]), int(r["episode"])) for r in rows] == [
        (s, e) for s in range(seeds) for e in range(episodes)
    ]
    solved = np.array([int(r["solved"]) for r in rows]).reshape(seeds, episodes)
    steps = np.array([int(r["steps"]) for r in rows]).reshape(seeds, episodes)
    for r in rows:
        va, ta = int(r["va"]), int(r["ta"])
        assert va == sum(int(r[f"va_{i}"]) for i in range(k))
        assert ta == sum(int(r[f"ta_{i}"]) for i in range(k))
        assert all(int(r[f"ta_{i}"]) == int(r["steps"]) for i in range(k))  # one action a step
        assert float(r["pa"]) == pytest.approx(va / ta, rel=1e-5)
        assert 1 <= int(r["steps"]) <= budget and 1 <= int(r["visited"]) <= 6
        assert (int(r["visited"]) == 6) == bool(int(r["solved"]))
        assert int(r["nonfinite"]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert set(summary) >= SUMMARY_KEYS
    assert summary["solutions_per_seed_mean"] == pytest.approx(solved.sum(axis=1).mean())
    low, high = summary["solutions_per_seed_ci95"]
    assert low <= summary["solutions_per_seed_mean"] <= high
    assert summary["makespan_lower_bound"] == 3  # ceil((6 - 1) / 2)
    assert summary["agent_steps"] == sum(int(r["ta"]) for r in rows)
    if solved.any():
        assert summary["best_makespan"] == steps[solved == 1].min()
        assert summary["median_makespan"] == pytest.approx(np.median(steps[solved == 1]))
        assert summary["best_makespan"] >= summary["makespan_lower_bound"]
    else:
        assert summary["best_makespan"] is None and summary["median_makespan"] is None
    assert 0.0 <= summary["pa_mean"] <= 1.0 and 0.0 <= summary["wasted_share"] < 1.0
    assert summary["compile_s"] > 0 and summary["agent_steps_per_s"] > 0
    assert summary["step_budget"] == budget


@pytest.mark.slow
def test_square_run_best_paths_are_valid(square_run):
    out, _, _ = square_run
    saved = np.load(out / "paths.npz")
    seeds, k, budget = 2, 2, 20
    assert saved["best_path"].shape == (seeds, budget + 1, k, 2)
    assert saved["visitable"].shape == (2, 3) and saved["visitable"].all()
    _, rows = _read_csv(out / "metrics.csv")
    by_cell = {(int(r["seed"]), int(r["episode"])): r for r in rows}
    num_solved = 0
    for s in range(seeds):
        episode, steps = int(saved["best_episode"][s]), int(saved["best_steps"][s])
        record = by_cell[(s, episode)]
        assert steps == int(record["steps"])
        path = saved["best_path"][s, : steps + 1]  # (T + 1, k, 2) row, col
        assert (path[0] == saved["start"]).all()
        assert (path[..., 0] >= 0).all() and (path[..., 0] < 2).all()
        assert (path[..., 1] >= 0).all() and (path[..., 1] < 3).all()
        moves = np.abs(np.diff(path, axis=0)).sum(axis=-1)  # (T, k): 1 a move, 0 a stay
        assert (moves <= 1).all()
        visited = {tuple(cell) for cell in path.reshape(-1, 2).tolist()}
        assert len(visited) == int(record["visited"])
        if int(record["solved"]):
            num_solved += 1
            assert visited == {(r, c) for r in range(2) for c in range(3)}
            assert int(saved["best_score"][s]) == 1_000_000 - steps
    assert num_solved > 0, "no seed solved a 2x3 map in 2 episodes of 20 steps"


@pytest.mark.slow
def test_square_run_params_load(square_run):
    import jax
    from flax import serialization

    out, _, _ = square_run
    restored = serialization.msgpack_restore((out / "params.msgpack").read_bytes())
    leaves = jax.tree_util.tree_leaves(restored)
    assert leaves
    for leaf in leaves:
        assert np.asarray(leaf).shape[0] == 2  # one network per seed
        assert np.isfinite(np.asarray(leaf)).all()


# ---------------------------------------------------------------------------- determinism ---


@pytest.mark.slow
def test_same_seed_same_results_through_the_console(square_run, jax_cache, tmp_path):
    first, _, _ = square_run  # --seed 0 (the default)
    for name, seed in (("again", "0"), ("other", "1")):
        argv = [*SQUARE_ARGS, "--seed", seed, "--out", str(tmp_path / name)]
        result = _console("train_main", argv, tmp_path, **jax_cache)
        assert result.returncode == 0, result.stderr
        assert "Traceback" not in result.stderr
    metrics = {name: (tmp_path / name / "metrics.csv").read_text() for name in ("again", "other")}
    assert metrics["again"] == (first / "metrics.csv").read_text()
    assert metrics["other"] != metrics["again"]
    params = (first / "params.msgpack").read_bytes()
    assert (tmp_path / "again" / "params.msgpack").read_bytes() == params
    assert (tmp_path / "other" / "params.msgpack").read_bytes() != params


def _played(run: Path) -> int:
    with open(run / "metrics.csv") as f:
        return sum(int(row["steps"]) for row in csv.DictReader(f))


@pytest.mark.slow
def test_seed_block_layouts_play_every_seed(square_run, tmp_path, capsys):
    """Blocks of vmapped seeds (here 1 block of 2) give a complete run; the default on CPU
    plays the seeds one at a time and so executes exactly the steps it plays."""
    first, _, _ = square_run
    default = json.loads((first / "summary.json").read_text())
    assert default["seed_block"] == 1
    assert default["executed_env_steps"] == _played(first)
    out = tmp_path / "block2"
    assert cli.train_main([*SQUARE_ARGS, "--seed-block", "2", "--out", str(out)]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["seed_block"] == 2
    played = _played(out)
    assert summary["executed_env_steps"] >= played
    assert summary["wasted_share"] == pytest.approx(1 - played / summary["executed_env_steps"])


# -------------------------------------------------------------------------------- fields ---


@pytest.fixture(scope="module")
def field_run(tmp_path_factory):
    root = tmp_path_factory.mktemp("field")
    drones = root / "one_drone.toml"
    drones.write_text(ONE_DRONE_TOML)
    out = root / "run"
    argv = ["--field", str(NL_FIELD), "--drones", str(drones), "--cell-size", "20"]
    argv += ["--uavs", "2", "--seeds", "2", "--episodes", "1", "--max-steps", "30", "--quiet"]
    code, stdout, stderr = _run_main(cli.train_main, [*argv, "--out", str(out)])
    assert code == 0, stderr
    return out, stdout, stderr


@pytest.mark.slow
def test_field_run_writes_flight_plans(field_run):
    out, stdout, _ = field_run
    plans = out / "plans"
    for name in (*PLAN_FILES, "uav1.plan"):
        assert (plans / name).is_file(), name
    assert not (plans / "uav2.plan").exists()
    summary = json.loads((out / "summary.json").read_text())
    flight = summary["flight_plans"]
    assert flight["seed"] in (0, 1)
    assert [uav["uav"] for uav in flight["uavs"]] == [0, 1]
    assert flight["cell_size_m"] == [20.0, 20.0]
    assert summary["step_budget"] == 30 and "battery would allow" in summary["step_budget_from"]
    assert "flight plans:" in stdout and "6x7 grid of 20.00 x 20.00 m cells" in stdout
    task = json.loads((out / "task.json").read_text())
    assert task["kind"] == "field" and task["cell_size"] == 20.0
    assert Path(task["field"]) == NL_FIELD.resolve()
    assert cli.resolve_config(_parse(["--config", str(out / "config.toml")])).rows == 6


@pytest.mark.slow
def test_export_reproduces_the_training_waypoints(field_run, tmp_path, capsys):
    out, _, _ = field_run
    other = tmp_path / "exported"
    assert export_cli.export_main([str(out), "--out", str(other)]) == 0
    assert "flight plans:" in capsys.readouterr().out
    for uav in (0, 1):
        trained = _plan_coordinates(out / "plans" / f"uav{uav}.plan")
        exported = _plan_coordinates(other / "plans" / f"uav{uav}.plan")
        assert exported == trained
        assert len(trained) > 3
    waypoints = (out / "plans" / "uav0.waypoints").read_text()
    assert (other / "plans" / "uav0.waypoints").read_text() == waypoints


def test_data_json_field_defaults_to_its_drones(capsys, no_training):
    args = _parse(["--field", str(CORUNA), "--seeds", "2", "--episodes", "1", "--quiet"])
    cfg, task = _task(args)
    assert cfg.num_uavs == 3 and len(task.drones) == 3
    assert task.budget_note.startswith("battery: ")
    budget = drone.step_budget(task.drones, task.grid.cell_size_m).max_steps
    assert cfg.max_steps == budget == cfg.step_budget
    assert (cfg.rows, cfg.cols) == task.grid.shape
    with pytest.raises(TrainingStarted):
        cli.train_main(["--field", str(CORUNA), "--seeds", "2", "--episodes", "1", "--quiet"])
    out = capsys.readouterr().out
    assert "3 UAV(s)" in out
    assert f"step budget: {budget} steps per episode, from battery: " in out
    assert "limiting drone" in out


def test_data_json_field_with_max_steps_notes_the_battery():
    args = _parse(["--field", str(CORUNA), "--max-steps", "30"])
    cfg, task = _task(args)
    assert cfg.step_budget == 30 and "battery would allow" in task.budget_note


def test_default_drones_with_fewer_uavs():
    args = _parse(["--field", str(NL_FIELD), "--cell-size", "20", "--uavs", "2"])
    cfg, task = _task(args)
    assert cfg.num_uavs == 2 and task.env_params.num_uavs == 2


# --------------------------------------------------------------------------------- plan ---


def test_plan_square_map(tmp_path, capsys):
    assert plan_cli.plan_main(["--map", "5x5", "--uavs", "2"]) == 0
    out = capsys.readouterr().out
    assert "makespan 12 steps, lower bound 12" in out and "2 UAV(s)" in out
    assert plan_cli.plan_main(["--map", "5x5", "--uavs", "2", "--out", str(tmp_path)]) == 0
    record = json.loads((tmp_path / "paths.json").read_text())
    assert (record["makespan"], record["lower_bound"], record["gap_percent"]) == (12, 12, 0.0)
    paths = [np.asarray(p) for p in record["paths"]]
    assert len(paths) == 2 and max(len(p) - 1 for p in paths) == 12
    baselines.validate_paths(np.ones((5, 5), bool), (0, 0), paths)
    assert not (tmp_path / "plans").exists()  # no geo-reference, no flight plans


def test_plan_non_square_map_paths_valid(tmp_path):
    code, stdout, _ = _run_main(
        plan_cli.plan_main, ["--map", "2x5", "--uavs", "3", "--out", str(tmp_path)]
    )
    assert code == 0 and "2x5 grid, 10 visitable cells, 3 UAV(s)" in stdout
    record = json.loads((tmp_path / "paths.json").read_text())
    baselines.validate_paths(
        np.ones((2, 5), bool), (0, 0), [np.asarray(p) for p in record["paths"]]
    )
    assert record["makespan"] >= record["lower_bound"] >= 5  # the far corner is 5 moves away


def test_plan_field_writes_flight_plans(tmp_path, capsys):
    argv = ["--field", str(NL_FIELD), "--cell-size", "20", "--uavs", "2", "--out", str(tmp_path)]
    assert plan_cli.plan_main(argv) == 0
    out = capsys.readouterr().out
    assert "6x7 grid, 35 visitable cells, 2 UAV(s)" in out and "flight plans:" in out
    for name in (*PLAN_FILES, "uav1.plan"):
        assert (tmp_path / "plans" / name).is_file(), name
    record = json.loads((tmp_path / "paths.json").read_text())
    grid, _ = field_grid(FieldOptions(NL_FIELD, cell_size=20.0))
    paths = [np.asarray(p) for p in record["paths"]]
    assert len(paths) == 2
    baselines.validate_paths(grid.visitable, grid.start, paths)


# ------------------------------------------------------------------ checkpoints and resume ---


@pytest.mark.slow
def test_sigkilled_console_run_resumes_to_the_uninterrupted_run(jax_cache, tmp_path):
    """``--checkpoint-every 1 --chunk 1`` checkpoints after every step; a SIGKILL at a random
    checkpoint, then ``--resume``, gives the same metrics, parameters and executed steps as the
    same run without checkpoints (one execution path: checkpoints do not change the rounding)."""
    argv = [*SQUARE_ARGS, "--episodes", "6"]
    straight = _console(
        "train_main", [*argv, "--out", str(tmp_path / "straight")], tmp_path, **jax_cache
    )
    assert straight.returncode == 0, straight.stderr
    run_dir = tmp_path / "killed"
    flags = [*argv, "--chunk", "1", "--checkpoint-every", "1", "--out", str(run_dir)]
    code = f"from jaxswarm.cli.train import train_main; raise SystemExit(train_main({flags!r}))"
    victim = subprocess.Popen(
        [sys.executable, "-c", code],
        cwd=tmp_path,
        env=_subprocess_env(**jax_cache),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    target = np.random.default_rng().integers(1, 6)
    deadline = time.monotonic() + 240
    while victim.poll() is None:
        found = ckpt.list_checkpoints(run_dir)
        if found and int(found[-1].name[5:13]) >= target:
            break
        assert time.monotonic() < deadline, "no checkpoint appeared"
        time.sleep(0.002)
    victim.send_signal(signal.SIGKILL)
    _, err = victim.communicate(timeout=60)
    assert victim.returncode == -signal.SIGKILL, f"the run ended before the kill: {err[-2000:]}"
    assert not (run_dir / "metrics.csv").exists()
    resumed = _console("train_main", [*flags[:-2], "--resume", str(run_dir)], tmp_path, **jax_cache)
    assert resumed.returncode == 0, resumed.stderr
    assert "resuming from" in resumed.stdout
    for name in ("metrics.csv", "params.msgpack"):
        assert (run_dir / name).read_bytes() == (tmp_path / "straight" / name).read_bytes(), name
    a, b = (json.loads((d / "summary.json").read_text()) for d in (tmp_path / "straight", run_dir))
    assert a["executed_env_steps"] == b["executed_env_steps"]
    assert a["solutions_per_seed_mean"] == b["solutions_per_seed_mean"]


@pytest.mark.slow
def test_resume_with_other_settings_is_a_one_line_error(jax_cache, tmp_path, capsys):
    run_dir = tmp_path / "run"
    flags = [*SQUARE_ARGS, "--checkpoint-every", "50", "--out", str(run_dir)]
    assert cli.train_main(flags) == 0
    capsys.readouterr()
    changes = (
        (["--episodes", "3"], "episodes = 2 there, 3 now"),
        (["--seed-block", "2"], "--seed-block 1"),
        # a run of the default ("auto": the kernel here) resumed with the XLA fit, or a run made
        # before the default changed resumed with today's: the line says what to pass
        (["--set", "forward=folded"], "forward = 'kernel' there, 'folded' now"),
    )
    for change, named in changes:
        assert cli.train_main([*SQUARE_ARGS, *change, "--resume", str(run_dir)]) == 2
        assert named in _error_line(capsys, "train")
    assert cli.train_main([*SQUARE_ARGS, "--resume", str(tmp_path / "nothing")]) == 2
    assert "no such run folder" in _error_line(capsys, "train")
    (tmp_path / "empty").mkdir()
    assert cli.train_main([*SQUARE_ARGS, "--resume", str(tmp_path / "empty")]) == 2
    assert "no checkpoint" in _error_line(capsys, "train")


def test_internal_error_names_the_run_folder_and_the_log(monkeypatch, tmp_path, capsys):
    def broken(*args, **kwargs):
        raise RuntimeError("boom in the trainer")

    monkeypatch.setattr(cli, "run_training", broken)
    out = tmp_path / "run"
    assert cli.train_main([*SQUARE_ARGS, "--out", str(out)]) == 1
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in lines[0]
    assert "internal error: RuntimeError: boom in the trainer" in lines[0]
    assert f"traceback in {out / common.CRASH_LOG}" in lines[0] and f"run folder {out}" in lines[0]
    assert "boom in the trainer" in (out / common.CRASH_LOG).read_text()
    assert "Traceback" in (out / common.CRASH_LOG).read_text()


@pytest.mark.slow
def test_non_finite_seeds_are_named_during_the_run_and_in_the_summary(tmp_path, capsys):
    config = tmp_path / "explode.toml"
    config.write_text("[run]\nlearning_rate = 1e38\n")  # RMSprop steps overflow at once
    out = tmp_path / "run"
    argv = [*SQUARE_ARGS[2:], "--config", str(config), "--chunk", "5", "--out", str(out)]
    assert cli.train_main(argv) == 0
    err = capsys.readouterr().err
    assert "warning: seed 0 became non-finite (NaN/inf) in episode 0" in err  # mid-run
    assert "NaN/inf in" in err  # and the report at the end
    summary = json.loads((out / "summary.json").read_text())
    assert [0, 0] in summary["nonfinite_episodes"] and [1, 0] in summary["nonfinite_episodes"]
