"""Environment throughput with random actions: env-steps per second of ``jit(vmap(scan(step)))``.

One env-step is one simultaneous step of one environment instance (all its UAVs move); an
agent-step is one UAV's move, so agent-steps = env-steps x num_uavs. Actions are drawn inside the
jitted scan with ``jax.random``; a finished episode is reset in place with ``jnp.where`` selects,
so every measured step is a real transition. Host-side timing code; the measured function is pure.
"""

from __future__ import annotations

import json
import statistics
import time
from collections.abc import Callable

import jax
import jax.numpy as jnp

from jaxswarm.env import env

# Random actions are the top 2 bits of a uint32 draw, exact only for four actions.
assert env.NUM_ACTIONS == 4, "bench_env draws actions as 2 random bits"


def make_random_rollout(params: env.EnvParams, num_steps: int) -> Callable:
    """``rollout(key) -> (obs, state, episodes, reward_sum)``: ``num_steps`` random steps.

    Unbatched (vmap it); ``episodes`` counts finished episodes, so nothing is dead code.
    """
    k = params.num_uavs

    def rollout(key: jax.Array):
        reset_key, loop_key = jax.random.split(key)
        first_obs, first_state = env.reset(reset_key, params)

        def body(carry, step_key):
            obs, state, episodes, reward_sum = carry
            # The top 2 bits of uniform uint32 are uniform over the 4 actions. One threefry call
            # per step: randint (two draws) plus a split cost more than the step itself on CPU.
            bits = jax.random.bits(step_key, (k,), jnp.uint32)
            actions = (bits >> 30).astype(jnp.int32)
            next_obs, next_state, rewards, done, _ = env.step(step_key, state, actions, params)
            # Auto-reset: the reset state is fixed by the task, so select it where done.
            obs = jnp.where(done, first_obs, next_obs)
            state = jax.tree.map(lambda a, b: jnp.where(done, a, b), first_state, next_state)
            carry = (obs, state, episodes + done.astype(jnp.int32), reward_sum + rewards.sum())
            return carry, None

        init = (first_obs, first_state, jnp.zeros((), jnp.int32), jnp.zeros((), jnp.float32))
        carry, _ = jax.lax.scan(body, init, jax.random.split(loop_key, num_steps))
        return carry

    return rollout


def env_throughput(
    rows: int,
    cols: int,
    num_uavs: int,
    batch: int,
    num_steps: int = 1000,
    repeats: int = 5,
    seed: int = 0,
    *,
    max_steps: int = 1000,
) -> dict:
    """Random-action throughput of ``batch`` environments on an all-visitable ``rows x cols`` map.

    Compiles once (``compile_s``, seconds), runs once to warm up, then times ``repeats`` runs of
    ``num_steps`` steps each with fresh keys; ``run_s`` is the median run, in seconds.
    ``max_steps`` is the episode budget; ``episodes_per_env`` counts finished (auto-reset)
    episodes per environment in the last run.
    """
    if batch < 1 or num_steps < 1 or repeats < 1:
        raise ValueError(
            f"batch, num_steps and repeats must be at least 1, got {batch}, {num_steps}, {repeats}"
        )
    params = env.square_params(rows, cols, num_uavs, max_steps=max_steps)
    run = jax.jit(jax.vmap(make_random_rollout(params, num_steps)))
    base = jax.random.key(seed)

    def keys(i: int) -> jax.Array:
        return jax.random.split(jax.random.fold_in(base, i), batch)

    start = time.perf_counter()
    compiled = run.lower(keys(0)).compile()
    compile_s = time.perf_counter() - start
    jax.block_until_ready(compiled(keys(0)))  # warm-up

    times = []
    for i in range(1, repeats + 1):
        key_batch = jax.block_until_ready(keys(i))
        start = time.perf_counter()
        _, _, episodes, _ = jax.block_until_ready(compiled(key_batch))
        times.append(time.perf_counter() - start)
    run_s = statistics.median(times)
    env_steps_per_s = batch * num_steps / run_s
    return {
        "case": "env",
        "map": f"{rows}x{cols}",
        "uavs": num_uavs,
        "batch": batch,
        "num_steps": num_steps,
        "env_steps_per_s": env_steps_per_s,
        "agent_steps_per_s": env_steps_per_s * num_uavs,
        "compile_s": compile_s,
        "run_s": run_s,
        "episodes_per_env": float(jnp.mean(episodes)),
        "device": str(jax.devices()[0].platform),
    }


# (rows, cols, num_uavs, batch) of the standard cases.
CASES = [(9, 9, 3, 1), (9, 9, 3, 1024), (10, 10, 3, 1), (10, 10, 3, 64), (10, 10, 3, 1024)]


def main() -> None:
    for rows, cols, num_uavs, batch in CASES:
        print(json.dumps(env_throughput(rows, cols, num_uavs, batch)), flush=True)


if __name__ == "__main__":
    main()
