"""The bench's targets and its JSON document: what the records say against the targets, the
best learner case against the original code, and every record beside the machine."""

from __future__ import annotations

from jaxswarm.bench.flops import flops_per_agent_step
from jaxswarm.bench.plan import HEADLINE
from jaxswarm.config import TrainConfig

# Recorded, not re-measured (docs/original-code.md): the published TensorFlow code's
# steady state on a 2-core x86 CPU, 5x5/1 UAV and 9x9/3 UAVs.
ORIGINAL_AGENT_STEPS_PER_S = (0.14, 0.15)
# the paper's learner on the 2-core CPU, 9x9 with 3 UAVs: agent-steps/s by seeds
LEARNER_TARGETS = {1: 1500.0, 64: 3000.0}
ENV_TARGET = ("10x10", 3, 64, 1_000_000.0)  # map, uavs, batch, env-steps/s
# the coverage learner at 1 seed on 9x9 with 3 UAVs (agent-steps/s)
COVERAGE_TARGET = 50_000
HEADLINE_WALL_S = 120.0  # the headline command on the 2-core CPU, seconds
PEAK_SHARE_TARGET = 0.5  # executed FLOP/s over the matmul peak of the cores the work runs on
REJAX_SPEEDUP_TARGET = 1.5


def _target(measured: float, target: float, at_most: bool = False) -> dict:
    """``measured`` against ``target``: met at or above it (``at_most``: at or below)."""
    met = measured <= target if at_most else measured >= target
    return {"measured": measured, "target": target, "met": met}


def _learner_targets(learners: list[dict]) -> dict[str, dict]:
    """The paper's learner on 9x9 with 3 UAVs, global, vmapped, at each target's seeds."""
    targets = {}
    for seeds, target in LEARNER_TARGETS.items():
        hits = [
            r
            for r in learners
            if r["map"] == "9x9"
            and r["uavs"] == 3
            and r["seeds"] == seeds
            and r["controller"] == "global"
        ]
        if hits:
            value = max(r["agent_steps_per_s"] for r in hits)
            targets[f"learner_9x9_3uav_{seeds}seeds"] = _target(value, target)
    return targets


def _one_core_targets(records: list[dict]) -> dict[str, dict]:
    """The share of one core's matmul peak that one device's learner executes (the CLI's
    layout, blocks of one, and the vmapped rows; 9x9, 3 UAVs, 64 seeds)."""
    shares = [
        r
        for r in records
        if r["case"] == "learner"
        and (r["map"], r["uavs"], r["seeds"], r["controller"]) == ("9x9", 3, 64, "global")
        and r.get("suite") in (None, "block")
        and "executed_util_core" in r
    ]
    if not shares:
        return {}
    value = max(r["executed_util_core"] for r in shares)
    return {"learner_9x9_3uav_64seeds_peak_share_one_core": _target(value, PEAK_SHARE_TARGET)}


def _headline_targets(records: list[dict]) -> dict[str, dict]:
    """The headline run's share of every core's peak, and its wall time (the default flags)."""
    targets = {}
    for r in records:
        if r["case"] == "headline" and "executed_util" in r:
            targets["headline_peak_share_all_cores"] = _target(
                r["executed_util"], PEAK_SHARE_TARGET
            )
        if r["case"] == "headline" and r["command"] == "jaxswarm-train " + " ".join(HEADLINE):
            targets["headline_wall_s"] = _target(r["wall_s"], HEADLINE_WALL_S, at_most=True)
    return targets


def _env_targets(records: list[dict]) -> dict[str, dict]:
    """Random-action env-steps/s of the target's map, UAVs and batch."""
    env_map, env_uavs, env_batch, env_target = ENV_TARGET
    targets = {}
    for r in records:
        if r["case"] == "env" and (r["map"], r["uavs"], r["batch"]) == (
            env_map,
            env_uavs,
            env_batch,
        ):
            targets[f"env_{env_map}_{env_uavs}uav_batch{env_batch}"] = _target(
                r["env_steps_per_s"], env_target
            )
    return targets


def _coverage_targets(records: list[dict]) -> dict[str, dict]:
    """The coverage learner's rate and share of the peak on 9x9 with 3 UAVs at 1 seed, and its
    speed-up over rejax's PQN; the keys of another network's rows end in its name ("_2x128")."""
    targets = {}
    for r in records:
        headline = (
            r["case"] == "coverage_learner"
            and r["learner"] == "pqn"
            and r.get("suite") is None
            and (r["map"], r["uavs"], r["seeds"]) == ("9x9", 3, 1)
        )
        suffix = f"_{r['variant']}" if r.get("variant") else ""
        if headline:
            targets[f"coverage_9x9_3uav_1seed{suffix}"] = _target(
                r["agent_steps_per_s"], COVERAGE_TARGET
            )
            if "executed_util" in r:
                targets[f"coverage_9x9_3uav_1seed_peak_share{suffix}"] = _target(
                    r["executed_util"], PEAK_SHARE_TARGET
                )
        if r["case"] == "coverage_vs_rejax":
            targets[f"coverage_vs_rejax_{r['map']}{suffix}"] = _target(
                r["speedup"], REJAX_SPEEDUP_TARGET
            )
    return targets


def _best_learner(learners: list[dict]) -> dict:
    """The fastest vmapped learner case, and its ratio to the original code's rates."""
    best = max(learners, key=lambda r: r["agent_steps_per_s"])
    lo, hi = ORIGINAL_AGENT_STEPS_PER_S
    return {
        "case": f"{best['map']}/{best['uavs']} UAVs, {best['seeds']} seeds, {best['controller']}",
        "agent_steps_per_s": best["agent_steps_per_s"],
        "ratio_to_original": [best["agent_steps_per_s"] / hi, best["agent_steps_per_s"] / lo],
    }


def summarise(records: list[dict]) -> dict:
    """Targets, ratios to the original code, the bound: derived from the records."""
    learners = [
        r
        for r in records
        if r["case"] == "learner" and r["mode"] == "vmap" and r.get("suite") != "forward"
    ]
    out: dict = {"original_agent_steps_per_s": list(ORIGINAL_AGENT_STEPS_PER_S)}
    targets = _learner_targets(learners)
    targets.update(_one_core_targets(records))
    targets.update(_headline_targets(records))
    targets.update(_env_targets(records))
    targets.update(_coverage_targets(records))
    out["targets"] = targets
    if learners:
        out["best_learner"] = _best_learner(learners)
    return out


def build_report(
    command: str,
    mode: str,
    machine: dict,
    load_before: str,
    load_after: str,
    wall_s: float,
    records: list[dict],
    complete: bool = True,
) -> dict:
    """The JSON document: machine, load, analytic costs, summary and every record."""
    return {
        "command": command,
        "mode": mode,
        "complete": complete,
        "machine": machine,
        "load_before": load_before,
        "load_after": load_after,
        "wall_s": wall_s,
        "flops_per_agent_step": {
            f"{s}x{s}": flops_per_agent_step(s, s, TrainConfig()) for s in (5, 9, 15)
        },
        "summary": summarise(records),
        "records": list(records),
    }
