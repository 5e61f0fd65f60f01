"""``forward = "kernel"``: the fit as one C++ FFI kernel (``jaxswarm/kernels/paper_fit.cc``).

It must compute ``paper.fit`` with ``forward = "folded"`` to float32 rounding (the summation
orders differ), on every switch the kernel reads, give the same bits jitted and not, batched
(vmap) and one by one, call after call; and refuse what it does not compute with one line.
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
import tomllib

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxswarm.agents.paper import fit_kernel, train
from jaxswarm.agents.paper.paper import fit, make_optimizer
from jaxswarm.config import ConfigError, TrainConfig, load_config
from jaxswarm.kernels import build
from jaxswarm.runtime.devices import map_blocks
from jaxswarm.store.runs import config_to_toml
from tests.conftest import assert_trees_equal, assert_weights_agree, tree_leaves
from tests.test_learner import random_memory, random_params

OBS_DIM = 3 * 4 * 5  # a 4x5 map, three channels
fit_jit = jax.jit(fit, static_argnames="cfg")


def setup(cfg: TrainConfig, pushes: int, seed: int = 3):
    params = random_params(jax.random.key(seed), OBS_DIM, cfg.hidden, cfg.head)
    memory = random_memory(seed, cfg.memory_size, pushes, OBS_DIM)
    return params, make_optimizer(cfg).init(params), memory


def leaves_equal(a, b) -> bool:
    """Bit-identical trees (``assert_trees_equal`` for the positive checks, with messages)."""
    return all(np.array_equal(x, y) for x, y in zip(tree_leaves(a), tree_leaves(b), strict=True))


SWITCHES = [
    {},
    {"head": "linear"},
    {"target": "argmax", "terminal_targets": False},
    {"train_third_channel": "zeros"},
    {"ego_channel": True, "train_third_channel": "zeros", "epochs": 3},
]


@pytest.mark.parametrize("pushes", [7, 12, 30])  # a part-filled, a just-full, a wrapped memory
@pytest.mark.parametrize("switches", SWITCHES, ids=lambda s: ",".join(s) or "defaults")
def test_kernel_fit_is_the_folded_fit_to_float32_rounding(switches, pushes):
    cfg = TrainConfig(memory_size=12, hidden=23, forward="folded", **switches)  # the XLA fit
    obs_dim = cfg.num_channels * 20
    params = random_params(jax.random.key(pushes), obs_dim, cfg.hidden, cfg.head)
    memory = random_memory(pushes, cfg.memory_size, pushes, obs_dim)
    state = make_optimizer(cfg).init(params)
    want_net, want_state, want_loss = fit_jit(params, state, memory, jax.random.key(0), cfg)
    kernel = cfg.replace(forward="kernel")
    net, opt_state, loss = fit_jit(params, state, memory, jax.random.key(0), kernel)
    np.testing.assert_allclose(loss, want_loss, rtol=2e-5)
    step = cfg.learning_rate / np.sqrt(1 - cfg.rms_decay)  # one RMSprop step
    assert_weights_agree(net, want_net, atol=5e-5, step=2 * cfg.epochs * step * 1.01)
    # the moments: relative agreement (they are squares of gradients of every size)
    for got, want in zip(jax.tree.leaves(opt_state), jax.tree.leaves(want_state), strict=True):
        np.testing.assert_allclose(got, want, rtol=1e-3, atol=1e-12)
    moved = jax.tree.map(lambda a, b: float(jnp.max(jnp.abs(a - b))), want_net, params)
    assert max(jax.tree.leaves(moved)) > 1e-3  # the fit moved the weights: a real comparison
    assert jax.tree.structure(net) == jax.tree.structure(want_net)
    assert jax.tree.structure(opt_state) == jax.tree.structure(want_state)


def test_kernel_fit_leaves_rows_of_unset_inputs_and_decays_their_moment():
    """An input no sample sets has a zero gradient row: the kernel skips its sqrt and divide,
    and must give exactly what the update gives (the weights stay, the moment times rho)."""
    cfg = TrainConfig(memory_size=12, hidden=23, forward="kernel")
    params, state, memory = setup(cfg, 12)
    memory = memory.replace(obs=memory.obs.at[:, 5].set(False))
    nu = jax.tree.map(lambda x: x + 0.25, state[0].nu)  # a non-zero moment, to see it decay
    state = (state[0]._replace(nu=nu), *state[1:])
    net, new_state, _ = fit_jit(params, state, memory, jax.random.key(0), cfg)
    w1 = params["params"]["hidden"]["kernel"]
    np.testing.assert_array_equal(net["params"]["hidden"]["kernel"][5], w1[5])
    moment = new_state[0].nu["params"]["hidden"]["kernel"][5]
    decayed = np.float32(0.25)
    for _ in range(cfg.epochs):
        decayed = np.float32(cfg.rms_decay) * decayed
    np.testing.assert_array_equal(moment, np.full_like(moment, decayed))
    assert not np.array_equal(net["params"]["hidden"]["kernel"][6], w1[6])


def test_kernel_fit_jitted_eager_batched_and_repeated_give_the_same_bits():
    cfg = TrainConfig(memory_size=12, hidden=23, forward="kernel")
    cases = [setup(cfg, pushes, seed) for pushes, seed in ((5, 1), (12, 2), (20, 3))]
    key = jax.random.key(0)
    jitted = [fit_jit(p, s, m, key, cfg) for p, s, m in cases]
    eager = [fit(p, s, m, key, cfg) for p, s, m in cases]
    again = [fit_jit(p, s, m, key, cfg) for p, s, m in cases]
    stacked = jax.tree.map(lambda *xs: jnp.stack(xs), *cases)
    batched = jax.jit(jax.vmap(lambda p, s, m: fit(p, s, m, key, cfg)))(*stacked)
    for i, one in enumerate(jitted):
        assert_trees_equal(one, eager[i])
        assert_trees_equal(one, again[i])
        assert_trees_equal(one, jax.tree.map(lambda x, i=i: x[i], batched))
    assert not leaves_equal(jitted[0][0], jitted[1][0])  # different memories, different fits


@pytest.mark.parametrize("controller", ["global", "per-uav"])
def test_training_with_the_kernel_is_deterministic_and_learns(controller):
    """A whole training on a non-square map: same seed identical, another seed differs, and the
    networks moved (the kernel's outputs feed the next step)."""
    cfg = TrainConfig(
        rows=3,
        cols=5,
        num_uavs=2,
        episodes=2,
        max_steps=12,
        seeds=1,
        controller=controller,
        forward="kernel",
    )
    task = train.square_params_of(cfg)
    run = jax.jit(train.make_train(cfg, task))
    (one, _), (same, _), (other, _) = (run(jax.random.key(s)) for s in (0, 0, 1))
    assert_trees_equal(one, same)
    assert not leaves_equal(one.net, other.net)
    start = train.make_stages(cfg, task)[0](jax.random.key(0)).net
    assert not leaves_equal(one.net, start)
    assert all(np.isfinite(np.asarray(x)).all() for x in jax.tree.leaves(one.net))


def test_kernel_config_refuses_a_memory_larger_than_a_batch():
    with pytest.raises(ConfigError, match="memory_size .* <= batch_size"):
        TrainConfig(forward="kernel", memory_size=64, batch_size=32)
    TrainConfig(forward="folded", memory_size=64, batch_size=32)  # the XLA fit batches it


def test_cli_refuses_the_kernel_with_a_large_memory_in_one_line(tmp_path, capsys):
    from jaxswarm.cli.train import train_main

    argv = ["--map", "3x3", "--uavs", "1", "--seeds", "1", "--episodes", "1", "--quiet"]
    argv += ["--set", "forward=kernel", "--set", "memory_size=99", "--out", str(tmp_path / "r")]
    assert train_main(argv) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err
    assert "memory_size (99) <= batch_size (63)" in err


def test_build_without_a_compiler_is_one_line_naming_what_to_do(monkeypatch, tmp_path):
    monkeypatch.setenv("JAXSWARM_CACHE_DIR", str(tmp_path))
    monkeypatch.setenv("CXX", "no-such-compiler-jaxswarm")
    with pytest.raises(build.KernelBuildError, match="no-such-compiler-jaxswarm.*folded") as err:
        build.library_path("paper_fit")
    assert "\n" not in str(err.value)


def test_build_is_cached_per_source_and_rebuilt_when_it_changes(monkeypatch, tmp_path):
    monkeypatch.setenv("JAXSWARM_CACHE_DIR", str(tmp_path))
    first = build.library_path("paper_fit")
    assert first.parent == tmp_path / "kernels" and first.stat().st_size > 0
    stamp = first.stat().st_mtime_ns
    assert build.library_path("paper_fit") == first and first.stat().st_mtime_ns == stamp
    source = tmp_path / "paper_fit.cc"
    source.write_text(build.SOURCES.joinpath("paper_fit.cc").read_text() + "\n// changed\n")
    monkeypatch.setattr(build, "SOURCES", tmp_path)
    assert build.library_path("paper_fit") != first
    assert not list((tmp_path / "kernels").glob(".*"))  # no temporary file left behind


def test_a_build_is_keyed_by_what_march_native_means_on_this_cpu(monkeypatch):
    """Hosts sharing a cache folder under one model name (a Zen 3 and a Zen 4 "AMD EPYC") must
    not load each other's build: -march=native gives them other instructions."""
    cxx, source = build.compiler(), build.SOURCES / "paper_fit.cc"
    here = build.build_key(source, cxx)
    assert build.build_key(source, cxx) == here
    assert "-march=" in build.native_target(cxx) or "__x86_64__" in build.native_target(cxx)
    monkeypatch.setattr(build, "native_target", lambda _: "  -mavx512f  [disabled]")
    assert build.build_key(source, cxx) != here


def test_kernel_trainings_are_bit_identical_across_seed_block_widths():
    """The kernel loops over the batch XLA hands it, one network at a time, so vmapping seeds
    in blocks of 1, 2 or 4 plays every seed with the same bits (the XLA fit does not: its
    batched matmuls round differently)."""
    cfg = TrainConfig(
        rows=4, cols=3, num_uavs=2, episodes=2, max_steps=10, seeds=4, forward="kernel"
    )
    init, run = train.make_stages(cfg, train.square_params_of(cfg))
    states = jax.jit(jax.vmap(init))(jax.random.split(jax.random.key(0), 4))
    until = jnp.int32(cfg.episodes)

    def blocks(width, vmap_one=True):
        def play(s):
            return map_blocks(lambda x: run(x, until), s, width, vmap_one=vmap_one)

        return jax.jit(play)

    one, two, four = (blocks(w)(states) for w in (1, 2, 4))
    unvmapped = blocks(1, vmap_one=False)(states)  # the runner's block of one with the kernel
    assert_trees_equal(one.net, two.net)
    assert_trees_equal(one.net, four.net)
    assert_trees_equal(one.metrics, four.metrics)
    assert_trees_equal(one.net, unvmapped.net)
    assert_trees_equal(one.opt_state, unvmapped.opt_state)
    assert_trees_equal(one.metrics, unvmapped.metrics)
    assert not leaves_equal(
        one.net["params"]["hidden"]["kernel"][0], one.net["params"]["hidden"]["kernel"][1]
    )


def test_kernel_training_in_chunks_is_the_uninterrupted_training():
    """What a resume does: the state after episode 1 (or after 7 steps) played on to the end
    gives the bits of the run played in one go."""
    cfg = TrainConfig(
        rows=3, cols=4, num_uavs=2, episodes=3, max_steps=9, seeds=1, forward="kernel"
    )
    init, run = train.make_stages(cfg, train.square_params_of(cfg))
    run = jax.jit(run)
    start = init(jax.random.key(5))
    whole = run(start, jnp.int32(3))
    by_episode = run(run(start, jnp.int32(1)), jnp.int32(3))
    by_steps = run(run(start, jnp.int32(3), jnp.int32(7)), jnp.int32(3))
    assert_trees_equal(whole.net, by_episode.net)
    assert_trees_equal(whole.net, by_steps.net)
    assert_trees_equal(whole.metrics, by_steps.metrics)


# ------------------------------------------------------ forward = "auto", the default ---


def test_auto_is_the_default_and_runs_the_kernel_on_a_cpu_with_a_compiler():
    assert TrainConfig().forward == "auto"
    cfg, note = fit_kernel.resolve_forward(TrainConfig(), "cpu")
    assert cfg.forward == "kernel" and note == "forward: kernel (auto: the fit as one C++ kernel)"
    assert cfg.replace(forward="auto") == TrainConfig()  # nothing else changed
    for other in ("kernel", "folded", "plain", "folded-matmul"):  # not "auto": as given
        assert fit_kernel.resolve_forward(TrainConfig(forward=other), "cpu") == (
            TrainConfig(forward=other),
            None,
        )


@pytest.mark.parametrize(
    "changes, platform, reason",
    [
        ({}, "gpu", "runs on CPUs, and this run is on a gpu"),
        ({"memory_size": 99}, "cpu", r"memory_size \(99\) > batch_size \(63\)"),
    ],
)
def test_auto_falls_back_to_the_xla_fit_where_the_kernel_cannot_run(changes, platform, reason):
    cfg, note = fit_kernel.resolve_forward(TrainConfig(**changes), platform)
    assert cfg == TrainConfig(**changes, forward="folded")
    assert re.search(f"^forward: folded \\(auto, without the fit kernel: .*{reason}", note)
    assert "\n" not in note


def test_auto_without_a_compiler_trains_with_the_xla_fit_and_warns_once(monkeypatch):
    """A library caller (``make_train``) on a CPU where the kernel cannot be built gets the
    folded fit, bit for bit, and one warning naming why."""
    monkeypatch.setattr(fit_kernel, "kernel_unavailable", lambda: "no compiler (simulated)")
    fit_kernel._warn_once.cache_clear()
    cfg = TrainConfig(rows=3, cols=4, num_uavs=2, episodes=2, max_steps=9, seeds=1)
    task = train.square_params_of(cfg)
    with pytest.warns(UserWarning, match=r"forward: folded .*no compiler \(simulated\)") as seen:
        auto = jax.jit(train.make_train(cfg, task))(jax.random.key(2))
        jax.jit(train.make_train(cfg, task))(jax.random.key(3))
    assert len([w for w in seen if "forward: folded" in str(w.message)]) == 1
    folded = jax.jit(train.make_train(cfg.replace(forward="folded"), task))(jax.random.key(2))
    assert_trees_equal(auto, folded)
    fit_kernel._warn_once.cache_clear()


def test_auto_with_the_kernel_is_the_kernel_bit_for_bit():
    cfg = TrainConfig(rows=4, cols=3, num_uavs=2, episodes=2, max_steps=9, seeds=1)
    task = train.square_params_of(cfg)
    auto = jax.jit(train.make_train(cfg, task))(jax.random.key(4))
    kernel = jax.jit(train.make_train(cfg.replace(forward="kernel"), task))(jax.random.key(4))
    folded = jax.jit(train.make_train(cfg.replace(forward="folded"), task))(jax.random.key(4))
    assert_trees_equal(auto, kernel)
    assert not leaves_equal(auto[0].net, folded[0].net)  # another rounding: a real check


def test_cli_without_a_compiler_says_so_and_records_the_xla_fit(tmp_path):
    """jaxswarm-train in a fresh process whose $CXX does not exist and whose kernel cache is
    empty: it trains with the folded fit, says why in one line, and config.toml records
    "folded" (a run never records "auto")."""
    env = {**os.environ, "CXX": "no-such-compiler-jaxswarm", "JAXSWARM_CACHE_DIR": str(tmp_path)}
    env["JAXSWARM_XLA_CACHE"] = "0"
    out = tmp_path / "run"
    command = [sys.executable, "-c", "from jaxswarm.cli.train import train_main; "]
    command[-1] += "raise SystemExit(train_main())"
    argv = ["--map", "3x4", "--uavs", "2", "--seeds", "1", "--episodes", "1", "--quiet"]
    done = subprocess.run(
        [*command, *argv, "--out", str(out)], env=env, capture_output=True, text=True, timeout=300
    )
    assert done.returncode == 0, done.stderr
    notes = [line for line in done.stdout.splitlines() if line.startswith("forward:")]
    assert notes == [
        "forward: folded (auto, without the fit kernel: its kernel needs a C++ compiler and "
        "'no-such-compiler-jaxswarm' was not found); the same learner, rounded as XLA rounds it"
    ]
    assert tomllib.loads((out / "config.toml").read_text())["forward"] == "folded"
    assert not list((tmp_path / "kernels").glob("*.so"))


def test_a_run_folder_written_before_forward_existed_replays_the_xla_fit(tmp_path):
    """A run folder's config.toml lacking ``forward`` was written when the fit was XLA's only:
    loading it gives "folded" (a hand-written config lacking it gets the default)."""
    written = tmp_path / "config.toml"
    text = config_to_toml(TrainConfig(rows=4, cols=5))
    written.write_text("\n".join(ln for ln in text.splitlines() if "forward" not in ln) + "\n")
    assert load_config(written) == TrainConfig(rows=4, cols=5, forward="folded")
    mine = tmp_path / "mine.toml"
    mine.write_text("rows = 4\ncols = 5\n")
    assert load_config(mine).forward == "auto"
    now = tmp_path / "now.toml"
    now.write_text(config_to_toml(TrainConfig(rows=4, cols=5, forward="kernel")))
    assert load_config(now).forward == "kernel"


def test_auto_agrees_across_processes_on_the_xla_fit_when_one_cannot_build(monkeypatch):
    """Several processes (a multi-host run): where one of them has no compiler, every one uses
    the XLA fit, so no seed is computed otherwise than process 0 records."""
    from jaxswarm.runtime import training

    monkeypatch.setattr(training.jax, "process_count", lambda: 2)
    gathered = {}

    def allgather(flag):
        gathered["mine"] = int(flag)
        return np.array([int(flag), 0])  # process 1: no kernel

    monkeypatch.setattr(training.multihost_utils, "process_allgather", allgather)
    cfg, note = training.agree_forward(TrainConfig(), "cpu")
    assert gathered["mine"] == 1 and cfg.forward == "folded"
    assert note.startswith("forward: folded (auto: process(es) 1 cannot run the fit kernel")
    monkeypatch.setattr(
        training.multihost_utils, "process_allgather", lambda flag: np.array([1, 1])
    )
    assert training.agree_forward(TrainConfig(), "cpu")[0].forward == "kernel"
    explicit = TrainConfig(forward="kernel")  # only "auto" is negotiated
    assert training.agree_forward(explicit, "cpu") == (explicit, None)
    with pytest.raises(ValueError, match="'kernel' runs on CPUs, and this run is on a gpu"):
        training.agree_forward(explicit, "gpu")
