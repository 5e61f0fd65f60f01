"""jaxswarm-bench: a tiny --smoke run, the FLOP accounting against hand arithmetic, the report."""

import contextlib
import io
import json
import os
import shutil
import subprocess
from pathlib import Path

import pytest

from jaxswarm.bench import cases, cli, flops, probes
from jaxswarm.bench import coverage as bench_coverage
from jaxswarm.bench import report as bench_report
from jaxswarm.bench import summary as bench_summary
from jaxswarm.config import TrainConfig
from tests.conftest import REPO


@pytest.fixture(scope="module")
def smoke(tmp_path_factory):
    """A smoke run without ``--out`` from a scratch folder: it writes to the default folder."""
    cwd = tmp_path_factory.mktemp("bench")
    stdout = io.StringIO()
    with pytest.MonkeyPatch.context() as mp, contextlib.redirect_stdout(stdout):
        mp.chdir(cwd)
        code = cli.main(["--smoke"])
    lines = [json.loads(line) for line in stdout.getvalue().splitlines() if line.strip()]
    return code, lines, cwd / cli.DEFAULT_OUT


@pytest.mark.slow
def test_smoke_prints_one_json_object_per_case_with_the_required_keys(smoke):
    code, lines, _ = smoke
    assert code == 0
    env = [r for r in lines if r["case"] == "env"]
    learner = [r for r in lines if r["case"] == "learner"]
    assert env and learner
    for r in env:
        assert {
            "map",
            "uavs",
            "batch",
            "controller",
            "env_steps_per_s",
            "compile_s",
            "run_s",
        } <= set(r)
        assert r["env_steps_per_s"] > 0
    for r in learner:
        required = {"map", "uavs", "seeds", "controller", "agent_steps_per_s", "compile_s", "run_s"}
        assert required <= set(r)
        assert r["map"] == "3x3" and r["agent_steps_per_s"] > 0
        # fixed work: every seed played every step of every episode
        assert r["agent_steps"] == r["seeds"] * r["episodes"] * r["max_steps"] * r["uavs"]
        assert r["executed_util"] > 0 and r["paper_util"] > r["executed_util"]
        # the FLOPs of the forward that ran, against every core's peak and one core's
        cost = flops.flops_per_agent_step(3, 3, TrainConfig(forward=r["forward"]))
        assert r["executed_flops_per_s"] == pytest.approx(
            cost["executed_flops"] * r["agent_steps_per_s"]
        )
    peaks = {r.get("cores"): r for r in lines if r["case"] == "peak_matmul"}
    for r in learner:
        assert r["executed_util"] == pytest.approx(
            r["executed_flops_per_s"] / peaks[max(peaks)]["flops_per_s"]
        )
        if 1 in peaks and max(peaks) > 1:
            assert r["executed_util_core"] == pytest.approx(
                r["executed_flops_per_s"] / peaks[1]["flops_per_s"]
            )
    assert lines[-1]["case"] == "summary"


@pytest.mark.slow
def test_smoke_times_each_learner_case_in_turn_with_the_plain_reference(smoke):
    _, lines, _ = smoke
    vmapped = [r for r in lines if r["case"] == "learner" and r["mode"] != "loop"]
    assert vmapped
    for r in vmapped:
        assert len(r["reference_times_s"]) == len(r["times_s"]) == r["repeats"]
        assert r["ratio_to_reference"] == pytest.approx(
            r["agent_steps_per_s"] / r["reference_agent_steps_per_s"]
        )
        assert r["agent_steps_per_s_min"] <= r["agent_steps_per_s"] <= r["agent_steps_per_s_max"]
        assert r["kernels_per_step"] >= r["kernels_per_agent_step"] * r["uavs"] > 0


@pytest.mark.slow
def test_smoke_times_the_xla_fit_on_the_same_work_beside_the_default_kernel(smoke):
    _, lines, _ = smoke
    learners = [r for r in lines if r["case"] == "learner" and r["mode"] == "vmap"]
    defaults = [r for r in learners if r.get("suite") is None]
    others = [r for r in learners if r.get("suite") == "forward"]
    # the default, forward = "auto", ran as the kernel (a compiler is here: test_fit_kernel)
    assert [r["forward"] for r in defaults] == ["kernel"]
    assert [r["forward"] for r in others] == ["folded"]
    kernel, folded = defaults[0], others[0]
    for key in ("map", "uavs", "seeds", "controller", "agent_steps", "max_steps", "episodes"):
        assert kernel[key] == folded[key]
    assert folded["ratio_to_reference"] > 0


@pytest.mark.slow
def test_smoke_runs_the_headline_command_in_a_fresh_process(smoke):
    _, lines, _ = smoke
    (head,) = [r for r in lines if r["case"] == "headline"]
    assert head["command"].startswith("jaxswarm-train --map 3x3")
    assert head["wall_s"] >= head["run_s"] > 0 and head["agent_steps"] > 0
    assert head["agent_steps_per_s_wall"] == pytest.approx(head["agent_steps"] / head["wall_s"])
    # read back from the run's config: what ran, and its FLOPs against every core's peak
    assert (head["map"], head["forward"]) == ("3x3", "kernel")
    peak = max((r for r in lines if r["case"] == "peak_matmul"), key=lambda r: r["cores"])
    cost = flops.flops_per_agent_step(3, 3, TrainConfig(forward="kernel"))
    assert head["executed_util"] == pytest.approx(
        cost["executed_flops"] * head["agent_steps_per_s"] / peak["flops_per_s"]
    )
    share = lines[-1]["targets"]["headline_peak_share_all_cores"]
    assert share["measured"] == head["executed_util"]
    assert "headline_wall_s" not in lines[-1]["targets"]  # only the headline command's own


@pytest.mark.slow
def test_smoke_measures_the_coverage_learner_and_rejax_beside_it(smoke):
    _, lines, _ = smoke
    cov = [r for r in lines if r["case"] == "coverage_learner"]
    assert [r["learner"] for r in cov][:2] == ["pqn", "pqn"]
    for r in cov:
        assert r["agent_steps_per_s"] > 0 and r["executed_util"] > 0
        assert r["greedy_makespan"] is None or r["greedy_makespan"] >= 1
    ours = next(r for r in cov if r.get("suite") == "rejax" and r["learner"] == "pqn")
    theirs = next(r for r in cov if r["learner"].startswith("rejax"))
    assert ours["agent_steps_per_seed"] == theirs["agent_steps"]  # at equal steps
    vs, other = [r for r in lines if r["case"] == "coverage_vs_rejax"]
    assert vs["speedup"] == pytest.approx(ours["agent_steps_per_s"] / theirs["agent_steps_per_s"])
    assert "coverage_vs_rejax_4x4" in lines[-1]["targets"]
    # the plan's other width (smoke: 16 beside the smoke preset's 32), measured and named alike
    assert (vs["variant"], other["variant"], other["network"]) == (None, "2x16", "2x16")
    assert [r["network"] for r in cov if r.get("suite") is None] == ["2x32", "2x16"]
    assert "coverage_vs_rejax_4x4_2x16" in lines[-1]["targets"]


def test_coverage_flops_by_hand_for_the_9x9_preset():
    cfg = bench_coverage.bench_config(9, 9, 3, 1, 4)
    d = 17 * 17 * 3 + 3  # the full UAV-centred view of 9x9, 3 channels, and the UAV one-hot
    forward = 2 * (d * 256 + 256 * 256 + 256 * 4)
    expected = forward * (1 + 1 / 32 + 3 * 2)  # act, bootstrap per rollout, 2 epochs fwd+bwd
    assert bench_coverage.flops_per_agent_step(cfg) == pytest.approx(expected)
    assert cfg.num_evals == 4 and cfg.updates_per_eval == 8


@pytest.mark.slow
def test_smoke_writes_the_machine_json(smoke):
    _, lines, out = smoke
    files = list(out.glob("*-smoke.json"))
    assert len(files) == 1
    report = json.loads(files[0].read_text())
    assert files[0].name == report["machine"]["slug"] + "-smoke.json"
    assert report["machine"]["nproc"] >= 1 and report["machine"]["jax"]
    assert report["load_before"] and report["load_after"]
    assert [r["case"] for r in report["records"]] == [r["case"] for r in lines[:-1]]
    assert not (out / "README.md").exists()  # only the full run rewrites the README


def test_default_out_is_a_git_ignored_folder_with_no_tracked_file():
    assert cli._parser().parse_args(["--quick"]).out == cli.DEFAULT_OUT
    assert cli._parser().parse_args(["--quick", "--out", "here"]).out == Path("here")
    if shutil.which("git") is None or not (REPO / ".git").exists():
        pytest.skip("not a git checkout")
    target = cli.DEFAULT_OUT / "cpu-2core-x-quick.json"
    git = ["git", "-C", str(REPO)]
    assert subprocess.run([*git, "check-ignore", "-q", str(target)]).returncode == 0
    tracked = subprocess.run([*git, "ls-files", str(cli.DEFAULT_OUT)], capture_output=True)
    assert tracked.returncode == 0 and tracked.stdout == b""


def test_flop_and_byte_counts_match_hand_arithmetic_for_9x9():
    cost = flops.flops_per_agent_step(9, 9, TrainConfig())
    # D = 81 cells x 3 channels = 243, H = 167, A = 4, M = 60, 2 epochs
    assert cost["obs_dim"] == 243
    assert cost["params"] == 243 * 167 + 167 + 167 * 4 + 4 == 41_420
    rmsprop = 10 * 41_420 * 2  # 828,400
    # plain net forward 2 (40,581 + 668) = 82,498; 1 + 120 + 360 = 481 forwards
    assert cost["paper_flops"] == 82_498 * 481 + rmsprop == 40_509_938
    # folds 4 x 162,992 MACs; per-sample (1 + 120 + 2 x 120) x 972; backward 2 x 2 x 162,324
    macs = 4 * 162_992 + 361 * 972 + 4 * 162_324
    assert macs == 1_652_156
    assert cost["executed_flops"] == 2 * macs + rmsprop == 4_132_712
    # 14 W1-sized f32 arrays + the bool memory (obs and next_obs)
    assert cost["bytes"] == 14 * 40_581 * 4 + 2 * 60 * 243 == 2_301_696


def test_the_fit_kernels_flop_and_byte_counts_by_hand_for_9x9():
    cost = flops.flops_per_agent_step(9, 9, TrainConfig(forward="kernel"))
    rmsprop = 10 * 41_420 * 2
    # folds: to act (XLA), the targets' (also the first epoch's), the second epoch's: 3 x
    # 162,992 MACs; per sample: act 1, targets 2 x 60, the second epoch's forward 60, G 2 x 60
    # = 301 x 972; backward 2 x 2 x 162,324
    macs = 3 * 162_992 + 301 * 972 + 4 * 162_324
    assert cost["executed_flops"] == 2 * macs + rmsprop == 3_690_088
    # W1-sized arrays: the act fold, the targets' fold, 2 passes x 4, the second epoch's fold
    assert cost["bytes"] == 11 * 40_581 * 4 + 2 * 60 * 243
    # a fit that zeroes a channel runs its own first forward: 60 more samples
    zeros = flops.flops_per_agent_step(
        9, 9, TrainConfig(forward="kernel", train_third_channel="zeros")
    )
    assert zeros["executed_flops"] == cost["executed_flops"] + 2 * 60 * 972
    # "auto" counts the XLA fit as written (what the tables have always shown)
    assert flops.flops_per_agent_step(9, 9, TrainConfig())["executed_flops"] == 4_132_712


@pytest.mark.skipif(not hasattr(os, "sched_setaffinity"), reason="needs CPU affinity")
def test_the_one_core_peak_runs_in_a_child_held_to_one_cpu():
    record = probes.peak_matmul_one_core(n=64, repeats=2)
    assert record is not None and record["case"] == "peak_matmul"
    assert record["cores"] == 1 and record["cpu"] == min(os.sched_getaffinity(0))
    assert record["flops_per_s"] >= record["median_flops_per_s"] > 0
    assert probes.peak_matmul(n=64, repeats=2)["cores"] == len(os.sched_getaffinity(0))


def test_flops_grow_with_the_map_and_the_algebra_saves_work():
    small, large = (flops.flops_per_agent_step(s, s, TrainConfig()) for s in (5, 15))
    assert large["executed_flops"] > small["executed_flops"]
    for cost in (small, large):
        assert 5 < cost["paper_flops"] / cost["executed_flops"] < 20


@pytest.mark.parametrize(("rows", "cols", "uavs"), [(3, 3, 1), (9, 9, 3), (5, 7, 3), (15, 15, 1)])
def test_fixed_work_never_allows_a_full_coverage(rows, cols, uavs):
    for seeds in (1, 16, 256):
        work = cases.fixed_work(rows, cols, uavs, seeds, 600)
        assert 1 <= work.max_steps < -(-(rows * cols - 1) // uavs)
        assert work.episodes >= 1


def test_bad_input_is_one_line_value_error():
    with pytest.raises(cases.BenchError, match="covered in one step"):
        cases.fixed_work(1, 2, 3, 1, 10)
    with pytest.raises(ValueError, match="--cases: unknown case"):
        cli.main(["--smoke", "--cases", "warp"])


def test_machine_slug():
    assert probes._slug("Intel(R) Xeon(R) Processor") == "intel-xeon"
    assert probes._slug("AMD EPYC 7763 64-Core Processor") == "amd-epyc-7763"
    assert probes._slug("Intel(R) Core(TM) i7-8700 CPU @ 3.20GHz") == "intel-core-i7"


def test_readme_keeps_the_hand_written_notes(tmp_path):
    record = {
        "case": "learner",
        "map": "9x9",
        "uavs": 3,
        "seeds": 64,
        "controller": "global",
        "mode": "vmap",
        "max_steps": 20,
        "episodes": 1,
        "agent_steps": 3840,
        "agent_steps_per_s": 3500.0,
        "times_s": [1.1, 1.0, 1.2],
        "compile_s": 1.0,
        "run_s": 1.0,
        "repeats": 3,
        "executed_flops_per_s": 1e9,
        "executed_util_core": 0.25,
        "paper_flops_per_s": 1e10,
        "bytes_per_s": 1e9,
    }
    report = {
        "command": "jaxswarm-bench",
        "machine": {
            "slug": "cpu-2core-x",
            "cpu": "X",
            "nproc": 2,
            "memory_gib": 4,
            "device": "cpu",
            "jax": "0",
            "jaxlib": "0",
            "python": "3",
        },
        "load_before": "load average: 1.0",
        "load_after": "load average: 2.0",
        "wall_s": 60.0,
        "summary": bench_summary.summarise([record]),
        "records": [record],
    }
    assert report["summary"]["targets"]["learner_9x9_3uav_64seeds"]["met"]
    path = tmp_path / "README.md"
    path.write_text("old\n<!-- notes -->\nkeep me\n<!-- /notes -->\nold table\n")
    bench_report.write_readme(path, report)
    text = path.read_text()
    assert "keep me" in text and "old table" not in text
    assert "| 9x9 | 3 | global | 64 | vmap | folded | 20 x 1 | 3,500 | 3,840 |" in text
    assert "| 1.00 | - | 25.0% | - |" in text  # exec GFLOP/s, of every core's peak, of one core's
    assert "load average: 2.0" in text


HLO = """HloModule m, entry_computation_layout={()->f32[]}

%fused_computation (p: f32[4]) -> f32[4] {
  %p = f32[4]{0} parameter(0)
  ROOT %s = f32[4]{0} sine(%p)
}

%inner_body (t: (s32[], f32[4])) -> (s32[], f32[4]) {
  %t = (s32[], f32[4]{0}) parameter(0)
  %i = s32[] get-tuple-element(%t), index=0
  %x = f32[4]{0} get-tuple-element(%t), index=1
  %f = f32[4]{0} fusion(%x), kind=kLoop, calls=%fused_computation
  %c = f32[4]{0} copy(%f)
  ROOT %r = (s32[], f32[4]{0}) tuple(%i, %c)
}

%inner_cond (t: (s32[], f32[4])) -> pred[] {
  %t = (s32[], f32[4]{0}) parameter(0)
  %i = s32[] get-tuple-element(%t), index=0
  %n = s32[] constant(3)
  ROOT %lt = pred[] compare(%i, %n), direction=LT
}

%branch_a (x: f32[4]) -> f32[4] {
  %x = f32[4]{0} parameter(0)
  %a = f32[4]{0} add(%x, %x)
  ROOT %m = f32[4]{0} multiply(%a, %x)
}

%branch_b (x: f32[4]) -> f32[4] {
  %x = f32[4]{0} parameter(0)
  ROOT %n = f32[4]{0} negate(%x)
}

%step_body (t: (s32[], f32[4])) -> (s32[], f32[4]) {
  %t = (s32[], f32[4]{0}) parameter(0)
  %w = (s32[], f32[4]{0}) while(%t), condition=%inner_cond, body=%inner_body, TRIP3
  %x = f32[4]{0} get-tuple-element(%w), index=1
  %p = pred[] constant(true)
  %b = f32[4]{0} conditional(%p, %x, %x), true_computation=%branch_a, false_computation=%branch_b
  %i = s32[] get-tuple-element(%w), index=0
  ROOT %r = (s32[], f32[4]{0}) tuple(%i, %b)
}

%step_cond (t: (s32[], f32[4])) -> pred[] {
  %t = (s32[], f32[4]{0}) parameter(0)
  %i = s32[] get-tuple-element(%t), index=0
  %n = s32[] constant(100)
  ROOT %lt = pred[] compare(%i, %n), direction=LT
}

ENTRY %main () -> f32[] {
  %z = f32[4]{0} constant({0, 0, 0, 0})
  %i = s32[] constant(0)
  %t = (s32[], f32[4]{0}) tuple(%i, %z)
  %w = (s32[], f32[4]{0}) while(%t), condition=%step_cond, body=%step_body
  %x = f32[4]{0} get-tuple-element(%w), index=1
  ROOT %r = f32[] reduce(%x, %i), dimensions={0}, to_apply=%branch_b
}
""".replace("TRIP3", 'backend_config={"known_trip_count":{"n":"3"}}')


def test_kernel_count_by_hand_on_a_small_module():
    """One step: the inner while runs 3 x (fusion + copy) + 3 x compare (its condition), the
    conditional counts itself and its larger branch (add, multiply); the step condition one
    compare. Parameters, tuples, get-tuple-element and constants launch nothing; a fusion's
    body and a reduction's combiner are inside their one kernel."""
    from jaxswarm.bench import hlo

    out = hlo.step_loop_kernels(HLO)
    assert out["loops"] == 1
    assert out["by_opcode"] == {
        "fusion": 3,
        "copy": 3,
        "compare": 4,
        "conditional": 1,
        "add": 1,
        "multiply": 1,
    }
    assert out["kernels"] == 13
    module = hlo.parse(HLO)
    assert module.entry == "main"
    whole = hlo.kernels(module, "main")  # a while of unknown trip count: counted once
    assert whole["reduce"] == 1 and whole.total() == 13 + 1


def test_summary_targets_are_the_default_forward_not_the_one_timed_beside_it():
    """The targets take the default's rows (whatever forward it resolved to), never the rows of
    the ``forward`` suite, even where those are faster."""

    def row(rate, forward, suite=None):
        record = {"case": "learner", "map": "9x9", "uavs": 3, "seeds": 64, "mode": "vmap"}
        record.update(controller="global", forward=forward, agent_steps_per_s=rate)
        return record if suite is None else {**record, "suite": suite}

    for default, other in (("kernel", "folded"), ("folded", "kernel")):
        summary = bench_summary.summarise([row(4000.0, default), row(9000.0, other, "forward")])
        target = summary["targets"]["learner_9x9_3uav_64seeds"]
        assert target == {"measured": 4000.0, "target": 3000.0, "met": True}
        assert summary["best_learner"]["agent_steps_per_s"] == 4000.0
