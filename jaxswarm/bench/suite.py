"""Run a ``jaxswarm-bench`` plan: every case of a mode, in order, each record annotated with its
share of this machine's peaks and emitted as soon as it is made."""

from __future__ import annotations

import os
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field

from jaxswarm.agents.paper.fit_kernel import kernel_unavailable, resolve_forward
from jaxswarm.bench import coverage as bench_coverage
from jaxswarm.bench import env as bench_env
from jaxswarm.bench.cases import fit_profile, headline_run, learner_throughput
from jaxswarm.bench.flops import cost_of
from jaxswarm.bench.plan import Plan, plan_for
from jaxswarm.bench.probes import peak_matmul, peak_matmul_one_core, size_name, stream_bandwidth
from jaxswarm.config import TrainConfig

LearnerKey = tuple[int, int, int, int, str]  # rows, cols, uavs, seeds, controller


def _annotate(record: dict, peak: dict, bandwidth: dict, peak_core: dict | None = None) -> dict:
    """Add FLOP/s and bandwidth utilisation to a learner record: against the matmul peak of
    every core (``executed_util``, ``paper_util``) and of one (``executed_util_core``: one
    device's learner runs on one core), and against the bandwidths. The FLOPs are those of the
    ``forward`` that ran (``flops_per_agent_step``)."""
    cost = cost_of(record)
    rate = record["agent_steps_per_s"]
    out = dict(record)
    out["executed_flops_per_agent_step"] = cost["executed_flops"]
    out["executed_flops_per_s"] = cost["executed_flops"] * rate
    out["paper_flops_per_s"] = cost["paper_flops"] * rate
    out["bytes_per_s"] = cost["bytes"] * rate
    if peak:
        out["executed_util"] = out["executed_flops_per_s"] / peak["flops_per_s"]
        out["paper_util"] = out["paper_flops_per_s"] / peak["flops_per_s"]
    if peak_core:
        out["executed_util_core"] = out["executed_flops_per_s"] / peak_core["flops_per_s"]
    if bandwidth:
        out["bandwidth_util"] = {
            size_name(b["array_bytes"]): out["bytes_per_s"] / b["bytes_per_s"]
            for b in bandwidth.values()
        }
    return out


def _annotate_headline(record: dict, peak: dict) -> dict:
    """The headline run's executed FLOP/s over its run time, against the matmul peak of every
    core (the run has a device per core)."""
    cost = cost_of(record)
    out = dict(record)
    out["executed_flops_per_agent_step"] = cost["executed_flops"]
    if record.get("agent_steps_per_s"):
        out["executed_flops_per_s"] = cost["executed_flops"] * record["agent_steps_per_s"]
        if peak:
            out["executed_util"] = out["executed_flops_per_s"] / peak["flops_per_s"]
    return out


@dataclass
class _Bench:
    """One run of a plan: the peaks measured so far, the records made, where they go, and the
    learner cases already measured (``done``; ``states``: (cfg, final state) of profiled ones)."""

    mode: str
    plan: Plan
    emit: Callable[[dict], None]
    records: list[dict] = field(default_factory=list)
    peak: dict = field(default_factory=dict)
    peak_core: dict | None = None
    bandwidth: dict = field(default_factory=dict)
    done: dict[LearnerKey, dict] = field(default_factory=dict)
    states: dict[LearnerKey, tuple] = field(default_factory=dict)

    def add(self, record: dict) -> dict:
        """Stamp ``record`` with the 1-minute load as the case finished, keep and emit it."""
        record["load1"] = os.getloadavg()[0]
        self.records.append(record)
        self.emit(record)
        return record

    def learner(
        self,
        rows,
        cols,
        uavs,
        seeds,
        controller,
        looped=False,
        tag=None,
        state=False,
        block=None,
        forward="auto",
    ):
        """One ``learner_throughput`` case with the plan's repeats, annotated, tagged with its
        ``suite`` and added; ``state``: returns ``(record, cfg, final state)``."""
        plan = self.plan
        result = learner_throughput(
            rows,
            cols,
            uavs,
            seeds,
            controller,
            looped,
            plan.repeats,
            plan.min_agent_steps,
            state,
            seed_block=block,
            reference=plan.reference and not looped,
            forward=forward,
        )
        record, extra = (result[0], result[1:]) if state else (result, ())
        record = _annotate(record, self.peak, self.bandwidth, self.peak_core)
        if tag:
            record["suite"] = tag
        self.add(record)
        return (record, *extra) if state else record


def _machine_cases(bench: _Bench) -> None:
    """The matmul peak of every core (and of one, where there are more), and the bandwidths."""
    plan = bench.plan
    bench.peak = bench.add(peak_matmul(plan.matmul_n, max(4 * plan.repeats, 12)))
    if (bench.peak.get("cores") or 1) > 1:
        bench.peak_core = peak_matmul_one_core(plan.matmul_n, max(4 * plan.repeats, 12))
        if bench.peak_core is not None:
            bench.add(bench.peak_core)
    for num_bytes in plan.bandwidth_bytes:
        bench.bandwidth[num_bytes] = bench.add(stream_bandwidth(num_bytes, max(plan.repeats, 3)))


def _env_cases(bench: _Bench) -> None:
    """Random-action env throughput of each of the plan's (map, UAVs, batch)."""
    plan = bench.plan
    for rows, cols, uavs, batch in plan.env:
        rec = bench_env.env_throughput(rows, cols, uavs, batch, plan.env_steps, plan.repeats)
        bench.add({**rec, "controller": "random"})


def _add_coverage(bench: _Bench, record: dict) -> dict:
    """Add a coverage-learner record with its executed FLOP/s and share of the matmul peak."""
    rate = record["agent_steps_per_s"]
    record["executed_flops_per_s"] = record["executed_flops_per_agent_step"] * rate
    if bench.peak:
        record["executed_util"] = record["executed_flops_per_s"] / bench.peak["flops_per_s"]
    return bench.add(record)


def _pqn_case(bench: _Bench, cfg, other: bool, **tags) -> dict:
    """The pqn learner on ``cfg``; ``variant`` names the network of another width ("2x128";
    None for the preset's), and the targets' keys take it as a suffix."""
    record = bench_coverage.pqn_throughput(cfg, bench.plan.repeats)
    return _add_coverage(bench, {**record, "variant": record["network"] if other else None, **tags})


def _rejax_case(bench: _Bench, changed: dict, other: bool) -> None:
    """The pqn learner and rejax's PQN on the plan's single-UAV map, and their ratio."""
    plan = bench.plan
    rows, cols = plan.coverage_vs_rejax
    cfg = bench_coverage.bench_config(rows, cols, 1, 1, plan.repeats + 1, **changed)
    ours = _pqn_case(bench, cfg, other, suite="rejax")
    variant = ours["variant"]
    theirs = bench_coverage.rejax_throughput(cfg)
    if theirs is None:
        return
    theirs = _add_coverage(bench, {**theirs, "variant": variant, "suite": "rejax"})
    bench.add(
        {
            "case": "coverage_vs_rejax",
            "map": ours["map"],
            "uavs": 1,
            "network": ours["network"],
            "variant": variant,
            "num_envs": ours["num_envs"],
            "pqn_agent_steps_per_s": ours["agent_steps_per_s"],
            "rejax_agent_steps_per_s": theirs["agent_steps_per_s"],
            "speedup": ours["agent_steps_per_s"] / theirs["agent_steps_per_s"],
            "pqn_greedy_makespan": ours["greedy_makespan"],
            "rejax_greedy_makespan": theirs["greedy_makespan"],
            "agent_steps_per_seed": ours["agent_steps_per_seed"],
        }
    )


def _coverage_cases(bench: _Bench) -> None:
    """The coverage learner with the preset's network, then with each other width; then each
    beside rejax's PQN."""
    plan = bench.plan
    changes = dict(plan.coverage_changes)
    variants = [(False, changes)]
    variants += [(True, {**changes, "width": width}) for width in plan.coverage_widths]
    for other, changed in variants:
        for rows, cols, uavs, seeds in plan.coverage:
            cfg = bench_coverage.bench_config(rows, cols, uavs, seeds, plan.repeats + 1, **changed)
            _pqn_case(bench, cfg, other)
    for other, changed in variants if plan.coverage_vs_rejax is not None else ():
        _rejax_case(bench, changed, other)


def _other_forwards(plan: Plan) -> list[str]:
    """The plan's other forward values that differ from the default's concrete value and can
    run here."""
    default_forward = resolve_forward(TrainConfig())[0].forward
    return [
        f
        for f in plan.other_forwards
        if f != default_forward and (f != "kernel" or kernel_unavailable() is None)
    ]


def _learner_cases(bench: _Bench, profiled: set[LearnerKey]) -> None:
    """Each of the plan's learner cases, vmapped; at 16 and 64 seeds also in the CLI's CPU
    layout (seeds one at a time in one call); on 9x9 with 3 UAVs (and the smoke plan's case)
    also with the other forward values."""
    other_forwards = _other_forwards(bench.plan)
    for key in bench.plan.learner:
        if key in profiled:
            bench.done[key], *bench.states[key] = bench.learner(*key, state=True)
        else:
            bench.done[key] = bench.learner(*key)
        if key[3] in (16, 64):
            bench.learner(*key, tag="block", block=1)
        if key[:3] == (9, 9, 3) or bench.mode == "smoke":
            for forward in other_forwards:
                bench.learner(*key, tag="forward", forward=forward)
                if key[3] in (16, 64):
                    bench.learner(*key, tag="forward", block=1, forward=forward)


def _loop_cases(bench: _Bench) -> None:
    """Seeds looped in Python against the same seeds vmapped, and the speed-up."""
    for rows, cols, uavs, seeds, controller in bench.plan.loop:
        looped = bench.learner(rows, cols, uavs, seeds, controller, looped=True)
        vmapped = bench.done.get((rows, cols, uavs, seeds, controller))
        if vmapped is None:
            vmapped = bench.learner(rows, cols, uavs, seeds, controller)
        bench.add(
            {
                "case": "vectorisation",
                "map": looped["map"],
                "uavs": uavs,
                "seeds": seeds,
                "controller": controller,
                "vmap_agent_steps_per_s": vmapped["agent_steps_per_s"],
                "loop_agent_steps_per_s": looped["agent_steps_per_s"],
                "speedup": vmapped["agent_steps_per_s"] / looped["agent_steps_per_s"],
            }
        )


def _profile_cases(bench: _Bench, profiled: set[LearnerKey]) -> None:
    """The fit alone on the final state of each profiled learner case, and its share."""
    for key in sorted(profiled):
        if key not in bench.states:
            bench.done[key], *bench.states[key] = bench.learner(*key, tag="profile", state=True)
        cfg, final = bench.states[key]
        prof = fit_profile(cfg, final, repeats=bench.plan.repeats)
        prof["fit_share_of_step"] = bench.done[key]["agent_steps_per_s"] / prof["fits_per_s"]
        bench.add(prof)


def _scaling_cases(bench: _Bench) -> None:
    """The learner at 16 seeds on each scaling map, and on the scaling task at each seed count
    (cases already measured are not repeated)."""
    plan = bench.plan
    rows_s, cols_s, uavs_s = plan.scaling_task
    keys = [(size, size, uavs, 16, "global") for size, uavs in plan.scaling_maps]
    keys += [(rows_s, cols_s, uavs_s, seeds, "global") for seeds in plan.scaling_seeds]
    for key in keys:
        if key not in bench.done:
            bench.done[key] = bench.learner(*key, tag="scaling")


def run_bench(mode: str, cases: Iterable[str], emit: Callable[[dict], None]) -> list[dict]:
    """Measure every case of ``mode`` in ``cases``; ``emit`` gets each record as it is made."""
    bench = _Bench(mode, plan_for(mode), emit)
    cases = set(cases)
    if cases & {"peak", "learner", "coverage", "headline"}:
        _machine_cases(bench)
    if "env" in cases:
        _env_cases(bench)
    if "coverage" in cases:
        _coverage_cases(bench)
    if "headline" in cases:
        bench.add(_annotate_headline(headline_run(bench.plan.headline), bench.peak))
    profiled = {(*case, "global") for case in bench.plan.profile} if "profile" in cases else set()
    if "learner" in cases:
        _learner_cases(bench, profiled)
    if "loop" in cases:
        _loop_cases(bench)
    if "profile" in cases:
        _profile_cases(bench, profiled)
    if "scaling" in cases:
        _scaling_cases(bench)
    return bench.records
