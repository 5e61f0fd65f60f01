"""The coverage learner's throughput (``jaxswarm-bench`` case ``coverage``), and rejax's PQN on the
same single-UAV task beside it.

``pqn_throughput`` times the pqn learner (``core.pqn.make_stages``, the preset's network and
sizes) on a Table 2 map: one evaluation block per call, blocks after the first timed. An
agent-step is one active UAV's action with its share of the learning. The executed FLOPs per
agent-step are counted from the MLP's shapes: the forward pass that acts, the bootstrap's
forward pass of the last observation (one per rollout and stream), and ``epochs`` forward and
backward passes of the update (backward = 2 forward). The evaluation's greedy episodes are
timed but not counted.

``rejax_throughput`` runs rejax's PQN (the optional ``rejax`` extra) on the same task through
``integrations.gymnax.CoverageEnv``, with the pqn learner's input (the UAV-centred view),
rewards, network (width x depth, LayerNorm + ReLU), env count, rollout length, epochs,
minibatches, learning rate, gradient clipping, epsilon schedule and number of env steps (its
optimiser is Adam, the preset's RAdam). Two changes to the released rejax 0.1.3 make it
comparable, and they are said wherever its numbers are shown:

- ``create_agent`` builds the pqn learner's widths (rejax hard-codes 64 x 64);
- ``calculate_targets`` is the correct Q(lambda) recursion. The released one bootstraps step
  ``t`` from Q(s_{t+2}) (rejax issue #34, fixed on its main branch, not released).

It cannot mask moves off the field (the pqn preset does), so its greedy policy may bump into
walls; its greedy makespan is shown as measured.
"""

from __future__ import annotations

import math
import time
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from jaxswarm.agents.pqn import pqn
from jaxswarm.config import preset_path
from jaxswarm.env import env, views
from jaxswarm.env.env import NUM_ACTIONS
from jaxswarm.pqn_config import PQNConfig, load_pqn_config


def bench_config(
    rows: int, cols: int, uavs: int, seeds: int, blocks: int, **changes: Any
) -> PQNConfig:
    """The pqn preset (with ``changes``) on a ``rows x cols`` map with ``uavs`` UAVs, ``blocks``
    evaluation blocks of 8 updates each (the first compiles and warms up)."""
    base = load_pqn_config(preset_path("pqn")).replace(**changes)
    per_block = 8
    steps = blocks * per_block * base.num_envs * base.rollout_length * uavs
    return base.replace(
        task="fixed",
        rows=rows,
        cols=cols,
        num_uavs=uavs,
        max_uavs=max(base.max_uavs, uavs),
        seeds=seeds,
        total_agent_steps=steps,
        eval_every=per_block,
    )


def flops_per_agent_step(cfg: PQNConfig) -> float:
    """Executed FLOPs of one agent-step (see the module docstring), from the MLP's shapes."""
    d = views.obs_size(cfg.view_spec, cfg.rows, cfg.cols)
    dims = [d] + [cfg.width] * cfg.depth + [NUM_ACTIONS]
    forward = sum(2 * a * b for a, b in zip(dims[:-1], dims[1:], strict=True))
    return forward * (1 + 1 / cfg.rollout_length + 3 * cfg.epochs)


def pqn_throughput(cfg: PQNConfig, repeats: int) -> dict[str, Any]:
    """Agent-steps/s of the pqn learner, median over ``repeats`` timed blocks (``cfg.num_evals``
    must be ``repeats + 1``), and its greedy makespan after the last block."""
    if cfg.num_evals != repeats + 1:
        raise ValueError(f"need {repeats + 1} evaluation blocks, the config has {cfg.num_evals}")
    init, run = pqn.make_stages(cfg)
    keys = jax.random.split(jax.random.key(cfg.seed), cfg.seeds)
    init_all = jax.jit(jax.vmap(init))
    run_all = jax.jit(jax.vmap(run, in_axes=(0, None)))
    t0 = time.perf_counter()
    runner = init_all(keys)
    compiled = run_all.lower(runner, jnp.zeros((1,), jnp.int32)).compile()
    compile_s = time.perf_counter() - t0
    runner, metrics = jax.block_until_ready(compiled(runner, jnp.zeros((1,), jnp.int32)))
    times, played = [], []
    for block in range(1, cfg.num_evals):
        before = int(np.asarray(runner.train.agent_steps).sum())
        t0 = time.perf_counter()
        runner, metrics = jax.block_until_ready(compiled(runner, jnp.asarray([block], jnp.int32)))
        times.append(time.perf_counter() - t0)
        played.append(int(np.asarray(runner.train.agent_steps).sum()) - before)
    rates = [p / t for p, t in zip(played, times, strict=True)]
    finished = np.asarray(metrics.eval.finished)[:, -1, 0]
    spans = np.where(finished, np.asarray(metrics.eval.makespan)[:, -1, 0], np.inf)
    return {
        "case": "coverage_learner",
        "learner": "pqn",
        "map": f"{cfg.rows}x{cfg.cols}",
        "uavs": cfg.num_uavs,
        "seeds": cfg.seeds,
        "mode": "vmap",
        "network": f"{cfg.depth}x{cfg.width}",
        "num_envs": cfg.num_envs,
        "agent_steps": int(sum(played)),
        "agent_steps_per_s": float(np.median(rates)),
        "rates": rates,
        "compile_s": compile_s,
        "run_s": float(sum(times)),
        "times_s": times,
        "repeats": repeats,
        "executed_flops_per_agent_step": flops_per_agent_step(cfg),
        # the median over seeds, unfinished seeds longest; None: not finished (valid JSON)
        "greedy_makespan": _finite(float(np.median(spans))),
        "greedy_finished": int(finished.sum()),
        "agent_steps_per_seed": int(np.asarray(runner.train.agent_steps)[0]),
    }


def _wide_pqn(widths: tuple[int, ...]):
    """rejax 0.1.3's PQN class with the pqn learner's ``widths`` and the correct Q(lambda)
    (``rejax_throughput`` has checked that the ``rejax`` extra imports)."""
    import rejax
    from flax import linen as nn
    from rejax.networks import DiscreteQNetwork, EpsilonGreedyPolicy

    class WidePQN(rejax.PQN):
        """rejax 0.1.3's PQN with the pqn learner's widths and the correct Q(lambda)."""

        @classmethod
        def create_agent(cls, config, env_, env_params):
            config.pop("agent_kwargs", None)
            agent = EpsilonGreedyPolicy(DiscreteQNetwork)(
                hidden_layer_sizes=widths,
                action_dim=env_.action_space(env_params).n,
                activation=lambda x: nn.relu(nn.LayerNorm()(x)),
            )
            return {"agent": agent}

        def calculate_targets(self, trajectories, max_last_q):
            # G_t = r_t + gamma (1 - d_t) [(1 - lambda) max Q(s_{t+1}) + lambda G_{t+1}], where
            # rejax's next_q[t] is Q(s_{t+1}); G_{T-1} bootstraps from max Q(s_T) alone
            next_max = trajectories.next_q.max(axis=-1)

            def back(g_next, t):
                reward, done, q_next = t
                g = reward + self.gamma * (1 - done) * (
                    (1 - self.td_lambda) * q_next + self.td_lambda * g_next
                )
                return g, g

            _, targets = jax.lax.scan(
                back,
                max_last_q,
                (trajectories.reward, trajectories.done, next_max),
                reverse=True,
            )
            return targets

    return WidePQN


def _rejax_algo(algo_class, cfg: PQNConfig, wrapped, params, steps: int):
    """``algo_class`` with the pqn learner's sizes, schedule and optimiser settings."""
    return algo_class.create(
        env=wrapped,
        env_params=params,
        total_timesteps=steps,
        eval_freq=steps,
        skip_initial_evaluation=True,
        num_envs=cfg.num_envs,
        num_steps=cfg.rollout_length,
        num_epochs=cfg.epochs,
        num_minibatches=cfg.minibatches,
        learning_rate=cfg.learning_rate,
        max_grad_norm=cfg.max_grad_norm,
        gamma=cfg.gamma,
        td_lambda=cfg.lam,
        eps_start=cfg.epsilon_start,
        eps_end=cfg.epsilon_end,
        exploration_fraction=cfg.epsilon_decay_fraction,
    )


def rejax_throughput(cfg: PQNConfig) -> dict[str, Any] | None:
    """rejax's PQN on ``cfg``'s single-UAV task for the same env steps as ``cfg``, one seed;
    None without the ``rejax`` extra."""
    try:
        import rejax  # noqa: F401
        from flax import linen  # noqa: F401
        from rejax.networks import DiscreteQNetwork, EpsilonGreedyPolicy  # noqa: F401

        from jaxswarm.integrations.gymnax import CoverageEnv
    except ImportError:
        return None
    if cfg.num_uavs != 1:
        raise ValueError("the rejax comparison is single-UAV: its PQN acts for one agent")
    budget = math.ceil(cfg.task_spec.budget_factor * (cfg.rows * cfg.cols - 1))
    task = env.square_params(cfg.rows, cfg.cols, 1, budget)
    wrapped = CoverageEnv(task, observation="centred", reward="shaped", view=cfg.view_spec)
    params = wrapped.default_params.replace(new_cell=cfg.new_cell_reward, step_cost=cfg.step_cost)
    widths = (cfg.width,) * cfg.depth
    wide_pqn = _wide_pqn(widths)
    steps = cfg.num_updates * cfg.num_envs * cfg.rollout_length
    algo = _rejax_algo(wide_pqn, cfg, wrapped, params, steps)
    t0 = time.perf_counter()
    train = jax.jit(algo.train).lower(jax.random.key(cfg.seed)).compile()
    compile_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    state, _ = jax.block_until_ready(train(jax.random.key(cfg.seed)))
    run_s = time.perf_counter() - t0
    makespan, finished = _greedy(wrapped, params, algo, state.q_ts.params, budget)
    return {
        "case": "coverage_learner",
        "learner": "rejax-pqn (widths and Q(lambda) fixed)",
        "map": f"{cfg.rows}x{cfg.cols}",
        "uavs": 1,
        "seeds": 1,
        "mode": "jit",
        "network": f"{cfg.depth}x{cfg.width}",
        "num_envs": cfg.num_envs,
        "agent_steps": steps,
        "agent_steps_per_s": steps / run_s,
        "compile_s": compile_s,
        "run_s": run_s,
        "times_s": [run_s],
        "repeats": 1,
        "executed_flops_per_agent_step": flops_per_agent_step(cfg),
        "greedy_makespan": float(makespan) if finished else None,
        "greedy_finished": int(finished),
        "agent_steps_per_seed": steps,
    }


def _finite(value: float) -> float | None:
    return value if math.isfinite(value) else None


def _greedy(wrapped, params, algo, q_params, budget: int) -> tuple[int, bool]:
    """One greedy episode (argmax Q, no exploration) of rejax's network on the wrapper."""

    @jax.jit
    def play():
        obs, state = wrapped.reset_env(jax.random.key(0), params)

        def body(carry, _):
            obs, state, done, steps = carry
            action = jnp.argmax(algo.agent.apply(q_params, obs[None])[0])
            obs2, state2, _, now_done, info = wrapped.step_env(
                jax.random.key(0), state, action, params
            )
            keep = lambda a, b: jnp.where(done, a, b)  # noqa: E731
            carry = (
                keep(obs, obs2),
                jax.tree.map(keep, state, state2),
                done | now_done,
                steps + (~done).astype(jnp.int32),
            )
            return carry, info["covered"] & ~done

        init = (obs, state, jnp.zeros((), bool), jnp.zeros((), jnp.int32))
        (_, _, _, steps), covered = jax.lax.scan(body, init, None, length=budget)
        return steps, jnp.any(covered)

    steps, covered = play()
    return int(steps), bool(covered)
