"""Degenerate tasks through every command: one cell, more UAVs than cells, a start-only component.

A task whose only visitable cell is the start is covered at reset: done at step 0, makespan 0 =
the bound 0. Planning and flying it report exactly that; training on it is refused (one line,
exit code 2: there is nothing to learn). The fields are built here: a 1 m square (one cell at the
default drones' footprint), an 18 x 8 m strip (1x2 cells of 10 m) and a 1 m square beside a far
60 m square (6x7 cells of 20 m, the start's component the start alone). The mains run in-process.
"""

from __future__ import annotations

import contextlib
import io
import json
import math
from pathlib import Path

import jax
import numpy as np
import pytest
from flax import serialization

from jaxswarm.agents.pqn import pqn
from jaxswarm.agents.rollout import make_random_walk
from jaxswarm.analysis.metrics import gap_percent
from jaxswarm.cli import export as export_cli
from jaxswarm.cli import fly as fly_cli
from jaxswarm.cli import plan as plan_cli
from jaxswarm.cli import sweep as sweep_cli
from jaxswarm.cli import train as train_cli
from jaxswarm.env import env
from jaxswarm.evaluate.coverage import Baselines, judge
from jaxswarm.pqn_config import pqn_config_from_dict
from jaxswarm.runtime.summary import classic_comparison
from jaxswarm.runtime.tasks import FieldOptions, RunTask, field_grid
from jaxswarm.store.pqn_runs import LEARNER_KEY, PARAMS
from jaxswarm.store.runs import config_to_toml

LAT, LON = 58.84, 23.8
M_LAT = 1 / 111_320  # degrees of latitude per metre
M_LON = M_LAT / math.cos(math.radians(LAT))
PLAN_FILES = ("swarm.geojson", "uav0.plan", "uav0.geojson", "uav0.kml", "uav0.waypoints")


def _square(east_m: float, south_m: float, width_m: float, height_m: float) -> str:
    """A WKT ring (lon lat) of a ``width_m x height_m`` rectangle, its corner that far from
    (LAT, LON)."""
    x0, y0 = LON + east_m * M_LON, LAT - south_m * M_LAT
    x1, y1 = x0 + width_m * M_LON, y0 - height_m * M_LAT
    ring = [(x0, y0), (x1, y0), (x1, y1), (x0, y1), (x0, y0)]
    return "((" + ", ".join(f"{x:.8f} {y:.8f}" for x, y in ring) + "))"


@pytest.fixture(scope="module")
def fields(tmp_path_factory) -> dict[str, Path]:
    root = tmp_path_factory.mktemp("fields")
    texts = {
        "one": f"POLYGON {_square(0, 0, 1, 1)}",
        "pair": f"POLYGON {_square(0, 0, 18, 8)}",
        "island": f"MULTIPOLYGON ({_square(0, 0, 1, 1)}, {_square(60, 60, 60, 60)})",
    }
    paths = {}
    for name, text in texts.items():
        paths[name] = root / f"{name}.wkt"
        paths[name].write_text(text + "\n")
    return paths


def _run(main, argv: list[str]) -> tuple[int, str, str]:
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = main([str(a) for a in argv])
    return code, out.getvalue(), err.getvalue()


def _one_error_line(err: str, prog: str) -> str:
    lines = [line for line in err.strip().splitlines() if not line.startswith("warning: ")]
    assert "Traceback" not in err and len(lines) == 1, err
    assert lines[0].startswith(f"jaxswarm-{prog}: error: "), lines[0]
    return lines[0]


# ---------------------------------------------------------------------------------- grids ---


def test_the_fields_rasterise_as_intended(fields):
    one, _ = field_grid(FieldOptions(fields["one"]))
    assert one.shape == (1, 1) and one.num_visitable == 1 and one.start == (0, 0)
    pair, _ = field_grid(FieldOptions(fields["pair"], cell_size=10.0))
    assert pair.shape == (1, 2) and pair.num_visitable == 2
    island, _ = field_grid(FieldOptions(fields["island"], cell_size=20.0))
    assert island.shape == (6, 7) and island.num_visitable == 1 and island.dropped_cells == 16


# ------------------------------------------------------------------------------------ env ---


@pytest.mark.parametrize("num_uavs", [1, 3])
def test_a_one_cell_task_is_covered_at_reset_and_every_rollout_takes_0_steps(num_uavs):
    params = env.make_params(np.ones((1, 1), bool), (0, 0), num_uavs, max_steps=5)
    _, state = env.reset(jax.random.key(0), params)
    assert bool(env.covered(state, params)) and float(env.coverage(state, params)) == 1.0
    walk = jax.jit(make_random_walk(params, 4))(jax.random.key(1))
    assert np.asarray(walk.solved).all() and (np.asarray(walk.steps) == 0).all()
    spec = pqn.TaskSpec(rows=1, cols=1, max_uavs=num_uavs)
    frontier = pqn.frontier_episode(pqn.task_from_params(params, spec), 4)
    assert bool(frontier.finished) and int(frontier.steps) == 0
    assert np.asarray(frontier.positions).shape[1:] == (num_uavs, 2)


def test_more_uavs_than_cells_cover_in_one_step():
    params = env.make_params(np.ones((1, 2), bool), (0, 0), 3, max_steps=5)
    _, state = env.reset(jax.random.key(0), params)
    assert not bool(env.covered(state, params))
    _, state, _, done, info = env.step(None, state, np.array([1, 2, 0]), params)  # up right left
    assert bool(done) and bool(info["covered"]) and int(state.step_count) == 1


# ------------------------------------------------------------------------------ judging ---


def test_ratios_at_a_bound_of_0_are_defined():
    base = Baselines(0, 0, "sweep RLDU", 1.0, 0.0, (0.0, 0.0), 0.0)
    row = judge(np.array([0, 0]), np.array([True, True]), base)
    assert (row["greedy_median"], row["bound"], row["ratio_to_bound"]) == (0.0, 0, 1.0)
    assert gap_percent(0, 0) == 0.0 and gap_percent(None, 0) is None
    assert gap_percent(3, 0) is None and gap_percent(12, 10) == pytest.approx(20.0)


def test_the_classic_comparison_of_a_one_cell_task_is_0_without_dividing(fields):
    grid, _ = field_grid(FieldOptions(fields["one"]))
    params = env.make_params(grid.visitable, grid.start, 2, max_steps=5)
    task = RunTask(params, grid, (), "", "", {})
    row = classic_comparison(task, 2, 0)
    assert (row["classic_makespan"], row["makespan_lower_bound_tight"]) == (0, 0)
    assert row["best_gap_to_classic_percent"] == 0.0 and row["classic_gap_percent"] == 0.0


# ------------------------------------------------------------------- jaxswarm-train: refused ---

NOTHING = "nothing to cover, so nothing to train"


@pytest.mark.parametrize("learner", [[], ["--config", "pqn"]], ids=["paper", "pqn"])
def test_train_refuses_a_one_cell_field(fields, learner, tmp_path):
    code, _, err = _run(train_cli.train_main, [*learner, "--field", fields["one"], "--quiet"])
    line = _one_error_line(err, "train")
    assert code == 2
    assert line == (
        "jaxswarm-train: error: field one.wkt: the only visitable cell of its 1x1 grid of "
        f"8.64 x 15.36 m cells is the start (0, 0): {NOTHING}; use smaller cells (--cell-size) "
        "or a larger field"
    )


def test_train_refuses_a_start_only_component(fields, tmp_path):
    argv = ["--field", fields["island"], "--cell-size", "20", "--out", tmp_path / "r"]
    code, _, err = _run(train_cli.train_main, [*argv, "--quiet"])
    assert code == 2 and "16 visitable cells are not 4-connected" in err  # the rasteriser's
    line = _one_error_line(err, "train")
    assert line == (
        "jaxswarm-train: error: field island.wkt: the only visitable cell of its 6x7 grid of "
        "20.00 x 20.00 m cells is the start (0, 0), 16 cells not 4-connected to it were dropped: "
        f"{NOTHING}; join the field's parts to the start's (or use smaller cells, --cell-size)"
    )
    assert not (tmp_path / "r").exists()  # refused before the run folder


@pytest.mark.parametrize("learner", [[], ["--config", "pqn"]], ids=["paper", "pqn"])
def test_train_refuses_a_1x1_map(learner, tmp_path):
    argv = [*learner, "--map", "1x1", "--uavs", "2", "--quiet", "--out", tmp_path / "r"]
    code, _, err = _run(train_cli.train_main, argv)
    assert code == 2 and not (tmp_path / "r").exists()
    assert _one_error_line(err, "train") == (
        f"jaxswarm-train: error: --map 1x1: the only cell is the start (0, 0): {NOTHING}; give "
        "a map of at least 2 cells, e.g. --map 1x2"
    )


def test_sweep_refuses_a_1x1_map(tmp_path):
    (tmp_path / "configs").mkdir()
    (tmp_path / "configs" / "paper.toml").write_text("episodes = 2\n")
    (tmp_path / "sweeps").mkdir()
    path = tmp_path / "sweeps" / "s.toml"
    path.write_text(
        'name = "t"\nseeds = 2\npresets = ["paper"]\n[[group]]\nmap = ["2x2", "1x1"]\n'
        'num_uavs = [1]\ncontroller = ["global"]\n'
    )
    code, _, err = _run(sweep_cli.main, [path, "--dry-run"])
    line = _one_error_line(err, "sweep")
    assert code == 2 and str(path) in line
    assert line.endswith("map 1x1: the only cell is the start: nothing to cover")


# ------------------------------------------------------------------------- jaxswarm-plan ---


@pytest.mark.parametrize(
    ("name", "flags", "k", "makespan"),
    [
        ("one", [], 3, 0),
        ("island", ["--cell-size", "20"], 1, 0),
        ("pair", ["--cell-size", "10"], 3, 1),
    ],
)
def test_plan_degenerate_fields(fields, tmp_path, name, flags, k, makespan):
    argv = ["--field", fields[name], *flags, "--uavs", str(k), "--out", tmp_path]
    code, out, err = _run(plan_cli.plan_main, argv)
    assert code == 0, err
    assert f"makespan {makespan} steps, lower bound {makespan}, gap 0.0%" in out
    record = json.loads((tmp_path / "paths.json").read_text())
    assert (record["makespan"], record["lower_bound"], record["gap_percent"]) == (
        makespan,
        makespan,
        0.0,
    )
    assert len(record["paths"]) == k and record["paths"][0][0] == [0, 0]
    assert max(len(p) - 1 for p in record["paths"]) == makespan
    for file in (*PLAN_FILES, f"uav{k - 1}.plan"):
        assert (tmp_path / "plans" / file).is_file(), file
    assert "swarm: coverage 100.0%" in out


def test_plan_square_map_1x1_is_covered_at_0_steps(tmp_path):
    code, out, _ = _run(plan_cli.plan_main, ["--map", "1x1", "--uavs", "2", "--out", tmp_path])
    assert code == 0 and "makespan 0 steps, lower bound 0, gap 0.0%" in out
    assert json.loads((tmp_path / "paths.json").read_text())["paths"] == [[[0, 0]], [[0, 0]]]


# ------------------------------------------------------- jaxswarm-train, -export: k > cells ---


@pytest.mark.slow
def test_train_and_export_more_uavs_than_cells(fields, tmp_path):
    argv = ["--field", fields["pair"], "--cell-size", "10", "--uavs", "3", "--seeds", "1"]
    argv += ["--episodes", "1", "--max-steps", "5", "--quiet", "--out", tmp_path / "run"]
    code, out, err = _run(train_cli.train_main, argv)
    assert code == 0, err
    summary = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert (summary["makespan_lower_bound"], summary["classic_makespan"]) == (1, 1)
    assert summary["greedy"]["makespan"][0] >= 1  # a step is needed: the second cell is not a start
    assert [u["uav"] for u in summary["flight_plans"]["uavs"]] == [0, 1, 2]
    code, out, err = _run(export_cli.export_main, [tmp_path / "run", "--out", tmp_path / "x"])
    assert code == 0, err
    for uav in range(3):
        exported = (tmp_path / "x" / "plans" / f"uav{uav}.waypoints").read_text()
        assert exported == (tmp_path / "run" / "plans" / f"uav{uav}.waypoints").read_text()


# -------------------------------------------------------------------------- jaxswarm-fly ---


@pytest.fixture(scope="module")
def pqn_run(tmp_path_factory) -> Path:
    """A pqn run folder with untrained networks (2 seeds, up to 3 UAVs): what jaxswarm-fly reads.
    Untrained is enough: on a task covered at reset no network ever acts."""
    out = tmp_path_factory.mktemp("pqn")
    cfg = pqn_config_from_dict(
        {"rows": 3, "cols": 3, "task": "fixed", "seeds": 2, "width": 16, "view": "crop+pooled"}
    )
    init = jax.vmap(pqn.make_stages(cfg)[0])
    networks = init(jax.random.split(jax.random.key(0), cfg.seeds)).train.params
    (out / "config.toml").write_text(config_to_toml(cfg, {LEARNER_KEY: "pqn"}))
    (out / PARAMS).write_bytes(serialization.to_bytes(networks))
    return out


@pytest.mark.slow
@pytest.mark.parametrize(
    ("name", "flags", "k"), [("one", [], 2), ("island", ["--cell-size", "20"], 1)]
)
def test_fly_a_task_covered_at_reset_reports_0_steps_against_the_bound_0(
    fields, pqn_run, tmp_path, name, flags, k
):
    argv = [pqn_run, "--field", fields[name], *flags, "--uavs", str(k), "--out", tmp_path]
    code, out, err = _run(fly_cli.fly_main, argv)
    assert code == 0, err
    record = json.loads((tmp_path / "fly.json").read_text())
    assert (record["greedy_median"], record["greedy_best"], record["bound"]) == (0.0, 0.0, 0)
    assert (record["ratio_to_bound"], record["finished_share"], record["coverage_mean"]) == (
        1.0,
        1.0,
        1.0,
    )
    assert (record["classic"], record["frontier"], record["walk_median"]) == (0, 0.0, 0.0)
    assert "best flight: seed 0, 0 steps, coverage 100.0%" in out
    for file in (*PLAN_FILES, f"uav{k - 1}.plan"):
        assert (tmp_path / "plans" / file).is_file(), file
    assert [u["cells_photographed"] for u in record["flight_plans"]["uavs"]] == [1] + [0] * (k - 1)


@pytest.mark.slow
def test_fly_more_uavs_than_cells(fields, pqn_run, tmp_path):
    argv = [pqn_run, "--field", fields["pair"], "--cell-size", "10", "--uavs", "3"]
    code, _, err = _run(fly_cli.fly_main, [*argv, "--out", tmp_path])
    assert code == 0, err
    record = json.loads((tmp_path / "fly.json").read_text())
    assert (record["bound"], record["classic"], record["frontier"]) == (1, 1, 1.0)
    assert len(record["flight_plans"]["uavs"]) == 3 and (tmp_path / "plans" / "uav2.plan").is_file()
