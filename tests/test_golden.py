"""Golden runs: a refactor of the learner or the loop must not change a single bit.

The pins are the sha256 of every ``EpisodeMetrics`` leaf (field order, raw bytes) and of the
final networks (``flax.serialization.to_bytes``) of tiny vmapped runs with jax 0.10.2 on x86-64.
They were first recorded from the code before the hyperparameters became leaves (commit 46c0786)
and re-recorded once, on purpose, when the presets' behaviour changed (the as-coded position
and third channels, the early end of a covering step, terminal flags of a step that covers the
map, the paper's printed constants). The refactor of that change was checked against the old
pins first: with the old terminal rule put back, the paper pin was unchanged.

The networks' last bits depend on the CPU: XLA's CPU code and the matmul's blocking follow the
processor's vector extension. On an AMD EPYC with AVX2 the metrics (every action, reward and
count) are the Intel Xeon's bit for bit, but the trained weights differ in rounding; an AMD
EPYC with AVX-512 (the same model name in a VM) gives the Intel Xeon's weights bit for bit. So
the network pins are kept per vector extension (``runtime.devices.vector_isa``), each recorded
from the commit that recorded the first ones (bc7aba0, which has the same learner; the AVX-512
EPYC's agree with the Xeon's recorded there), never from the code under test. On a CPU with no
pin the networks are checked against a fingerprint instead (per leaf: the sum, the sum of
magnitudes, the sum of squares; recorded on the AMD EPYC), to a relative 1e-4 of the leaf's
magnitude. Measured on the AMD EPYC: other XLA options (a stand-in for another CPU's rounding)
move the fingerprint by up to 8e-6, a 1% larger learning rate by 1e-2 to 3e-2, and gamma 1e-3
lower by 6e-5 (per-uav) and 3e-6 (global), which only the bit pins and the metrics catch. So
the fallback is a weaker check than the pins: it catches a changed algorithm, not every changed
bit.
"""

from __future__ import annotations

import hashlib
import re

import jax
import numpy as np
import pytest
from flax import serialization

from jaxswarm.agents.paper.train import make_train, square_params_of
from jaxswarm.config import TrainConfig, load_config, preset_path
from jaxswarm.kernels import build
from jaxswarm.runtime.devices import cpu_model, vector_isa
from tests.xla_options import FAST_COMPILE

# 4x5, 2 UAVs, 2 seeds of 2 episodes of at most 40 steps; the fit as XLA kernels (the pins
# predate the default "auto", which runs the fit kernel: its own pins are KERNEL below)
BASE = TrainConfig(rows=4, cols=5, num_uavs=2, episodes=2, seeds=2, max_steps=40, forward="folded")
PINS = {  # (preset, controller): metrics sha256[:16], the same on every CPU pinned so far
    ("paper", "global"): "3fae0097af7fb65e",
    ("original-code", "per-uav"): "e81d55c110008ae6",
    ("original-code", "global"): "b4aaf646e8612274",  # a new net each episode
}
NETS = {  # vector extension: (preset, controller): networks sha256[:16]
    "avx512": {  # recorded on an "Intel(R) Xeon(R) Processor"; an AVX-512 "AMD EPYC" agrees
        ("paper", "global"): "116b46a84c78a279",
        ("original-code", "per-uav"): "aa7c0486f2f7e8c0",
        ("original-code", "global"): "8a8cb4fb61bd1f91",
    },
    "avx2": {  # recorded on an "AMD EPYC" (Zen 3)
        ("paper", "global"): "3aeb79279d80c396",
        ("original-code", "per-uav"): "059bf681cd15fc26",
        ("original-code", "global"): "8a8cb4fb61bd1f91",
    },
}
FINGERPRINTS = {  # per leaf of the networks (jax.tree.leaves order): sum, sum |w|, sum w^2
    ("original-code", "global"): (
        (0.0, 0.0, 0.0),
        (-11.244942197609817, 1625.9578730935782, 176.02979470533108),
        (0.0, 0.0, 0.0),
        (-4.552720814885106, 126.008638068859, 15.739870288378741),
    ),
    ("original-code", "per-uav"): (
        (-0.1547249073664716, 30.609181642914336, 1.7637842589591037),
        (28.298202262674295, 3456.376204119719, 414.81399858827785),
        (-0.30149351339787245, 0.8222416006028652, 0.05247295670866198),
        (-3.4247039505607972, 344.42828119868864, 61.044142014699275),
    ),
    ("paper", "global"): (
        (-0.14016357602667995, 3.6976472600072157, 0.05887621847315074),
        (-1.2437736924912315, 1847.9586604869692, 246.70893408023267),
        (-0.03572199493646622, 0.2574148550629616, 0.013328117852786411),
        (2.152201064978726, 176.14723792858422, 32.2559233225534),
    ),
}
TOLERANCE = 1e-4  # of a leaf's sum of magnitudes (its sum of squares: of itself)
# forward = "kernel" (what "auto", the default, runs where a compiler is): (CPU model, the
# compiler's -march=native target and whether it turns on AVX-512): (preset, controller):
# (metrics, networks) sha256[:16]. The kernel is built with -march=native, so its bits are
# pinned per build target, metrics too. GCC 12 names a Zen 4 "znver3" but enables AVX-512 there,
# and the networks differ, hence the second part. Recorded from the kernel's introduction
# (7d24850): the AVX2 pins on 2026-12-22, the AVX-512 ones on 2026-12-24; the same with and
# without FAST_COMPILE (XLA's options do not reach the kernel's arithmetic).
KERNEL = {
    ("AMD EPYC", "znver3+avx512"): {
        ("paper", "global"): ("3fae0097af7fb65e", "66ca70b2dae70451"),
        ("original-code", "per-uav"): ("3172303786b2a0df", "ebcd042e0669e71c"),
        ("original-code", "global"): ("70cc625b13a1bb2e", "8a8cb4fb61bd1f91"),
    },
    ("AMD EPYC", "znver3"): {
        ("paper", "global"): ("3fae0097af7fb65e", "5ff3a579af2f55ed"),
        ("original-code", "per-uav"): ("3172303786b2a0df", "0ca83bfc36e89ec8"),
        ("original-code", "global"): ("70cc625b13a1bb2e", "8a8cb4fb61bd1f91"),
    },
}


def native_target() -> str:
    """What ``-march=native`` means to the C++ compiler here: GCC's name (e.g. ``znver3``),
    with ``+avx512`` where it turns AVX-512 on."""
    try:
        out = build.native_target(build.compiler())
    except (OSError, build.KernelBuildError):
        return "unknown"
    found = re.search(r"^\s+-march=\s+(\S+)", out, re.M)
    if not found:
        return "unknown"
    avx512 = re.search(r"^\s+-mavx512f\s+\[enabled\]", out, re.M)
    return found.group(1) + ("+avx512" if avx512 else "")


def digest(tree) -> str:
    h = hashlib.sha256()
    for leaf in jax.tree.leaves(tree):
        h.update(np.asarray(leaf).tobytes())
    return h.hexdigest()[:16]


def fingerprint(net) -> list[tuple[float, float, float]]:
    leaves = [np.asarray(leaf, np.float64) for leaf in jax.tree.leaves(net)]
    return [(x.sum(), np.abs(x).sum(), (x * x).sum()) for x in leaves]


def fingerprint_mismatch(net, expected) -> str | None:
    """Why ``net`` does not match the fingerprint ``expected`` within ``TOLERANCE``, or None."""
    for i, (got, want) in enumerate(zip(fingerprint(net), expected, strict=True)):
        scale = max(want[1], 1e-12)
        if abs(got[0] - want[0]) > TOLERANCE * scale:
            return f"leaf {i}: sum {got[0]} against {want[0]}"
        if not np.allclose(got[1:], want[1:], rtol=TOLERANCE, atol=1e-12):
            return f"leaf {i}: magnitudes {got[1:]} against {want[1:]}"
    return None


@pytest.mark.parametrize("preset, controller", sorted(PINS))
def test_golden_run_is_bit_identical(preset, controller):
    cfg = load_config(preset_path(preset), BASE.replace(controller=controller))
    train = jax.jit(jax.vmap(make_train(cfg, square_params_of(cfg))), compiler_options=FAST_COMPILE)
    state, metrics = train(jax.random.split(jax.random.key(0), cfg.seeds))
    assert digest(metrics) == PINS[preset, controller], (
        f"{preset} {controller}: the episodes changed (jax {jax.__version__}; see the docstring)"
    )
    machine = f"{cpu_model()} ({vector_isa()})"
    pins = NETS.get(vector_isa())
    if pins is None:  # a CPU with no bit pin: the fingerprint (see the docstring)
        problem = fingerprint_mismatch(state.net, FINGERPRINTS[preset, controller])
        assert problem is None, f"{preset} {controller} on {machine}: {problem}"
        return
    nets = hashlib.sha256(serialization.to_bytes(state.net)).hexdigest()[:16]
    assert nets == pins[preset, controller], (
        f"{preset} {controller}: the networks changed on {machine} (see the docstring)"
    )


@pytest.mark.parametrize("preset, controller", sorted(PINS))
def test_golden_run_of_the_fit_kernel_is_bit_identical_on_a_pinned_cpu(preset, controller):
    machine = (cpu_model(), native_target())
    pins = KERNEL.get(machine)
    if pins is None:
        pytest.skip(f"no fit-kernel pin for {machine} (its bits follow the build target)")
    base = BASE.replace(controller=controller, forward="kernel")
    cfg = load_config(preset_path(preset), base)
    train = jax.jit(jax.vmap(make_train(cfg, square_params_of(cfg))), compiler_options=FAST_COMPILE)
    state, metrics = train(jax.random.split(jax.random.key(0), cfg.seeds))
    nets = hashlib.sha256(serialization.to_bytes(state.net)).hexdigest()[:16]
    assert (digest(metrics), nets) == pins[preset, controller], (
        f"{preset} {controller}: the fit kernel's run changed on {cpu_model()}"
    )


def test_the_fingerprint_fallback_catches_a_changed_learning_rate():
    """The check a CPU without a bit pin gets: it passes for the pinned learner, and fails for
    one with a 1% larger learning rate (see the docstring for what it cannot see)."""
    cfg = load_config(preset_path("paper"), BASE)
    for rate, ok in ((cfg.learning_rate, True), (cfg.learning_rate * 1.01, False)):
        run = make_train(cfg.replace(learning_rate=rate), square_params_of(cfg))
        train = jax.jit(jax.vmap(run), compiler_options=FAST_COMPILE)
        state, _ = train(jax.random.split(jax.random.key(0), cfg.seeds))
        problem = fingerprint_mismatch(state.net, FINGERPRINTS["paper", "global"])
        assert (problem is None) is ok, (rate, problem)
