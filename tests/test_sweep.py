"""jaxswarm-sweep: sweep files, resume after SIGKILL, hash conflicts, statistics, Table 3."""

from __future__ import annotations

import csv
import dataclasses
import itertools
import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
from scipy import stats

from jaxswarm.analysis import stats as sweep_stats
from jaxswarm.analysis import table3
from jaxswarm.classic.bounds import makespan_lower_bound
from jaxswarm.cli import plot as plot_cli
from jaxswarm.cli import sweep as sweep_cli
from jaxswarm.config import TrainConfig, preset_path
from jaxswarm.evaluate.walk import random_walk
from jaxswarm.runtime import sweep as sw
from jaxswarm.runtime.devices import cpu_cores, cpu_model, vector_isa
from jaxswarm.runtime.tasks import square_task
from jaxswarm.store import checkpoint as ckpt
from jaxswarm.store import runs
from jaxswarm.store.runs import write_run
from tests.conftest import REPO as ROOT
from tests.conftest import subprocess_env
from tests.reference_env import RefEnv

TINY = (
    "hidden = 8\nmemory_size = 8\nbatch_size = 8\nepochs = 1\n"
    "epsilon_start = 1.0\nepsilon_decay = 1.0\nepsilon_min = 1.0\n"
)


def write(path: Path, text: str) -> Path:
    path.write_text(text)
    return path


@pytest.fixture
def presets(tmp_path: Path) -> Path:
    """configs/{paper,original-code,improved}.toml in tmp_path (tiny networks)."""
    configs = tmp_path / "configs"
    configs.mkdir()
    write(configs / "paper.toml", TINY)
    write(configs / "original-code.toml", TINY + 'target = "argmax"\n')
    write(configs / "improved.toml", TINY + "mask_invalid = true\n")
    return configs


def sweep_file(tmp_path: Path, body: str) -> Path:
    """``sweeps/s.toml`` beside the ``configs/`` of the ``presets`` fixture."""
    (tmp_path / "sweeps").mkdir(exist_ok=True)
    return write(tmp_path / "sweeps" / "s.toml", body)


GOOD = """
name = "t"
seeds = 2
presets = ["paper", "improved"]
[[group]]
label = "baseline"
map = ["2x2", "2x3"]
num_uavs = [1]
controller = ["global"]
[[group]]
map = ["3x3"]
num_uavs = [2]
controller = ["per-uav", "global"]
[overrides]
episodes = 2
max_steps = 12
"""


def test_sweep_file_expands_groups_times_presets(tmp_path, presets):
    s = sw.load_sweep(sweep_file(tmp_path, GOOD))
    assert s.presets == ("paper", "improved")
    assert len(s.experiments) == (2 + 2) * 2
    ids = [e.id for e in s.experiments]
    assert ids[:2] == ["paper-2x2-1uav-global", "improved-2x2-1uav-global"]
    assert "improved-3x3-2uav-per-uav" in ids
    e = s.experiments[2]
    assert (e.cfg.rows, e.cfg.cols, e.cfg.seeds, e.cfg.episodes) == (2, 3, 2, 2)
    assert e.label == "baseline" and s.experiments[-1].label == "global"
    assert s.experiments[1].cfg.mask_invalid and not s.experiments[0].cfg.mask_invalid
    again = sw.load_sweep(sweep_file(tmp_path, GOOD), seeds=5, episodes=3)
    assert {(e.cfg.seeds, e.cfg.episodes) for e in again.experiments} == {(5, 3)}
    assert again.experiments[0].hash != s.experiments[0].hash
    assert len({e.hash for e in s.experiments}) == len(s.experiments)


def test_only_selects_by_substring_and_glob(tmp_path, presets):
    s = sw.load_sweep(sweep_file(tmp_path, GOOD))
    assert [e.id for e in sw.select(s.experiments, "2x3")] == [
        "paper-2x3-1uav-global",
        "improved-2x3-1uav-global",
    ]
    assert len(sw.select(s.experiments, "*-per-uav,paper-2x2*")) == 3
    with pytest.raises(sw.SweepError, match="matches no experiment"):
        sw.select(s.experiments, "9x9")


@pytest.mark.parametrize(
    ("change", "message"),
    [
        (("seeds = 2", "seeds = 2\ncolour = 1"), r"s\.toml: unknown key\(s\) colour"),
        (('map = ["3x3"]', "map = []"), r"group 2: axis 'map' is empty"),
        (("num_uavs = [2]", "num_uavs = [2]\nbogus = [1]"), r"group 2: unknown key\(s\) bogus"),
        (('map = ["3x3"]', 'map = ["3x3", "3x3"]'), "duplicate experiment paper-3x3-2uav"),
        (('"improved"]', '"nope"]'), "unknown preset 'nope'"),
        (('map = ["3x3"]', 'map = ["3by3"]'), "group 2: map: bad map '3by3'"),
        (("num_uavs = [2]", "num_uavs = [0]"), "group 2: num_uavs must be at least 1"),
        (('controller = ["per-uav", "global"]', 'controller = ["local"]'), "controller must be"),
        (("episodes = 2", "episode = 2"), r"overrides: unknown config key\(s\) episode"),
        (("num_uavs = [2]", "num_uavs = [2]\nrows = [3]"), "rows cannot be an axis"),
        (("seeds = 2", "seeds = 0"), "seeds must be a whole number"),
    ],
)
def test_bad_sweep_files_name_the_file_and_key(tmp_path, presets, change, message):
    old, new = change
    assert old in GOOD
    path = sweep_file(tmp_path, GOOD.replace(old, new, 1))
    with pytest.raises(sw.SweepError, match=message) as error:
        sw.load_sweep(path)
    assert "\n" not in str(error.value)
    assert str(path) in str(error.value) or "preset" in str(error.value)


def test_duplicate_across_groups_and_cli_exit_code(tmp_path, presets, capsys):
    body = GOOD + '[[group]]\nmap = ["2x2"]\nnum_uavs = [1]\ncontroller = ["global"]\n'
    path = sweep_file(tmp_path, body)
    with pytest.raises(sw.SweepError, match="duplicate experiment paper-2x2-1uav-global"):
        sw.load_sweep(path)
    assert sweep_cli.main([str(path), "--dry-run"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("jaxswarm-sweep: error:") and "duplicate" in err
    assert len(err.strip().splitlines()) == 1


def test_dry_run_lists_status_without_running(tmp_path, presets, capsys):
    path = sweep_file(tmp_path, GOOD)
    assert sweep_cli.main([str(path), "--dry-run", "--out", str(tmp_path / "out")]) == 0
    out = capsys.readouterr().out
    assert "todo  paper-2x2-1uav-global" in out and "8 experiment(s), 8 to run" in out
    assert not (tmp_path / "out").exists()


def test_paper_table2_sweep_file_has_75_experiments():
    s = sw.load_sweep(ROOT / "sweeps" / "paper_table2.toml")
    assert len(s.experiments) == 75
    assert {e.cfg.seeds for e in s.experiments} == {64}
    assert {e.cfg.episodes for e in s.experiments} == {30}
    rows = {(e.map, e.cfg.controller, e.cfg.num_uavs) for e in s.experiments}
    paper = {(p.map, p.our_controller, p.uavs) for p in table3.paper_table3()}
    assert rows == paper and len(paper) == 25


# --------------------------------------------------------------------- resume (subprocess) ---

RESUME = """
name = "resume"
seeds = 2
presets = ["paper"]
[[group]]
map = ["4x4"]
num_uavs = [1]
controller = ["global"]
seed = [0, 1, 2]
[overrides]
episodes = 300
max_steps = 20
"""


def _sweep_cmd(path: Path, out: Path) -> list[str]:
    code = "import sys; from jaxswarm.cli.sweep import main; sys.exit(main(sys.argv[1:]))"
    return [sys.executable, "-c", code, str(path), "--out", str(out), "--quiet"]


def _env(tmp_path: Path) -> dict[str, str]:
    # the rerun loads the compiled program instead of compiling it again (test speed)
    return subprocess_env(
        cache=tmp_path / "jaxcache", JAX_PERSISTENT_CACHE_MIN_ENTRY_SIZE_BYTES="-1"
    )


@pytest.mark.slow
def test_resume_after_sigkill_skips_finished_and_loses_none(tmp_path, presets, monkeypatch):
    path = sweep_file(tmp_path, RESUME)
    out = tmp_path / "out"
    env = _env(tmp_path)
    first = out / "paper-4x4-1uav-global-seed0"
    proc = subprocess.Popen(
        _sweep_cmd(path, out), cwd=tmp_path, env=env, stdout=subprocess.PIPE, text=True
    )
    deadline = time.monotonic() + 120
    while not first.exists() and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.01)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    assert first.is_dir(), "the first experiment never finished"
    done = sorted(p.name for p in out.iterdir() if p.is_dir() and not p.name.startswith("."))
    assert len(done) < 3, "the sweep finished before it was killed: nothing to resume"
    marker = first / "marker"
    marker.write_text("kept")
    inode, meta = first.stat().st_ino, (first / "experiment.json").read_text()

    rerun = subprocess.run(
        _sweep_cmd(path, out), cwd=tmp_path, env=env, capture_output=True, text=True, timeout=180
    )
    assert rerun.returncode == 0, rerun.stderr
    assert f"{len(done)} already done, {3 - len(done)} to run" in rerun.stdout
    assert "(1 compilation(s))" in rerun.stdout  # the seed axis shares one compiled program
    names = sorted(p.name for p in out.iterdir() if p.is_dir())
    assert names == [f"paper-4x4-1uav-global-seed{s}" for s in range(3)]  # no temp dir left
    assert first.stat().st_ino == inode and marker.read_text() == "kept"
    assert (first / "experiment.json").read_text() == meta  # not recomputed
    for name in names:
        folder = out / name
        assert {"config.toml", "metrics.csv", "summary.json", "paths.npz"} <= {
            p.name for p in folder.iterdir()
        }
        assert not (folder / "params.msgpack").exists()
        assert json.loads((folder / "experiment.json").read_text())["hash"]
    rows = json.loads((out / "sweep.json").read_text())["rows"]
    assert [r["status"] for r in rows] == ["done"] * 3
    assert (out / "sweep.csv").read_text().count("\n") == 4
    seeds = [json.loads((out / n / "experiment.json").read_text()) for n in names]
    assert len({m["hash"] for m in seeds}) == 3
    # different seeds give different results
    metrics = [(out / n / "metrics.csv").read_text() for n in names]
    assert len(set(metrics)) == 3

    # a changed config is never mixed into the old folder
    changed = sweep_file(tmp_path, RESUME.replace("max_steps = 20", "max_steps = 21"))
    with pytest.raises(sw.SweepError, match="holds results of a different config"):
        sw.run_sweep(sw.load_sweep(changed), out, progress=False, log=lambda _: None)
    assert sorted(p.name for p in out.iterdir() if p.is_dir()) == names
    assert (first / "experiment.json").read_text() == meta

    # a run made before a config key existed (its config.toml lacks it, its hash differs) is
    # still this config's run when the new key is at its default; not when the key differs
    experiment = sw.load_sweep(sweep_file(tmp_path, RESUME)).experiments[0]  # the file again
    folder = out / experiment.id
    toml = (folder / "config.toml").read_text()
    # config.toml says what ran, experiment.json what the (hashed) config asked for
    assert experiment.cfg.forward == "auto" and 'forward = "kernel"' in toml
    recorded = json.loads((folder / "experiment.json").read_text())
    assert recorded["requested"] == {"forward": "auto"}
    assert recorded["machine"].startswith(f"{cpu_model()} | {vector_isa()} | flags ")
    older = [line for line in toml.splitlines() if not line.startswith("holes_as_visited")]
    (folder / "config.toml").write_text("\n".join(older) + "\n")
    stored = json.loads((folder / "experiment.json").read_text())
    (folder / "experiment.json").write_text(json.dumps({**stored, "hash": "0" * 64}))
    assert sw.experiment_status(out, experiment) == "done"
    moved = experiment.cfg.replace(holes_as_visited=True)
    with pytest.raises(sw.SweepError, match="holds results of a different config"):
        sw.experiment_status(out, dataclasses.replace(experiment, cfg=moved))
    other = dataclasses.replace(experiment, cfg=experiment.cfg.replace(gamma=0.5))
    with pytest.raises(sw.SweepError, match="holds results of a different config"):
        sw.experiment_status(out, other)
    # what decides is the key's old behaviour, not today's default: were the default of
    # holes_as_visited to become True, the old run would be refused, and a lacking key that was
    # never registered is refused too
    monkeypatch.setitem(sw.ADDED_KEYS, "holes_as_visited", True)
    with pytest.raises(sw.SweepError, match="holds results of a different config"):
        sw.experiment_status(out, experiment)
    monkeypatch.delitem(sw.ADDED_KEYS, "holes_as_visited")
    with pytest.raises(sw.SweepError, match="holds results of a different config"):
        sw.experiment_status(out, experiment)


LONG = (  # one experiment of 1000 episodes: long enough to be killed in flight
    RESUME.replace('"resume"', '"long"')
    .replace("seed = [0, 1, 2]\n", "")
    .replace("episodes = 300", "episodes = 1000")
)


@pytest.mark.slow
def test_sigkill_inside_an_experiment_resumes_it_from_its_checkpoint(tmp_path, presets):
    """``--checkpoint-s 0`` checkpoints the running experiment after every chunk; killed at a
    random early checkpoint, the rerun resumes it and ends with the uninterrupted results."""
    path, env = sweep_file(tmp_path, LONG), _env(tmp_path)
    name = "paper-4x4-1uav-global"
    straight = tmp_path / "straight"
    run = subprocess.run(
        _sweep_cmd(path, straight), cwd=tmp_path, env=env, capture_output=True, text=True
    )
    assert run.returncode == 0, run.stderr
    out = tmp_path / "killed"
    cmd = [*_sweep_cmd(path, out), "--checkpoint-s", "0"]
    proc = subprocess.Popen(cmd, cwd=tmp_path, env=env, stdout=subprocess.PIPE, text=True)
    partial, target = out / f"{sw.PARTIAL_PREFIX}{name}", np.random.default_rng().integers(1, 4)
    deadline = time.monotonic() + 180
    while proc.poll() is None:
        found = ckpt.list_checkpoints(partial)
        if found and int(found[-1].name[5:13]) >= target:
            break
        assert time.monotonic() < deadline, "no checkpoint appeared"
        time.sleep(0.002)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    assert proc.returncode == -signal.SIGKILL, "the experiment ended before the kill"
    assert not (out / name).exists() and ckpt.latest_checkpoint(partial) is not None
    rerun = subprocess.run(cmd, cwd=tmp_path, env=env, capture_output=True, text=True)
    assert rerun.returncode == 0, rerun.stderr
    assert f"resuming {name} from chunk" in rerun.stdout
    assert not partial.exists()  # removed once the result is in place
    for file in ("metrics.csv", "paths.npz"):
        assert (out / name / file).read_bytes() == (straight / name / file).read_bytes(), file
    meta = json.loads((out / name / "experiment.json").read_text())
    assert meta["resumed_from_chunk"] >= 1
    summary = json.loads((out / name / "summary.json").read_text())
    assert summary["devices"] == min(cpu_cores(), 2)  # one CPU device per core, for 2 seeds
    assert (
        json.loads((straight / name / "experiment.json").read_text())["resumed_from_chunk"] is None
    )


def test_foreign_folder_and_stale_temp(tmp_path, presets):
    s = sw.load_sweep(sweep_file(tmp_path, GOOD))
    out = tmp_path / "out"
    (out / s.experiments[0].id).mkdir(parents=True)
    with pytest.raises(sw.SweepError, match="not a finished sweep experiment"):
        sw.experiment_status(out, s.experiments[0])
    stale = out / ".tmp-x.999999999"
    stale.mkdir()
    sw._remove_stale_temps(out)
    assert not stale.exists()


# ---------------------------------------------------------------------------- statistics ---


def test_mann_whitney_matches_scipy_on_a_hand_example():
    a = np.array([3, 5, 8, 9, 12])
    b = np.array([1, 2, 4, 6])
    r = sweep_stats.mann_whitney(a, b)
    # U_a counts pairs with a > b: 3>1,2; 5>1,2,4; 8>all 4; 9>all; 12>all -> 2+3+4+4+4 = 17
    assert r.u == 17.0
    ref = stats.mannwhitneyu(a, b, alternative="two-sided")
    assert r.p == pytest.approx(ref.pvalue)
    assert r.effect == pytest.approx(17 / 20)
    # an unsolved seed (inf) ranks last, like any value above every other
    inf = sweep_stats.mann_whitney([1, 2, np.inf], [3, 4, 5])
    ref = stats.mannwhitneyu([1, 2, 100], [3, 4, 5], alternative="two-sided")
    assert inf.u == ref.statistic and inf.p == pytest.approx(ref.pvalue)
    same = sweep_stats.mann_whitney([2, 2, 2], [2, 2])
    assert same.p == 1.0 and same.effect == 0.5
    assert math.isnan(sweep_stats.mann_whitney([], [1.0]).p)


def test_holm_adjustment():
    assert sweep_stats.holm([0.01, 0.04, 0.03, math.nan]) == pytest.approx(
        [0.03, 0.06, 0.06, math.nan], nan_ok=True
    )


def test_bootstrap_slope_recovers_the_exponent_of_exact_power_law_data():
    cells = np.array([25, 36, 49, 64, 81])
    per_seed = [[np.full(3, 2.0 * c**1.7) for _ in range(8)] for c in cells]
    slope, low, high = sweep_stats.bootstrap_slope(cells, per_seed, n_boot=100)
    assert slope == pytest.approx(1.7) and low == pytest.approx(1.7)
    assert high == pytest.approx(1.7)
    assert sweep_stats.loglog_slope(cells, 5 * cells) == pytest.approx(1.0)
    # noisy data: the CI brackets the point estimate; one solved map is not enough for a fit
    rng = np.random.default_rng(1)
    noisy = [[c**1.5 * rng.lognormal(0, 0.3, 4) for _ in range(16)] for c in cells]
    slope, low, high = sweep_stats.bootstrap_slope(cells, noisy, n_boot=200)
    assert low < slope < high and 1.0 < slope < 2.0
    empty = [[np.zeros(0)] * 4 for _ in cells[1:]]
    assert math.isnan(sweep_stats.bootstrap_slope(cells, [per_seed[0], *empty])[0])


def test_spearman_exact_counts_every_pairing():
    # a perfect order of n maps has an exact two-sided p of 2 / n!, never the t-approximation's 0
    assert sweep_stats.spearman_exact([25, 36, 49, 64], [1.0, 2.0, 3.0, 9.0]) == pytest.approx(
        (1.0, 1 / 12)
    )
    assert sweep_stats.spearman_exact([25, 36, 49, 64, 81], [5, 4, 3, 2, 1]) == pytest.approx(
        (-1.0, 1 / 60)
    )
    # a partial order, against brute force over all 120 pairings
    x, y = np.arange(5.0), np.array([2.0, 1.0, 4.0, 3.0, 5.0])
    rho = stats.spearmanr(x, y).statistic
    hits = [
        abs(stats.spearmanr(x, np.array(p)).statistic) >= abs(rho) - 1e-12
        for p in itertools.permutations(y)
    ]
    assert sweep_stats.spearman_exact(x, y) == pytest.approx((0.8, np.mean(hits)))
    assert all(math.isnan(v) for v in sweep_stats.spearman_exact([25, 36], [1, 2]))


# ------------------------------------------------------------------- fake run folders ---


def fake_state(cfg: TrainConfig, rng: np.random.Generator, solve: float):
    """A host-side stand-in for a finished vmapped ``TrainState`` (write_run reads only these)."""
    s, e, k, t = cfg.seeds, cfg.episodes, cfg.num_uavs, cfg.step_budget
    n = cfg.rows * cfg.cols
    bound = makespan_lower_bound(n, k)
    solved = rng.random((s, e)) < solve
    steps = np.where(solved, rng.integers(bound, max(bound + 1, t), (s, e)), t).astype(np.int32)
    visited = np.where(solved, n, rng.integers(1, n, (s, e))).astype(np.int32)
    curve = np.zeros((s, e, t), np.int32)
    for i in range(s):
        for j in range(e):
            grow = np.linspace(1, visited[i, j], steps[i, j]).round().astype(np.int32)
            curve[i, j, : steps[i, j]] = grow
    ta = np.repeat(steps[..., None], k, axis=-1).astype(np.int32)
    va = np.zeros((s, e, k), np.int32)
    for u in range(k):
        va[..., u] = (visited - 1) // k + ((visited - 1) % k > u)
    score = np.where(solved, 1_000_000 - steps, visited)
    best_episode = score.argmax(axis=1).astype(np.int32)
    moves = np.array([[0, -1], [-1, 0], [0, 1], [1, 0]])
    walk = moves[rng.integers(0, 4, (s, t, k))]
    path = np.concatenate([np.zeros((s, 1, k, 2), np.int64), walk], axis=1).cumsum(axis=1)
    path = np.clip(path, 0, [cfg.rows - 1, cfg.cols - 1]).astype(np.int32)
    metrics = SimpleNamespace(
        solved=solved,
        steps=steps,
        visited=visited,
        valid_actions=va,
        total_actions=ta,
        revisits=np.zeros((s, e, k), np.int32),
        reward=rng.normal(size=(s, e, k)).astype(np.float32),
        epsilon=np.full((s, e), 0.5, np.float32),
        loss=np.ones((s, e), np.float32),
        nonfinite=np.zeros((s, e), bool),
        curve=curve,
    )
    return SimpleNamespace(
        metrics=metrics,
        best_path=path,
        best_episode=best_episode,
        best_score=score.max(axis=1).astype(np.int32),
        net={},
    )


def fake_run(
    folder: Path, cfg: TrainConfig, seed: int = 0, solve: float = 0.6, greedy=None
) -> Path:
    """Write a run folder with ``cli.write_run`` from fake arrays (no training); ``greedy``:
    the summary's greedy outcomes (``runtime.training.greedy_outcomes``), if any."""
    from jaxswarm.analysis.metrics import summarise

    rng = np.random.default_rng(seed)
    task = square_task(cfg)
    state = fake_state(cfg, rng, solve)
    m = dict(vars(state.metrics))
    summary = summarise(m, num_cells=cfg.rows * cfg.cols, num_uavs=cfg.num_uavs)
    if greedy is not None:
        summary["greedy"] = greedy
    write_run(folder, cfg, task, state, summary)
    return folder


def fake_experiment(out: Path, preset: str, cfg: TrainConfig, seed: int = 0, **kw) -> Path:
    e = sw.Experiment(
        f"{preset}-{cfg.rows}x{cfg.cols}-{cfg.num_uavs}uav-{cfg.controller}",
        preset,
        f"jaxswarm/presets/{preset}.toml",
        cfg.controller,
        0,
        cfg,
    )
    folder = fake_run(out / e.id, cfg, seed, **kw)
    (folder / runs.EXPERIMENT_FILE).write_text(json.dumps(e.meta()))
    return folder


def test_read_back_run_folder(tmp_path):
    cfg = TrainConfig(rows=3, cols=4, num_uavs=2, seeds=3, episodes=4, max_steps=15)
    run = runs.load_run(fake_run(tmp_path / "run", cfg))
    assert run.metrics["solved"].shape == (3, 4)
    assert run.metrics["va_uav"].shape == (3, 4, 2)
    np.testing.assert_array_equal(run.metrics["va_uav"].sum(-1), run.metrics["va"])
    assert run.paths["best_path"].shape == (3, 16, 2, 2)
    assert (run.cfg.rows, run.cfg.cols, run.cfg.max_steps) == (3, 4, 15)
    found = run.metrics["solved"].sum(axis=1)
    np.testing.assert_array_equal(run.found, found)
    with pytest.raises(runs.RunFolderError, match="not a run folder"):
        runs.load_run(tmp_path)


@pytest.mark.slow
def test_table3_with_partial_results(tmp_path):
    out = tmp_path / "sweep"
    base = TrainConfig(seeds=6, episodes=30, max_steps=200)
    for i, (rows, k, ctrl) in enumerate(
        [(5, 1, "global"), (5, 2, "global"), (5, 2, "per-uav"), (6, 1, "global"), (7, 1, "global")]
    ):
        cfg = base.replace(rows=rows, cols=rows, num_uavs=k, controller=ctrl)
        greedy = None
        if (rows, k) == (5, 2):  # 6 seeds flown greedily: 2 finish; global: lockstep
            greedy = {
                "finished": [True, False, True, False, False, False],
                "makespan": [30, 540, 20, 540, 540, 540],
                "coverage": [1.0, 0.5, 1.0, 0.4, 0.6, 0.7],
                "lockstep": ctrl == "global",
                "untrained": False,
            }
        solve = 0.9 if ctrl == "global" else 0.2
        fake_experiment(out, "paper", cfg, seed=i, solve=solve, greedy=greedy)
    fake_experiment(out, "improved", base.replace(rows=5, cols=5, num_uavs=1), seed=9)
    md_path, csv_path = table3.write_table3(out, walk=random_walk)
    md = md_path.read_text()
    # the greedy column: finished/seeds, median coverage, median makespan (unfinished: longest)
    assert "| 2/6, 65%, not finished (L) |" in md and "| 2/6, 65%, not finished |" in md
    assert "(L): one global network and no own-position channel" in md
    assert md.count("| not recorded |") == 4  # the runs without greedy outcomes
    import csv as csv_module

    rows = list(csv_module.DictReader(csv_path.open()))
    assert len(rows) == 2 * 25  # every paper row for each preset found
    assert [r["preset"] for r in rows[:1]] + [rows[25]["preset"]] == ["paper", "improved"]
    done = [r for r in rows if r["status"] == "done"]
    assert len(done) == 6 and sum(r["status"] == "not run" for r in rows) == 44
    first = runs.load_run(out / "paper-5x5-1uav-global")
    key = ("paper", "5x5", "baseline")
    row = next(r for r in rows if (r["preset"], r["map"], r["controller"]) == key)
    assert float(row["solutions_mean"]) == pytest.approx(first.found.mean())
    share = np.mean(first.found >= 28)
    assert float(row["share_seeds_ge_paper"]) == pytest.approx(share)
    solved = np.concatenate(first.solved_makespans)
    assert float(row["best_makespan"]) == solved.min()
    per_step, _ = table3.seconds_per_step()
    assert float(row["best_flight_s"]) == pytest.approx(solved.min() * per_step)
    assert row["lower_bound"] == "24" and row["paper_min_time"] == "00:00:40"
    want = ("paper", "5x5", "global", "2")
    pair = next(r for r in rows if (r["preset"], r["map"], r["controller"], r["uavs"]) == want)
    assert pair["greedy_finished"] == "2"
    assert float(pair["greedy_coverage_median"]) == pytest.approx(0.65)
    # the random-walk baseline of the same map, budget, seeds and episodes, and the test against it
    # checked against a walk on the NumPy reference environment (tests/reference_env.py): the
    # row's 6 seeds x 30 episodes must agree with its solve rate within 5 standard errors
    solve = reference_walk_solve_rate(5, 5, 1, 200, episodes=2000)
    walk_mean = float(row["walk_solutions_mean"])
    assert abs(walk_mean - 30 * solve) <= 5 * np.sqrt(30 * solve * (1 - solve) / 6) + 1e-9
    assert float(row["walk_solutions_ci_low"]) <= walk_mean <= float(row["walk_solutions_ci_high"])
    assert 0.0 < float(row["vs_walk_p"]) <= float(row["vs_walk_p_holm"]) <= 1.0
    assert "random walk" in md and "Against the random walk (Holm, 5%)" in md
    assert "not run" in md and "Mann-Whitney" in md and "bootstrap" in md
    assert "| paper | 5x5 | 2 |" in md  # the one global/per-uav pair that exists is tested
    tests = list(csv_module.DictReader((out / "table3_tests.csv").open()))
    pair = next(t for t in tests if t.get("map") == "5x5" and t["preset"] == "paper")
    g, u = (
        runs.load_run(out / "paper-5x5-2uav-global"),
        runs.load_run(out / "paper-5x5-2uav-per-uav"),
    )
    ref = stats.mannwhitneyu(g.found, u.found, alternative="two-sided")
    assert float(pair["solutions_p"]) == pytest.approx(ref.pvalue)
    growth = next(t for t in tests if t.get("line") == "baseline 1 UAV(s)")
    assert int(growth["maps"]) == 3 and growth["slope"] != ""
    # the best-per-seed slope fits the median over seeds of each seed's best makespan
    folders = [f"paper-{m}-1uav-global" for m in ("5x5", "6x6", "7x7")]
    best = [
        np.median([s.min() for s in runs.load_run(out / f).solved_makespans if s.size])
        for f in folders
    ]
    expected = sweep_stats.loglog_slope(np.array([25, 36, 49]), np.array(best))
    assert float(growth["best_slope"]) == pytest.approx(expected)
    assert float(growth["best_slope_low"]) <= expected <= float(growth["best_slope_high"])
    # an empty folder still gives a table, saying so
    (tmp_path / "empty").mkdir()
    assert (
        "No finished experiments"
        in table3.write_table3(tmp_path / "empty", walk=random_walk)[0].read_text()
    )
    assert sweep_cli.main(["--table", str(tmp_path / "missing")]) == 2
    # --table-out writes the same three files elsewhere, leaving the sweep folder as it was
    dest = tmp_path / "published"
    assert sweep_cli.main(["--table", str(out), "--table-out", str(dest)]) == 0
    for name in ("table3.md", "table3.csv", "table3_tests.csv"):
        assert (dest / name).read_text() == (out / name).read_text()
    assert sweep_cli.main(["--table-out", str(dest), "sweeps/paper_table2.toml"]) == 2


def test_defect_ablation_switches_exactly_one_defect_of_the_as_coded_preset():
    """sweeps/defect_ablation.toml: each experiment is the paper preset with one difference
    taken from jaxswarm/presets/original-code.toml (one switch, or the six constants together), and
    together they cover every difference but ``holes_as_visited`` (no effect on square maps)."""
    from jaxswarm.config import load_config
    from jaxswarm.env import env as env_module

    rewards = {
        "new_cell_reward": env_module.NEW_CELL_REWARD,
        "revisit_reward": env_module.REVISIT_REWARD,
        "invalid_reward": env_module.INVALID_REWARD,
    }

    def value(cfg, name):  # a reward left unset is the task's: the published code's constant
        got = getattr(cfg, name)
        return rewards[name] if got is None and name in rewards else got

    constants = {"gamma", "epsilon_start", "epsilon_decay", *rewards}
    s = sw.load_sweep(ROOT / "sweeps" / "defect_ablation.toml")
    paper, coded = (
        load_config(preset_path("paper")),
        load_config(preset_path("original-code")),
    )
    switched = []
    for e in s.experiments:
        base = paper.replace(
            rows=e.cfg.rows, cols=e.cfg.cols, num_uavs=e.cfg.num_uavs, seeds=e.cfg.seeds
        )
        base = base.replace(controller=e.cfg.controller, episodes=e.cfg.episodes)
        assert e.cfg.forward == "folded"  # the file pins the XLA fit of its committed rows
        base = base.replace(forward=e.cfg.forward)
        diff = [f for f in vars(base) if value(base, f) != value(e.cfg, f)]
        assert len(diff) == 1 or set(diff) == constants, (e.id, diff)
        for name in diff:
            assert value(e.cfg, name) == value(coded, name) != value(paper, name), name
        switched += diff
    differences = {f for f in vars(paper) if value(paper, f) != value(coded, f)}
    assert set(switched) == differences - {"holes_as_visited"}  # one also with a global net


PQN_SWEEP = """
name = "tiny_pqn"
seeds = 2
presets = ["pqn"]
[[group]]
map = ["3x3"]
num_uavs = [1, 2]
[overrides]
total_agent_steps = 4096
num_envs = 16
rollout_length = 8
width = 16
minibatches = 4
eval_every = 16
"""


def test_pqn_sweep_file_resolves_fixed_maps(tmp_path, capsys):
    path = tmp_path / "pqn.toml"
    path.write_text(PQN_SWEEP)
    s = sw.load_sweep(path)
    assert [e.id for e in s.experiments] == ["pqn-3x3-1uav-shared", "pqn-3x3-2uav-shared"]
    cfg = s.experiments[1].cfg
    assert (cfg.task, cfg.rows, cfg.cols, cfg.num_uavs, cfg.seeds) == ("fixed", 3, 3, 2, 2)
    assert s.experiments[0].meta()["controller"] == "shared"
    # --dry-run lists a pqn experiment by its agent-steps (it has no episodes)
    assert sweep_cli.main([str(path), "--dry-run", "--out", str(tmp_path / "out")]) == 0
    assert "todo  pqn-3x3-2uav-shared  (2 seeds x 4,096 agent-steps)" in capsys.readouterr().out
    path.write_text(PQN_SWEEP.replace("num_uavs = [1, 2]", "num_uavs = [1]\nepisodes = [3]"))
    with pytest.raises(sw.SweepError, match="episodes: the pqn learner counts"):
        sw.load_sweep(path)


@pytest.mark.slow
def test_pqn_sweep_runs_resumes_and_writes_the_coverage_table(tmp_path):
    path = tmp_path / "pqn.toml"
    path.write_text(PQN_SWEEP)
    out = tmp_path / "out"
    assert sweep_cli.main([str(path), "--out", str(out), "--quiet"]) == 0
    assert sweep_cli.main([str(path), "--out", str(out), "--quiet"]) == 0  # all skipped
    for eid in ("pqn-3x3-1uav-shared", "pqn-3x3-2uav-shared"):
        assert (out / eid / "learning_curve.csv").is_file()
        assert not (out / eid / "params.msgpack").exists()  # only with --keep-params
    with open(out / "coverage.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    assert [(r["map"], r["uavs"], r["counting_bound"]) for r in rows] == [
        ("3x3", "1", "8"),
        ("3x3", "2", "4"),
    ]
    assert "L1 (median greedy makespan" in (out / "coverage.md").read_text()
    # the nearest-frontier heuristic stands beside every row; rows summarised before it was a
    # baseline get it from their run's config
    assert all(int(r["counting_bound"]) <= float(r["frontier"]) < 40 for r in rows)
    for r in rows:  # two seeds per row: shorter + longer + equal = 2
        assert (
            0 <= int(r["seeds_shorter_than_frontier"]) + int(r["seeds_longer_than_frontier"]) <= 2
        )
    summary_file = out / "pqn-3x3-2uav-shared" / "summary.json"
    summary = json.loads(summary_file.read_text())
    del summary["rows"][0]["frontier"]
    # a bound stored by an older classic.bounds is recomputed from the task: the table is the same
    summary["rows"][0]["bound"] = 1
    summary_file.write_text(json.dumps(summary))
    before = (out / "coverage.csv").read_text()
    assert [r["bound"] for r in rows] == ["8", "4"]
    assert sweep_cli.main(["--coverage", str(out)]) == 0
    assert (out / "coverage.csv").read_text() == before
    # Table 3 skips the pqn experiments instead of failing on them
    assert "No finished experiments" in table3.write_table3(out, walk=random_walk)[0].read_text()
    dest = tmp_path / "dest"
    assert sweep_cli.main(["--coverage", str(out), "--table-out", str(dest)]) == 0
    assert (dest / "coverage.csv").read_text() == (out / "coverage.csv").read_text()
    # several folders: one row per (map, UAVs), from the first that has it, named in "source"
    both = tmp_path / "both"
    assert sweep_cli.main(["--coverage", f"{out},{out}", "--table-out", str(both)]) == 0
    assert (both / "coverage.csv").read_text() == (out / "coverage.csv").read_text()
    assert [r["source"] for r in rows] == ["out", "out"]
    assert sweep_cli.main(["--coverage", f"{out},{tmp_path / 'nothing'}"]) == 2
    assert sweep_cli.main(["--coverage", ","]) == 2
    assert sweep_cli.main(["--coverage", str(out), "--table", str(out)]) == 2
    # jaxswarm-plot draws each experiment's learning curve
    assert plot_cli.main([str(out)]) == 0
    assert (out / "figures" / "pqn-3x3-2uav-shared.png").is_file()


def reference_walk_solve_rate(rows: int, cols: int, k: int, budget: int, episodes: int) -> float:
    """The share of uniform random-walk episodes that cover a square map within ``budget``
    steps, played on the NumPy reference environment (independent of ``core.rollout``)."""
    rng = np.random.default_rng(7)
    ref = RefEnv(np.ones((rows, cols), bool), [(0, 0)] * k, budget)
    solved = 0
    for _ in range(episodes):
        ref.reset()
        for _ in range(budget):
            ref.step(list(rng.integers(0, 4, k)))
            if ref.covered():
                solved += 1
                break
    return solved / episodes


@pytest.mark.parametrize(
    "sweep, out",
    [
        ("paper_table2.toml", "results/paper_table3/sweep"),
        ("defect_ablation.toml", "results/defect_ablation"),
    ],
)
def test_the_committed_sweeps_pin_the_xla_fit_and_still_own_their_rows(sweep, out):
    """The default forward became "auto" (the fit kernel); the committed rows were made with the
    XLA fit. Their sweep files say forward = "folded", so every committed folder is still this
    file's result (same hash), and rerunning the command adds nothing and mixes nothing."""
    s = sw.load_sweep(ROOT / "sweeps" / sweep)
    experiments = [dataclasses.replace(e, cfg=e.cfg.replace(seeds=32)) for e in s.experiments]
    assert {e.cfg.forward for e in experiments} == {"folded"}
    assert [sw.experiment_status(ROOT / out, e) for e in experiments] == ["done"] * len(experiments)


@pytest.mark.parametrize(
    "sweep, out",
    [
        ("pqn_table2.toml", "results/learned_coverage/sweep"),
        ("pqn_table2_vdn.toml", "results/learned_coverage/sweep_vdn"),
    ],
)
def test_the_committed_pqn_sweeps_still_own_their_rows(sweep, out):
    """Their folders' config.toml hold switches removed since, at the value the learner kept
    (``pqn_config.REMOVED_KEYS``): every committed folder is still this file's result."""
    s = sw.load_sweep(ROOT / "sweeps" / sweep)
    folders = {p.name for p in (ROOT / out).iterdir() if (p / "config.toml").is_file()}
    status = {e.id: sw.experiment_status(ROOT / out, e) for e in s.experiments}
    assert folders and {i for i, v in status.items() if v == "done"} == folders


def test_coverage_table_refuses_a_paper_table3_folder_without_its_table(tmp_path, capsys):
    sweep = ROOT / "results" / "learned_coverage" / "sweep"
    argv = ["--coverage", str(sweep), "--table-out", str(tmp_path / "t")]
    assert sweep_cli.main([*argv, "--paper-table3", str(tmp_path / "none")]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "no table3.csv there" in err, err
    assert not (tmp_path / "t" / "coverage.md").exists()
    assert sweep_cli.main(["--paper-table3", str(tmp_path)]) == 2  # only with --coverage
