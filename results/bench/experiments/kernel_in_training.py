"""The fit kernel's parts timed inside a real training, not a hot loop (issue 15).

``kernel_parts.cc`` times the kernel on synthetic data, the same fit over and over, so its
caches and branch predictors stay warm. This script times the kernel where it really runs: it
writes a copy of ``jaxswarm/kernels/paper_fit.cc`` with a clock read between the parts of
``fit_one`` into a temporary folder, builds that copy instead of the real one (its own cache
key: the source differs), plays ``profile_step.py``'s work (2 episodes of 100 steps of SEEDS
seeds, 9x9, 3 UAVs, global) in blocks of BLOCK, and prints the wall time per agent-step beside
the kernel's time per fit and per part. The clock reads cost well under a microsecond per fit.

    python results/bench/experiments/kernel_in_training.py [SEEDS BLOCK]   # default 4 1

The copy's arithmetic is the kernel's, so its runs give the kernel's bits.
"""

import sys
import tempfile
import time
from pathlib import Path

from profile_step import compiled_blocks  # this folder: the same work as the profile

from jaxswarm.kernels import build

PARTS = ("inputs to float", "fold", "targets' forwards", "epoch forward", "loss and G = X^T dZ",
         "W1 pass", "next fold", "bias and W2 RMSprop")  # fmt: skip
STATS = """#include <chrono>
#include <cstdio>
using kclock = std::chrono::steady_clock;
static double part_us[8];
static long fits_timed;
static const char* part_name[8] = {NAMES};
struct PrintAtExit {
  ~PrintAtExit() {
    double total = 0;
    for (double t : part_us) total += t;
    std::fprintf(stderr, "kernel: %.1f us per fit over %ld fits\\n", total / fits_timed,
                 fits_timed);
    for (int i = 0; i < 8; ++i)
      std::fprintf(stderr, "  %-22s %6.1f us\\n", part_name[i], part_us[i] / fits_timed);
  }
} print_at_exit;
""".replace("NAMES", ", ".join(f'"{p}"' for p in PARTS))
# (anchor in fit_one, the part that ends there); each anchor must occur once after fit_one
LAPS = (
    ("  fold(net, s, w);\n  // targets", 0),
    ("  std::vector<float>& qn = w.dz;", 1),
    ("  if (prm.zero_channel_of > 0) {  // the fit alone", 2),
    ("    // the masked mean squared error", 3),
    ("    rms_update(net.b1, net.nb1, grad, h, prm, neg_lr);", 4),
    ("    w1_pass(net.w1,", 7),
    ("    // W2 last", 5),
    ("    if (epoch + 1 < prm.epochs) fold(net, s, w);", 7),
    ("  }\n  return loss;\n}", 6),  # the loop's end: after the next fold
)


def instrumented(source: str) -> str:
    head, fit = source.split("float fit_one(", 1)
    fit = "float fit_one(" + fit
    start = "  const int64_t n = s.n, d = s.d, h = s.h;\n"
    clock = (
        "  auto mark = kclock::now();\n"
        "  auto lap = [&](int part) {\n"
        "    auto now = kclock::now();\n"
        "    part_us[part] += std::chrono::duration<double, std::micro>(now - mark).count();\n"
        "    mark = now;\n"
        "  };\n  ++fits_timed;\n"
    )
    assert fit.count(start) == 1
    fit = fit.replace(start, start + clock, 1)
    for anchor, part in LAPS:
        assert fit.count(anchor) == 1, anchor
        fit = fit.replace(anchor, f"  lap({part});\n{anchor}", 1)
    return head.replace("#include <vector>\n", "#include <vector>\n" + STATS, 1) + fit


def main() -> None:
    seeds, block = (int(a) for a in sys.argv[1:3]) if len(sys.argv) > 2 else (4, 1)
    folder = Path(tempfile.mkdtemp(prefix="jaxswarm-kernel-parts-"))
    source = build.SOURCES / build.KERNELS["paper_fit"][0]
    (folder / source.name).write_text(instrumented(source.read_text()))
    build.SOURCES = folder
    cfg, _, call = compiled_blocks(seeds, block, "kernel")  # builds the copy, then plays once
    start = time.perf_counter()
    for _ in range(3):
        call()
    wall = (time.perf_counter() - start) / 3
    agent_steps = seeds * cfg.episodes * cfg.max_steps * cfg.num_uavs
    print(
        f"{seeds} seeds in blocks of {block}: {agent_steps / wall:,.0f} agent-steps/s, "
        f"{1e6 * wall / agent_steps:.1f} us per agent-step (one fit per agent-step; the "
        "kernel's own figures follow at exit, over the warm-up call too)",
        flush=True,
    )


if __name__ == "__main__":
    main()
