"""The package layout of docs/architecture.md, checked on the import lines of every module.

The jitted core imports no host library and nothing above it; host tools never import the CLI;
the statistics modules that the runtime uses import nothing that reads or writes files. A module
that breaks a rule fails here with its name and the offending import.
"""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest

from tests.conftest import subprocess_env

PACKAGE = Path(__file__).resolve().parent.parent / "jaxswarm"
JITTED = ("jaxswarm.env", "jaxswarm.agents")  # the pure-JAX core: jitted and vmapped
HOST_LIBRARIES = {"shapely", "pyproj", "matplotlib", "tqdm", "scipy", "argparse", "csv", "os"}

# module prefix -> jaxswarm modules it may import (prefix match); None: anything in jaxswarm.
# The layers run one way: core (pure JAX) <- store (run folders) <- analysis (NumPy, SciPy,
# matplotlib) and evaluate (jitted baselines, judging) <- runtime (the one runner) <- cli.
MAY_IMPORT = {
    "jaxswarm.config": ("jaxswarm.agents.paper.config",),
    "jaxswarm.pqn_config": ("jaxswarm.config", "jaxswarm.agents", "jaxswarm.env"),
    # the configs' dataclasses live in the core; their TOML loading (config, pqn_config) above it
    # pure JAX: the environment imports only itself; the learners the environment and kernels
    "jaxswarm.env": ("jaxswarm.env",),
    "jaxswarm.agents": ("jaxswarm.agents", "jaxswarm.env", "jaxswarm.kernels"),
    # the C++ FFI kernels and their build on first use: below the core, importing nothing
    "jaxswarm.kernels": (),
    "jaxswarm.geo": ("jaxswarm.geo",),
    "jaxswarm.classic": ("jaxswarm.classic", "jaxswarm.env.actions"),
    "jaxswarm.store": (
        "jaxswarm.store",
        "jaxswarm.agents",
        "jaxswarm.env",
        "jaxswarm.config",
        "jaxswarm.pqn_config",
    ),
    "jaxswarm.analysis": (
        "jaxswarm.analysis",
        "jaxswarm.store",
        "jaxswarm.classic",
        "jaxswarm.geo",
        "jaxswarm.config",
    ),
    "jaxswarm.evaluate": (
        "jaxswarm.evaluate",
        "jaxswarm.analysis",
        "jaxswarm.store",
        "jaxswarm.classic",
        "jaxswarm.agents",
        "jaxswarm.env",
        "jaxswarm.config",
        "jaxswarm.pqn_config",
    ),
    "jaxswarm.runtime": (
        "jaxswarm.runtime",
        "jaxswarm.evaluate",
        "jaxswarm.analysis",
        "jaxswarm.store",
        "jaxswarm.kernels",
        "jaxswarm.agents",
        "jaxswarm.env",
        "jaxswarm.geo",
        "jaxswarm.classic",
        "jaxswarm.config",
        "jaxswarm.pqn_config",
        "jaxswarm.__init__",
    ),
    "jaxswarm.bench": (
        "jaxswarm.bench",
        "jaxswarm.agents",
        "jaxswarm.env",
        "jaxswarm.config",
        "jaxswarm.pqn_config",
        "jaxswarm.runtime",
        "jaxswarm.store",
        "jaxswarm.evaluate",
        "jaxswarm.integrations",
    ),
    "jaxswarm.integrations": ("jaxswarm.env",),
    "jaxswarm.cli": None,
}
# what analysis and the run-folder reader may never load, even through another module
NOT_IN_ANALYSIS = ("jax", "jaxlib", "flax", "optax", "jaxswarm.runtime", "jaxswarm.evaluate")


def _modules() -> list[tuple[str, Path]]:
    found = []
    for path in sorted(PACKAGE.rglob("*.py")):
        parts = path.relative_to(PACKAGE.parent).with_suffix("").parts
        found.append((".".join(parts).removesuffix(".__init__"), path))
    return found


def _imports(path: Path) -> list[str]:
    names = []
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            names += [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            if node.module == "jaxswarm":  # from jaxswarm import x -> jaxswarm.x
                names += [f"jaxswarm.{alias.name}" for alias in node.names]
            else:
                names.append(node.module)
    return names


def _rule(module: str) -> tuple[str, ...] | None:
    best = max((p for p in MAY_IMPORT if module == p or module.startswith(p + ".")), key=len)
    return MAY_IMPORT[best]


@pytest.mark.parametrize("module, path", _modules(), ids=[m for m, _ in _modules()])
def test_imports_follow_the_layout(module, path):
    if module == "jaxswarm":
        return
    allowed = _rule(module)
    for name in _imports(path):
        if not name.startswith("jaxswarm") or allowed is None:
            continue
        if name == "jaxswarm.__version__" or name.startswith(("jaxswarm.__", module)):
            continue
        ok = any(name == a or name.startswith(a + ".") for a in allowed)
        assert ok, f"{module} imports {name}; docs/architecture.md allows {allowed}"


@pytest.mark.parametrize(
    "module, path",
    [(m, p) for m, p in _modules() if m.startswith(JITTED)],
    ids=[m for m, _ in _modules() if m.startswith(JITTED)],
)
def test_core_imports_no_host_library(module, path):
    host = {name for name in _imports(path) if name.split(".")[0] in HOST_LIBRARIES}
    assert not host, f"{module} (jitted core) imports host-only {sorted(host)}"


@pytest.mark.parametrize(
    "module, path",
    [(m, p) for m, p in _modules() if m.startswith("jaxswarm.geo")],
    ids=[m for m, _ in _modules() if m.startswith("jaxswarm.geo")],
)
def test_geo_draws_nothing(module, path):
    # the swarm picture is analysis.render's; the CLI passes it to export_plans
    assert "matplotlib" not in {n.split(".")[0] for n in _imports(path)}, module


def test_rules_cover_every_subpackage():
    packages = {p.name for p in PACKAGE.iterdir() if (p / "__init__.py").is_file()}
    covered = {prefix.split(".")[1] for prefix in MAY_IMPORT}
    assert packages - {"data"} <= covered
    # and the rules are not vacuous: the core really does import the environment
    assert any(n.startswith("jaxswarm.env") for n in _imports(PACKAGE / "agents/paper/train.py"))


def test_analysis_and_the_run_folder_reader_load_no_jax():
    """analysis/ is NumPy, SciPy and matplotlib; reading a run folder needs no JAX either: a
    fresh interpreter imports them all and then holds none of ``NOT_IN_ANALYSIS``."""
    modules = [m for m, _ in _modules() if m.startswith("jaxswarm.analysis")]
    modules += ["jaxswarm.store.runs", "jaxswarm.classic.planner", "jaxswarm.geo.field"]
    code = (
        f"import importlib, sys\nfor m in {modules!r}: importlib.import_module(m)\n"
        f"print(sorted(n for n in sys.modules if n.split('.')[0] in {NOT_IN_ANALYSIS!r} "
        f"or n.startswith({NOT_IN_ANALYSIS!r}[4:])))"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, env=subprocess_env()
    )
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "[]", f"analysis loads {out.stdout.strip()}"
