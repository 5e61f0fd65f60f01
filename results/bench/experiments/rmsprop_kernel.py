"""The W1 RMSprop pass alone, four ways, timed in turn in one process (issue 15).

The profile of `profile_step.py` (made under load 7-9) put half the learner's kernel time in
the fused `multiply_add` pass: RMSprop on W1 (243 x 167) with the fold's rank-4 gradient
`G W2^T` formed inside it, at about 5 ns per parameter. This times that pass on its own, 2,000
updates in one `fori_loop` per call (no dispatch overhead), against the same update with W2
transposed first, with the gradient formed by a matmul, and a plain elementwise pass:

    taskset -c 1 python results/bench/experiments/rmsprop_kernel.py
"""

import statistics
import time

import jax
import jax.numpy as jnp

OBS, HIDDEN, ACTIONS = 243, 167, 4  # 9x9 with 3 input maps, the paper's hidden width
RHO, LR, EPS = 0.9, 1e-3, 1e-7
UPDATES = 2_000


def rmsprop(w1, nu, grad):
    nu = RHO * nu + (1 - RHO) * grad * grad
    return w1 - LR * grad / (jnp.sqrt(nu) + EPS), nu


def fused(w1, nu, g, w2):  # network.fold's backward: four broadcast multiply-adds
    return rmsprop(w1, nu, sum(g[:, a, None] * w2[None, :, a] for a in range(ACTIONS)))


def transposed(w1, nu, g, w2):  # W2^T materialised first: contiguous reads in the loop
    w2t = jax.lax.optimization_barrier(w2.T)
    return rmsprop(w1, nu, sum(g[:, a, None] * w2t[None, a, :] for a in range(ACTIONS)))


def matmul(w1, nu, g, w2):  # the gradient materialised by a matmul, then elementwise
    return rmsprop(w1, nu, jax.lax.optimization_barrier(g @ w2.T))


def plain(w1, nu, g, w2):  # elementwise only (a full-size gradient given)
    del g, w2
    return rmsprop(w1, nu, nu * 1e-3)


def main(repeats: int = 7) -> None:
    k = jax.random.split(jax.random.key(0), 4)
    w1 = jax.random.normal(k[0], (OBS, HIDDEN))
    nu = jnp.abs(jax.random.normal(k[1], (OBS, HIDDEN)))
    g = jax.random.normal(k[2], (OBS, ACTIONS)) * 1e-3
    w2 = jax.random.normal(k[3], (HIDDEN, ACTIONS))

    def looped(update):
        def body(i, carry):
            return update(*carry, g * (1 + i * 1e-6), w2)

        return jax.jit(lambda w1, nu: jax.lax.fori_loop(0, UPDATES, body, (w1, nu)))

    variants = {f.__name__: looped(f) for f in (fused, transposed, matmul, plain)}
    for f in variants.values():
        jax.block_until_ready(f(w1, nu))
    times = {name: [] for name in variants}
    for _ in range(repeats):
        for name, f in variants.items():
            t0 = time.perf_counter()
            jax.block_until_ready(f(w1, nu))
            times[name].append(time.perf_counter() - t0)
    for name, t in times.items():
        per = statistics.median(t) / UPDATES
        per_param = per / (OBS * HIDDEN) * 1e9
        print(f"{name:11s} {per * 1e6:7.2f} us per update, {per_param:5.2f} ns/param")
    a, b = jax.jit(fused)(w1, nu, g, w2), jax.jit(transposed)(w1, nu, g, w2)
    print("fused == transposed (bits):", bool(jnp.all(a[0] == b[0]) & jnp.all(a[1] == b[1])))


if __name__ == "__main__":
    main()
