"""Memory estimate against the real state and XLA's own count, the memory check, seed chunks
identical to one vmapped run, and the non-finite report on a seed with poisoned parameters."""

from __future__ import annotations

import jax
import numpy as np
import pytest

from jaxswarm.agents.paper.train import make_stages, square_params_of
from jaxswarm.config import TrainConfig
from jaxswarm.runtime import devices as dist
from jaxswarm.runtime import guards
from jaxswarm.runtime.learners import paper_stages
from tests.conftest import assert_trees_equal, tree_leaves

TINY = TrainConfig(rows=3, cols=3, num_uavs=1, episodes=2, max_steps=20, seeds=3, epochs=1)


def _bytes(tree) -> int:
    return sum(leaf.nbytes for leaf in tree_leaves(tree))


@pytest.mark.parametrize("controller", ["global", "per-uav"])
def test_state_estimate_is_the_bytes_of_a_real_state(controller):
    cfg = TrainConfig(rows=4, cols=3, num_uavs=2, episodes=3, max_steps=15, seeds=5)
    cfg = cfg.replace(controller=controller, ego_channel=controller == "per-uav")
    params = square_params_of(cfg)
    init, _ = make_stages(cfg, params)
    state = jax.jit(jax.vmap(init))(dist.global_keys(0, cfg.seeds))
    estimate = guards.estimate_run_bytes(cfg, params)
    assert estimate["state"] == _bytes(state)
    fields = {"replay": state.memory, "params": state.net, "optimizer": state.opt_state}
    fields |= {"metrics": state.metrics, "paths": state.paths, "env": state.env_state}
    for part, tree in fields.items():
        assert estimate[part] == _bytes(tree), part
    assert sum(estimate[p] for p in fields) < estimate["state"]  # + hparams, key, counters
    assert estimate["working"] > estimate["state"]  # the output state and the fits
    assert estimate["total"] == estimate["state"] + estimate["working"]
    assert guards.estimate_run_bytes(cfg, params, seeds=1)["state"] * cfg.seeds == _bytes(state)


def test_state_bytes_counts_typed_keys_by_their_data():
    keys = jax.random.split(jax.random.key(0), 3)
    assert guards.state_bytes(keys) == 3 * 2 * 4  # threefry: two uint32 words per key
    assert guards.state_bytes(jax.eval_shape(lambda: keys)) == guards.state_bytes(keys)
    assert guards.state_bytes({"a": np.zeros((2, 3), np.float32), "b": np.zeros(5, bool)}) == 29


@pytest.fixture(scope="module")
def tiny():
    """One compile of the tiny task's plain vmapped run, shared by the tests below."""
    init, run = make_stages(TINY, square_params_of(TINY))
    keys = dist.global_keys(TINY.seed, TINY.seeds)
    vinit = jax.jit(jax.vmap(init))
    vrun = jax.jit(jax.vmap(run, in_axes=(0, None, None)))
    start = vinit(keys)
    final = vrun(start, TINY.episodes, 10_000)
    return init, run, keys, vrun, start, final


@pytest.mark.slow
def test_total_estimate_within_factor_2_of_compiled_memory(tiny):
    _, _, _, vrun, start, _ = tiny
    stats = vrun.lower(start, TINY.episodes, 1).compile().memory_analysis()
    if stats is None:
        pytest.skip("this backend reports no memory analysis")
    compiled = stats.argument_size_in_bytes + stats.output_size_in_bytes
    compiled += stats.temp_size_in_bytes - stats.alias_size_in_bytes
    estimate = guards.estimate_run_bytes(TINY, square_params_of(TINY))["total"]
    assert compiled / 2 <= estimate <= 2 * compiled


def test_check_memory_raises_one_line_with_a_seed_chunk_hint():
    params = square_params_of(TINY)
    per_seed = guards.estimate_run_bytes(TINY, params)["per_seed"]
    big = TINY.replace(seeds=100)
    with pytest.raises(guards.GuardError) as caught:
        guards.check_memory(big, params, available_bytes=int(10.5 * per_seed / 0.7))
    message = str(caught.value)
    assert "\n" not in message and "--seed-chunk 10" in message and "100 seeds" in message
    assert isinstance(caught.value, ValueError)
    ok = guards.check_memory(big, params, available_bytes=10**12)
    assert ok["available"] == 10**12 and ok["total"] > 0
    # the suggested chunk really passes
    guards.check_memory(big, params, available_bytes=int(10.5 * per_seed / 0.7), seed_chunk=10)
    with pytest.raises(guards.GuardError, match="even one seed"):
        guards.check_memory(big, params, available_bytes=per_seed // 10)


def test_available_bytes_reads_this_machine():
    free, source = guards.available_bytes()
    assert free is None or free > 0
    assert source in {"/proc/meminfo MemAvailable", "unknown"} or "memory_stats" in source


def test_seed_chunks_cover_every_seed_once():
    for n in range(1, 12):
        for chunk in (None, 1, 2, 3, 5, 20):
            parts = dist.seed_chunks(n, chunk)
            seen = [i for part in parts for i in range(part.start, part.stop)]
            assert seen == list(range(n))
            assert all(part.stop - part.start <= (chunk or n) for part in parts)
    with pytest.raises(ValueError, match="seed-chunk"):
        dist.seed_chunks(5, 0)


@pytest.mark.slow
def test_seed_chunks_give_the_same_results_as_one_vmapped_run(tiny):
    init, run, keys, _, _, final = tiny
    stages = paper_stages(TINY, square_params_of(TINY))
    runner = dist.SeedRunner(stages, group=2, block=TINY.seeds)
    loop = dist.run_seeds(runner, keys, chunk_steps=9)
    assert loop.group == 2 and loop.chunks >= 2
    assert_trees_equal(final, loop.finished)


@pytest.mark.slow
def test_report_nonfinite_flags_exactly_the_poisoned_seed(tiny):
    _, _, _, vrun, start, final = tiny
    assert guards.report_nonfinite(final.metrics) == []
    kernel = start.net["params"]["hidden"]["kernel"]
    net = {"params": {**start.net["params"], "hidden": {**start.net["params"]["hidden"]}}}
    net["params"]["hidden"]["kernel"] = kernel.at[1, 0, 0].set(np.inf)
    poisoned = vrun(start.replace(net=net), TINY.episodes, 10_000)
    flagged = guards.report_nonfinite(poisoned.metrics)
    assert {seed for seed, _ in flagged} == {1}
    assert (1, 0) in flagged


def test_report_nonfinite_reads_seed_by_episode_flags():
    assert guards.report_nonfinite(np.array([[False, True], [False, False]])) == [(0, 1)]
    assert guards.report_nonfinite(np.array([True, False, True])) == [(0, 0), (0, 2)]
    assert guards.report_nonfinite(np.zeros((3, 4), bool)) == []
