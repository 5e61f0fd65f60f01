"""``jaxswarm-train --config pqn``: flags, errors, the run folder, determinism, the learning curve,
and the statistics it reports beside the baselines (median CI, unfinished episodes, walk)."""

from __future__ import annotations

import csv
import json
import math

import numpy as np
import pytest
from scipy import stats

from jaxswarm.cli import fly as fly_cli
from jaxswarm.cli import pqn as pqn_cli
from jaxswarm.cli import train as train_cli
from jaxswarm.cli.plot import plot_main
from jaxswarm.evaluate import coverage
from jaxswarm.store import checkpoint as ckpt
from jaxswarm.store.pqn_runs import finite_or_none
from tests.conftest import REPO

NL_FIELD = REPO / "tests" / "data" / "nl_field_188.wkt"
EE_FIELD = REPO / "tests" / "data" / "ee_field_130.wkt"
TINY = ["--config", "pqn", "--map", "3x3", "--uavs", "1", "--seeds", "2", "--quiet"]
TINY += ["--agent-steps", "8192", "--set", "num_envs=16", "--set", "rollout_length=8"]
TINY += ["--set", "width=32", "--set", "minibatches=4", "--set", "eval_every=16"]


def test_learner_of_presets():
    assert pqn_cli.learner_of("pqn") == "pqn"
    assert pqn_cli.learner_of(None) == "paper"
    for preset in ("paper", "original-code", "improved"):
        assert pqn_cli.learner_of(preset) == "paper"


@pytest.mark.parametrize(
    "argv, message",
    [
        (["--episodes", "3"], "--episodes is a paper-learner flag"),
        (["--controller", "per-uav"], "--controller is a paper-learner flag"),
        (["--seed-block", "2"], "--seed-block is a paper-learner flag"),
        (["--set", "nonsense=1"], "unknown pqn config key(s): nonsense"),
        (["--set", "gamma=2"], "gamma must be in [0, 1]"),
        (["--set", "lam=1.5"], "lam must be in [0, 1]"),
        (["--set", "credit=mixed"], "credit = 'mixed': that switch was removed"),
        (["--set", "num_envs=0"], "num_envs must be at least 1"),
        (["--set", "gamma"], "expected KEY=VALUE"),
        (["--map", "3x3", "--field", str(NL_FIELD)], "--map and --field: give one"),
    ],
)
def test_bad_pqn_input_is_one_line_exit_2(argv, message, capsys, tmp_path):
    code = train_cli.train_main(["--config", "pqn", "--out", str(tmp_path / "r"), *argv])
    err = capsys.readouterr().err.strip()
    assert code == 2 and len(err.splitlines()) == 1 and message in err, err


def test_paper_learner_takes_set_and_refuses_pqn_flags(capsys, tmp_path):
    args = train_cli.train_parser().parse_args(["--set", "gamma=0.5", "--set", "hidden=8"])
    cfg = train_cli.resolve_config(args)
    assert cfg.gamma == 0.5 and cfg.hidden == 8
    bad = train_cli.train_parser().parse_args(["--set", "nonsense=1"])
    with pytest.raises(ValueError, match="unknown config key"):
        train_cli.resolve_config(bad)
    assert train_cli.train_main(["--agent-steps", "100", "--out", str(tmp_path / "r")]) == 2
    assert "--agent-steps is a pqn flag" in capsys.readouterr().err


def test_median_ci_is_the_binomial_order_statistic_interval():
    x = np.arange(16.0)
    median, low, high = coverage.median_ci(x)
    assert median == 7.5 and (low, high) == (3.0, 12.0)  # ranks 4 and 13 of 16
    # its coverage is at least 95%, and the next narrower interval's is not
    assert 1 - 2 * stats.binom.cdf(3 - 1 + 0, 16, 0.5) >= 0.95
    assert 1 - 2 * stats.binom.cdf(4, 16, 0.5) < 0.95
    assert coverage.median_ci(np.arange(5.0))[1:] == (0.0, 4.0)  # too few: the range
    spans = coverage.finish_makespans([10, 12, 30], [True, True, False])
    assert spans[-1] == math.inf
    assert coverage.median_ci(spans)[0] == 12.0


def test_judge_counts_unfinished_as_infinite():
    base = coverage.Baselines(8, 8, "sweep", 0.25, 45.0)
    row = coverage.judge(np.array([8, 9, 40, 40]), np.array([True, True, False, False]), base)
    assert row["finished_share"] == 0.5 and row["greedy_best"] == 8.0
    assert row["greedy_median"] == math.inf  # half the seeds never finish: so does the median
    mostly = coverage.judge(np.array([8, 9, 10]), np.array([True, True, False]), base)
    assert mostly["greedy_median"] == 9.0 and mostly["ratio_to_bound"] == 9.0 / 8
    all_bad = coverage.judge(np.array([40, 40]), np.array([False, False]), base)
    assert all_bad["greedy_median"] == math.inf and finite_or_none(all_bad)["greedy_median"] is None


def test_baselines_on_a_row_by_hand():
    base = coverage.baselines(np.ones((1, 4), bool), np.array([[0, 0]]), budget=3)
    assert base.bound == 3 and base.classic == 3 and base.frontier == 3.0
    # the walk finishes a 1x4 row within 3 steps only by going right three times: (1/4)^3
    assert 0.0 <= base.walk_finished <= 0.2
    assert base.walk_median > 3
    # the heuristic too needs the budget: 3 steps, not 2
    assert coverage.frontier_makespan(np.ones((1, 4), bool), np.array([[0, 0]]), 2) == math.inf
    # two UAVs from the middle of a 1x5 row: in turn, the second one goes the other way
    two = coverage.frontier_makespan(np.ones((1, 5), bool), np.array([[0, 2], [0, 2]]), 9)
    assert two == 2.0


@pytest.mark.slow
def test_pqn_takes_the_runners_flags_seed_chunks_and_a_resume(tmp_path, capsys):
    """--seed-chunk, --devices and --checkpoint-every / --resume: the one runner's, for pqn too;
    a resumed finished run rewrites the same learning curve."""
    out = tmp_path / "chunked"
    argv = [*TINY, "--seed-chunk", "1", "--devices", "1", "--checkpoint-every", "1"]
    assert train_cli.train_main([*argv, "--out", str(out)]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["seed_block"] == 1 and summary["devices"] == 1
    curve = (out / "learning_curve.csv").read_text()
    assert train_cli.train_main([*argv, "--resume", str(out)]) == 0
    assert "resuming from" in capsys.readouterr().out
    assert (out / "learning_curve.csv").read_text() == curve
    code = train_cli.train_main([*TINY, "--resume", str(out)])  # without --seed-chunk 1
    assert code == 2 and "--seed-chunk 1" in capsys.readouterr().err


@pytest.mark.slow
def test_tiny_pqn_run_folder_is_deterministic_and_plots(tmp_path, capsys):
    runs = []
    for name in ("a", "b"):
        assert train_cli.train_main([*TINY, "--out", str(tmp_path / name)]) == 0
        runs.append(tmp_path / name)
    out = capsys.readouterr().out
    assert "greedy median [95% CI]" in out and "3x3/1" in out
    a, b = runs
    for file in ("learning_curve.csv", "params.msgpack", "config.toml"):
        assert (a / file).read_bytes() == (b / file).read_bytes(), file
    summary = json.loads((a / "summary.json").read_text())
    (row,) = summary["rows"]
    assert row["bound"] == 8 and row["classic"] == 8 and row["seeds"] == 2
    with open(a / "learning_curve.csv", newline="") as f:
        records = list(csv.DictReader(f))
    assert {r["seed"] for r in records} == {"0", "1"} and {r["task"] for r in records} == {"3x3/1"}
    # another seed gives another network
    assert train_cli.train_main([*TINY, "--seed", "1", "--out", str(tmp_path / "c")]) == 0
    assert (tmp_path / "c" / "params.msgpack").read_bytes() != (a / "params.msgpack").read_bytes()
    # the run folder's config reproduces the run
    again = ["--config", str(a / "config.toml"), "--quiet", "--out", str(tmp_path / "d")]
    assert train_cli.train_main(again) == 0
    assert (tmp_path / "d" / "params.msgpack").read_bytes() == (a / "params.msgpack").read_bytes()
    assert plot_main([str(a)]) == 0 and (a / "figures" / "learning_curve.png").is_file()


def test_keep_best_judges_each_seed_at_its_kept_evaluation(tmp_path, capsys):
    out = tmp_path / "best"
    assert train_cli.train_main([*TINY, "--set", "keep=best", "--out", str(out)]) == 0
    assert "best-evaluated network" in capsys.readouterr().out
    summary = json.loads((out / "summary.json").read_text())
    kept = summary["kept"]["eval"]
    assert len(kept) == 2 and all(0 <= e < 4 for e in kept), kept
    with open(out / "learning_curve.csv", newline="") as f:
        records = list(csv.DictReader(f))
    at = [
        next(r for r in records if r["seed"] == str(s) and r["eval"] == str(e))
        for s, e in enumerate(kept)
    ]
    spans = coverage.finish_makespans(
        [float(r["makespan"]) for r in at], [r["finished"] == "1" for r in at]
    )
    (row,) = summary["rows"]
    median = float(np.median(spans))
    assert (row["greedy_median"] is None) if math.isinf(median) else row["greedy_median"] == median
    assert summary["kept"]["agent_steps"] == [int(r["agent_steps"]) for r in at]
    # each kept evaluation scores no worse than any other of its seed (one task: unfinished,
    # then the makespan)
    for s, e in enumerate(kept):
        mine = [r for r in records if r["seed"] == str(s)]
        score = [(r["finished"] != "1", int(r["makespan"])) for r in mine]
        assert score[e] == min(score)
    # without the key: no "kept" entry, no second file, and the last networks, which the
    # keep = "best" run also wrote (keeping changes nothing in the learning)
    plain = tmp_path / "last"
    assert train_cli.train_main([*TINY, "--out", str(plain)]) == 0
    assert "kept" not in json.loads((plain / "summary.json").read_text())
    assert not (plain / "params-last.msgpack").exists()
    last = (out / "params-last.msgpack").read_bytes()
    assert last == (plain / "params.msgpack").read_bytes()


@pytest.mark.slow
def test_pqn_flies_a_field_and_writes_plans(tmp_path, capsys):
    argv = ["--config", "pqn", "--field", str(NL_FIELD), "--cell-size", "20", "--uavs", "2"]
    argv += ["--seeds", "2", "--quiet", "--agent-steps", "4096", "--set", "task=sampled"]
    argv += ["--set", "view=crop+pooled", "--set", "num_envs=16", "--set", "rollout_length=8"]
    argv += ["--set", "width=32", "--set", "minibatches=4", "--set", "eval_every=16"]
    argv += ["--set", "rows=6", "--set", "cols=6"]  # a small canvas: few eval tasks to judge
    assert train_cli.train_main([*argv, "--out", str(tmp_path / "f")]) == 0
    out = capsys.readouterr().out
    assert "the field, flown greedily" in out and "flight plans:" in out
    summary = json.loads((tmp_path / "f" / "summary.json").read_text())
    assert summary["field"]["bound"] >= 1 and (tmp_path / "f" / "plans" / "uav0.plan").is_file()
    # jaxswarm-fly: the trained networks again, on the same field (the same row) and on a field
    # they never saw, without training
    same = [str(tmp_path / "f"), "--field", str(NL_FIELD), "--cell-size", "20", "--uavs", "2"]
    assert fly_cli.fly_main([*same, "--out", str(tmp_path / "again")]) == 0
    again = json.loads((tmp_path / "again" / "fly.json").read_text())
    for key in ("bound", "greedy_median", "finished_share", "classic", "seed"):
        assert again[key] == summary["field"][key], key
    other = [str(tmp_path / "f"), "--field", str(EE_FIELD), "--cell-size", "20", "--uavs", "2"]
    assert fly_cli.fly_main(other) == 0
    record = json.loads((tmp_path / "f" / "fly-ee_field_130-2uav" / "fly.json").read_text())
    assert record["seeds"] == 2 and 0.0 < record["coverage_mean"] <= 1.0
    assert (tmp_path / "f" / "fly-ee_field_130-2uav" / "plans" / "uav0.plan").is_file()
    # --rescue: its own folder; never worse coverage, and a seed it did not touch flies the same
    assert fly_cli.fly_main([*other, "--rescue"]) == 0
    assert "loop rescue steps per seed" in capsys.readouterr().out
    rescued = json.loads((tmp_path / "f" / "fly-ee_field_130-2uav-rescue" / "fly.json").read_text())
    assert rescued["loop_rescue"] is True and len(rescued["rescued_steps"]) == 2
    assert record["loop_rescue"] is False and record["rescued_steps"] == [0, 0]
    assert rescued["coverage_mean"] >= record["coverage_mean"]
    if rescued["rescued_steps"] == [0, 0]:
        assert rescued["greedy_best"] == record["greedy_best"]
    capsys.readouterr()
    for bad, message in (
        ([str(tmp_path / "f")], "--field is required"),
        ([str(tmp_path / "nothing"), "--field", str(EE_FIELD)], "not a run folder"),
        ([*other, "--last"], 'only a keep = "best" run keeps both'),
    ):
        assert fly_cli.fly_main(bad) == 2
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1 and message in err, err
    # a "full" view cannot fly a field larger than its training canvas (the preset's 5x5)
    small = ["--config", "pqn", "--field", str(NL_FIELD), "--cell-size", "20", "--quiet"]
    assert train_cli.train_main([*small, "--out", str(tmp_path / "g")]) == 2
    assert "exceeds the 5x5 training canvas" in capsys.readouterr().err


def test_pqn_run_checkpoints_and_resumes_from_the_cli(tmp_path, capsys):
    # 8,000 agent-steps are 62.5 updates of 128: the run plays 4 whole blocks of 16 (8,192)
    flags = [*TINY, "--agent-steps", "8000"]
    out = tmp_path / "run"
    assert train_cli.train_main([*flags, "--out", str(out), "--checkpoint-every", "1"]) == 0
    first = json.loads((out / "summary.json").read_text())
    # the banner says what runs: whole evaluation blocks of updates, and their agent-steps
    banner = capsys.readouterr().out.splitlines()[0]
    assert f"~{first['agent_steps_per_seed']:,} agent-steps per seed" in banner, banner
    assert ckpt.latest_checkpoint(out) is not None  # the runner's checkpoints, as for the paper
    assert train_cli.train_main([*flags, "--resume", str(out)]) == 0
    again = json.loads((out / "summary.json").read_text())
    assert again["rows"] == first["rows"]  # the finished run's checkpoint: the same evaluation
    changed = [*flags, "--set", "learning_rate=0.01", "--resume", str(out)]
    capsys.readouterr()
    assert train_cli.train_main(changed) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "other settings (learning_rate" in err, err
    assert train_cli.train_main([*flags, "--resume", str(tmp_path / "nothing")]) == 2
    assert "no such run folder" in capsys.readouterr().err


def test_paper_preset_column_shows_greedy_where_table3_has_it(tmp_path):
    from jaxswarm.evaluate.learned import paper_preset_column

    table = tmp_path / "table3.csv"
    head = "preset,map,controller,uavs,seeds,median_makespan,greedy_finished,greedy_makespan_median"
    table.write_text(
        head
        + "\npaper,5x5,baseline,1,32,173.0,20,26.0"
        + "\npaper,6x6,global,2,32,159.0,3,inf"
        + "\npaper,6x6,per-uav,2,32,200.0,0,inf"
        + "\nimproved,5x5,baseline,1,32,50.0,32,24.0"
        + "\npaper,7x7,baseline,1,32,300.0,,\n"
    )
    column = paper_preset_column(table)
    assert column == {
        ("5x5", 1): "greedy 26 (20/32 finish); 173 (training, solved only)",
        ("6x6", 2): "greedy not finished (3/32 finish); 159 (training, solved only)",
        ("7x7", 1): "300 (training, solved only)",  # a Table 3 from before the greedy column
    }


def _coverage_experiment(name: str, uavs: int, spans) -> dict:
    """A pqn sweep experiment as ``learned.pqn_experiments`` returns it (only what the table
    reads)."""
    rows, cols = map(int, name.split("x"))
    row = {
        "task": f"{name}/{uavs}",
        "cells": rows * cols,
        "uavs": uavs,
        "seeds": len(spans),
        "greedy_median": float(np.median(spans)),
        "greedy_ci_low": float(np.min(spans)),
        "greedy_ci_high": float(np.max(spans)),
        "finished_share": float(np.mean(np.isfinite(spans))),
        "bound": 8,
        "classic": 9,
        "walk_median": 64.0,
        "walk_finished_share": 0.1,
        "p_vs_walk": 1e-6,
        "p_shorter_than_walk": 1.0,
    }
    meta = {"map": name}
    summary = {"rows": [row], "agent_steps_per_seed": 1000}
    return {"meta": meta, "summary": summary, "spans": np.asarray(spans, float)}


def test_l1b_tests_each_paper_network_and_shows_the_weaker_result_with_holm():
    from jaxswarm.analysis.stats import holm, mann_whitney

    better = np.array([12.0] * 8 + [13.0] * 8)
    mixed = np.full(16, 20.0)
    paper = {
        ("5x5", 2): {"global": np.full(32, np.inf), "per-uav": np.full(32, 30.0)},
        ("6x6", 2): {"global": np.full(32, 10.0), "per-uav": np.full(32, np.inf)},
    }
    experiments = [
        _coverage_experiment("5x5", 2, better),
        _coverage_experiment("6x6", 2, mixed),
        _coverage_experiment("7x7", 1, better),  # no paper row: not tested
    ]
    rows = {(r["map"], r["uavs"]): r for r in coverage.coverage_rows(experiments, {}, paper)}
    a, b, c = rows["5x5", 2], rows["6x6", 2], rows["7x7", 1]
    # the larger p of the two networks' tests, the weaker direction
    want_a = max(mann_whitney(better, other).p for other in paper["5x5", 2].values())
    assert a["p_vs_paper"] == pytest.approx(want_a) and a["p_shorter_than_paper"] == 1.0
    assert b["p_shorter_than_paper"] == 0.0  # longer than the paper's global network
    assert c["p_vs_paper"] is None and c["p_vs_paper_holm"] is None
    np.testing.assert_allclose(
        [a["p_vs_paper_holm"], b["p_vs_paper_holm"]], holm([a["p_vs_paper"], b["p_vs_paper"]])
    )
    table = coverage.coverage_markdown(list(rows.values()), "t")
    lines = {line.split(" | ")[0]: line for line in table.splitlines() if line.startswith("| ")}
    assert lines["| 5x5"].rstrip(" |").split(" | ")[-1].startswith("shorter (")
    assert lines["| 6x6"].rstrip(" |").split(" | ")[-1].startswith("longer (")
    assert lines["| 7x7"].rstrip(" |").split(" | ")[-1] == "-"


def test_the_paper_spans_and_the_final_spans_are_read_from_the_run_folders(tmp_path):
    from jaxswarm.evaluate.learned import final_spans, paper_preset_spans
    from jaxswarm.store.runs import EXPERIMENT_FILE

    sweep = tmp_path / "sweep"
    for preset, controller in (("paper", "global"), ("paper", "per-uav"), ("improved", "global")):
        folder = sweep / f"{preset}-5x5-2uav-{controller}"
        folder.mkdir(parents=True)
        meta = {"preset": preset, "map": "5x5", "num_uavs": 2, "controller": controller}
        (folder / EXPERIMENT_FILE).write_text(json.dumps(meta))
        greedy = {"makespan": [10, 20, 30], "finished": [True, False, controller == "global"]}
        (folder / "summary.json").write_text(json.dumps({"greedy": greedy}))
    spans = paper_preset_spans(sweep)
    assert list(spans) == [("5x5", 2)] and sorted(spans["5x5", 2]) == ["global", "per-uav"]
    np.testing.assert_array_equal(spans["5x5", 2]["global"], [10, np.inf, 30])
    np.testing.assert_array_equal(spans["5x5", 2]["per-uav"], [10, np.inf, np.inf])
    assert paper_preset_spans(tmp_path / "nothing") == {}
    run = tmp_path / "run"
    run.mkdir()
    (run / "learning_curve.csv").write_text(
        "seed,eval,agent_steps,task,makespan,finished,coverage\n"
        "1,0,100,5x5/2,30,0,0.5\n0,0,100,5x5/2,20,1,1\n"
        "1,1,200,5x5/2,14,1,1\n0,1,200,5x5/2,32,0,0.9\n"
    )
    np.testing.assert_array_equal(final_spans(run, "5x5/2"), [np.inf, 14])  # seed order
    assert final_spans(run, "9x9/3") is None and final_spans(tmp_path, "5x5/2") is None


def test_coverage_rows_read_an_unfinished_heuristic_back_as_infinite():
    """``summary.json`` stores inf as null: the table must show the heuristic as unfinished, not
    as missing, and count every finished seed as shorter than it."""
    row = {
        "task": "5x5/1", "cells": 25, "uavs": 1, "seeds": 2, "greedy_median": 30.0,
        "greedy_ci_low": 30.0, "greedy_ci_high": 30.0, "finished_share": 1.0, "bound": 24,
        "classic": 24, "walk_median": 200.0, "walk_finished_share": 0.0,
    }  # fmt: skip
    experiment = {
        "meta": {"map": "5x5"},
        "summary": {"agent_steps_per_seed": 10, "rows": [dict(row, frontier=None)]},
        "spans": np.array([30.0, 30.0]),
    }
    (got,) = coverage.coverage_rows([experiment])
    assert got["frontier"] == math.inf
    assert (got["seeds_shorter_than_frontier"], got["seeds_longer_than_frontier"]) == (2, 0)
    assert "| unfin. | 2 / 0 |" in coverage.coverage_markdown([got], "t")
    # a median over an even count of seeds keeps its half step in both tables (it was rounded
    # half to even: 32.5 printed as 32)
    half = dict(got, greedy_median=32.5, greedy_ci_low=32.0, greedy_ci_high=34.0)
    assert "| 32.5 [32, 34] |" in coverage.coverage_markdown([half], "t")
    summary_row = dict(half, task="8x8/2", ratio_to_bound=32.5 / 24)
    assert "32.5 [32, 34]" in coverage.format_table([summary_row], "t")
    experiment["summary"]["rows"] = [row]  # no key: not measured
    (missing,) = coverage.coverage_rows([experiment])
    assert missing["frontier"] is None and missing["seeds_shorter_than_frontier"] is None
