"""Cheaper XLA compilation for tests that compile the training loop (CI has 2 cores and
compiling is their main cost): no LLVM optimisation and the classic fusion emitters. The
programs compute the same values."""

import jax


def _supported(options: dict) -> dict:
    """The XLA options this jaxlib accepts (an unknown option is an error at compile time)."""
    kept = {}
    for name, value in options.items():
        try:
            jax.jit(lambda x: x + 1, compiler_options={name: value}).lower(1.0).compile()
        except Exception:  # an older or newer XLA without this option
            continue
        kept[name] = value
    return kept


FAST_COMPILE = _supported(
    {
        "xla_backend_optimization_level": 0,
        "xla_llvm_disable_expensive_passes": True,
        "xla_cpu_use_fusion_emitters": False,
    }
)
