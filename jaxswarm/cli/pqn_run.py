"""Train the PQN learner on one map for S seeds and print greedy makespans beside the baselines.

    python -m jaxswarm.cli.pqn_run --map 5x5 --uavs 1 --seeds 4 [--agent-steps N] [--set k=v ...]

Host only. Prints compile and run time, agent-steps/s, the greedy learning curve (median
makespan over seeds per evaluation) and a summary row per eval task with the lower bound
(``classic.lower_bound``), the classic planner and a random walk on the same map.
"""

from __future__ import annotations

import argparse
import json
import time
from collections.abc import Sequence

import jax
import numpy as np

from jaxswarm.classic.bounds import lower_bound
from jaxswarm.classic.planner import plan_classic
from jaxswarm.config import CONFIGS_DIR
from jaxswarm.core import env, pqn
from jaxswarm.core.rollout import make_random_walk
from jaxswarm.pqn_config import load_pqn_config

WALK_EPISODES = 64
WALK_BUDGET_FACTOR = 15  # the walk needs ~7-12x the bound: give it room to finish


def _value(text: str):
    for cast in (int, float):
        try:
            return cast(text)
        except ValueError:
            pass
    return {"true": True, "false": False}.get(text.lower(), text)


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="pqn_run", description=__doc__.splitlines()[0])
    p.add_argument("--config", default=str(CONFIGS_DIR / "pqn.toml"))
    p.add_argument("--map", default=None, help="RxC of the fixed map (default: the config's)")
    p.add_argument("--uavs", type=int, default=None)
    p.add_argument("--seeds", type=int, default=None)
    p.add_argument("--agent-steps", type=int, default=None)
    p.add_argument("--set", nargs="*", default=[], help="config overrides key=value")
    p.add_argument("--json", default=None, help="write the summary here")
    args = p.parse_args(argv)

    overrides = {k: _value(v) for k, v in (item.split("=", 1) for item in args.set)}
    if args.map:
        rows, cols = (int(x) for x in args.map.lower().split("x"))
        overrides.update(rows=rows, cols=cols)
    if args.uavs is not None:
        overrides["num_uavs"] = args.uavs
    if args.seeds is not None:
        overrides["seeds"] = args.seeds
    if args.agent_steps is not None:
        overrides["total_agent_steps"] = args.agent_steps
    cfg = load_pqn_config(args.config, **overrides)

    keys = jax.random.split(jax.random.key(cfg.seed), cfg.seeds)
    train = jax.jit(jax.vmap(pqn.make_train(cfg)))
    t0 = time.perf_counter()
    compiled = train.lower(keys).compile()
    compile_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    state, metrics = jax.block_until_ready(compiled(keys))
    run_s = time.perf_counter() - t0
    agent_steps = int(np.asarray(state.agent_steps).sum())
    print(
        f"{cfg.seeds} seeds x {int(state.agent_steps[0]):,} agent-steps: compile {compile_s:.1f} s,"
        f" run {run_s:.1f} s, {agent_steps / run_s:,.0f} agent-steps/s (all seeds)"
    )

    names, tasks = pqn.eval_tasks(cfg)
    ev = jax.tree.map(np.asarray, metrics.eval)  # (S, num_evals, n)
    if args.json:
        np.savez(
            args.json + ".npz",
            names=np.array(names),
            **{f: getattr(ev, f) for f in ev.__dataclass_fields__},
        )
    print("greedy median makespan per eval (agent-steps per seed):")
    for i in range(ev.makespan.shape[1]):
        med = np.median(ev.makespan[:, i], axis=0)
        fin = ev.finished[:, i].mean(axis=0)
        cells = "  ".join(f"{n}:{m:.0f}({f:.0%})" for n, m, f in zip(names, med, fin, strict=True))
        print(f"  {int(ev.agent_steps[0, i]):>10,}  {cells}")

    rows = []
    for j, name in enumerate(names):
        k = int(tasks.active[j].sum())
        mask = np.asarray(tasks.env.visitable[j])
        start = np.asarray(tasks.env.start[j, :k])
        try:
            bound = lower_bound(mask, start)
            classic = plan_classic(mask, start).makespan
            budget = WALK_BUDGET_FACTOR * max(bound, 1)
            walk_params = env.make_params(mask, start, max_steps=budget)
            walk = jax.jit(make_random_walk(walk_params, WALK_EPISODES))(jax.random.key(1))
            walk_steps = np.where(np.asarray(walk.solved), np.asarray(walk.steps), np.inf)
        except ValueError as error:  # a degenerate sampled task: report the learner alone
            print(f"{name}: no baselines ({error})")
            bound, classic, walk_steps = -1, -1, np.array([np.nan])
        makespans = ev.makespan[:, -1, j]
        finished = ev.finished[:, -1, j]
        rows.append(
            {
                "task": name,
                "bound": bound,
                "classic": classic,
                "walk_median": float(np.median(walk_steps)),
                "greedy": makespans.tolist(),
                "greedy_median": float(np.median(np.where(finished, makespans, np.inf))),
                "finished": float(finished.mean()),
                "coverage": ev.coverage[:, -1, j].tolist(),
            }
        )
        r = rows[-1]
        print(
            f"{name}: bound {bound}, classic {classic}, walk median {r['walk_median']:.0f}, "
            f"greedy {makespans.tolist()} (median {r['greedy_median']:.0f}, "
            f"{r['finished']:.0%} finished)"
        )
    if args.json:
        summary = {
            "config": cfg.to_dict(),
            "compile_s": compile_s,
            "run_s": run_s,
            "agent_steps_per_s": agent_steps / run_s,
            "rows": rows,
        }
        with open(args.json, "w") as fh:
            json.dump(summary, fh, indent=1)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
