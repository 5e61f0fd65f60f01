"""What each ``jaxswarm-bench`` mode measures: ``--smoke``, ``--quick`` and ``--full``."""

from __future__ import annotations

from dataclasses import dataclass

# the command the project is known by, run as a user runs it (the "headline" case)
HEADLINE = ("--map", "9x9", "--uavs", "3", "--seeds", "64")


@dataclass(frozen=True)
class Plan:
    """What a mode measures."""

    env: tuple[tuple[int, int, int, int], ...]  # rows, cols, uavs, batch
    env_steps: int
    learner: tuple[tuple[int, int, int, int, str], ...]  # rows, cols, uavs, seeds, controller
    loop: tuple[tuple[int, int, int, int, str], ...]
    profile: tuple[tuple[int, int, int, int], ...]  # rows, cols, uavs, seeds
    scaling_maps: tuple[tuple[int, int], ...]  # (size, uavs) at scaling_seeds
    scaling_seeds: tuple[int, ...]  # on scaling_task
    scaling_task: tuple[int, int, int]
    repeats: int
    min_agent_steps: int
    bandwidth_bytes: tuple[int, ...]
    matmul_n: int
    # the coverage learner (pqn preset): (rows, cols, uavs, seeds); the single-UAV map of the
    # comparison with rejax's PQN; preset changes (smoke: a small network and few envs)
    coverage: tuple[tuple[int, int, int, int], ...] = ()
    coverage_vs_rejax: tuple[int, int] | None = None
    coverage_changes: tuple[tuple[str, object], ...] = ()
    # other MLP widths, each measured like the preset's (the coverage cases and rejax): the
    # coverage target is a speed "with a network of your choice that meets L1"
    coverage_widths: tuple[int, ...] = ()
    # time every learner case in turn with the plain-forward reference of the same work
    reference: bool = False
    headline: tuple[str, ...] = HEADLINE  # the jaxswarm-train flags of the "headline" case
    # the learner cases of 9x9 with 3 UAVs are also timed with these other forward values (those
    # that differ from the default's concrete value and can run here)
    other_forwards: tuple[str, ...] = ()


def plan_for(mode: str) -> Plan:
    """The plan of ``mode``: "smoke" (tiny 3x3 cases, one repeat), "quick" or "full"."""
    if mode == "smoke":
        return Plan(
            env=((3, 3, 1, 2),),
            env_steps=50,
            learner=((3, 3, 1, 2, "global"),),
            loop=(),
            profile=(),
            scaling_maps=(),
            scaling_seeds=(),
            scaling_task=(3, 3, 1),
            repeats=1,
            min_agent_steps=4,
            bandwidth_bytes=(1 << 16,),
            matmul_n=128,
            coverage=((4, 4, 2, 1),),
            coverage_vs_rejax=(4, 4),
            coverage_widths=(16,),
            reference=True,
            other_forwards=("folded", "kernel"),
            headline=("--map", "3x3", "--uavs", "1", "--seeds", "2", "--episodes", "2"),
            coverage_changes=(("num_envs", 16), ("width", 32), ("minibatches", 4)),
        )
    if mode == "quick":
        return Plan(
            env=((10, 10, 3, 64),),
            env_steps=1000,
            learner=((9, 9, 3, 1, "global"), (9, 9, 3, 64, "global")),
            loop=(),
            profile=(),
            scaling_maps=(),
            scaling_seeds=(),
            scaling_task=(9, 9, 3),
            repeats=3,
            min_agent_steps=600,
            bandwidth_bytes=(1 << 20, 256 << 20),
            matmul_n=1024,
            coverage=((9, 9, 3, 1),),
            coverage_vs_rejax=(9, 9),
            coverage_widths=(128,),
            reference=True,
            other_forwards=("folded", "kernel"),
        )
    learner = tuple(
        (size, size, uavs, seeds, controller)
        for size, uavs in ((5, 1), (9, 3))
        for controller in ("global", "per-uav")
        for seeds in (1, 16, 64, 256)
    )
    return Plan(
        env=tuple((s, s, 3, b) for s in (10, 9) for b in (1, 64, 1024)),
        env_steps=1000,
        learner=learner,
        loop=tuple((s, s, u, 16, c) for s, u in ((5, 1), (9, 3)) for c in ("global", "per-uav")),
        profile=((9, 9, 3, 1), (9, 9, 3, 64)),
        scaling_maps=tuple((s, u) for u in (1, 3) for s in (5, 7, 9, 11, 13, 15)),
        scaling_seeds=(1, 4, 16, 64, 256),
        scaling_task=(9, 9, 3),
        repeats=3,
        min_agent_steps=600,
        bandwidth_bytes=(1 << 20, 32 << 20, 256 << 20),
        matmul_n=1024,
        coverage=((9, 9, 3, 1), (9, 9, 3, 16)),
        coverage_vs_rejax=(9, 9),
        coverage_widths=(128,),
        other_forwards=("folded", "kernel"),
    )
