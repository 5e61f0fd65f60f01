"""Build, cache and register the project's C++ FFI kernels (host-only code: compiler, files).

A kernel is compiled on first use with the system C++ compiler (``$CXX``, else ``c++``) against
the XLA FFI headers that jaxlib ships (``jax.ffi.include_dir()``), into
``$JAXSWARM_CACHE_DIR/kernels`` (default ``$XDG_CACHE_HOME/jaxswarm/kernels`` or
``~/.cache/jaxswarm/kernels``). The file name holds a hash of the source, the flags, the
compiler's version, what ``-march=native`` means on this CPU and jax's version, so a changed
source, toolchain or CPU builds anew and two builds never share a file. The build is written to
a temporary name and renamed into place, so processes building at once (test workers) cannot
load a half-written library.

The flags are fixed (``-O3 -march=native``, multiply-adds contracted): the kernel's bits depend
on the build machine's vector width, as XLA's own CPU code does, and are the same on every call
and device of one machine.
"""

from __future__ import annotations

import ctypes
import functools
import hashlib
import os
import shutil
import subprocess
import tempfile
import threading
from pathlib import Path

import jax

CACHE_ENV = "JAXSWARM_CACHE_DIR"  # the same variable as runtime.calibrate's cache

SOURCES = Path(__file__).parent
FLAGS = (
    "-O3",
    "-march=native",
    "-ffp-contract=fast",
    "-fno-math-errno",
    "-fopenmp-simd",
    "-std=c++17",
    "-shared",
    "-fPIC",
)
# kernel name -> (source file, exported handler symbol, XLA FFI target name)
KERNELS = {"paper_fit": ("paper_fit.cc", "JaxswarmPaperFit", "jaxswarm_paper_fit")}


class KernelBuildError(ValueError):
    """A kernel could not be built here (no compiler, or it failed): one line, what to do.
    ``reason`` is the cause alone (for ``forward = "auto"``'s note when it falls back)."""

    def __init__(self, reason: str, fix: str) -> None:
        super().__init__(f"forward = 'kernel' cannot run here: {reason}; {fix}")
        self.reason = reason


def cache_root() -> Path:
    """The project's cache folder: ``$JAXSWARM_CACHE_DIR``, else ``$XDG_CACHE_HOME/jaxswarm`` or
    ``~/.cache/jaxswarm`` (kernels, the seed-block calibration, compiled programs)."""
    base = os.environ.get(CACHE_ENV)
    if base:
        return Path(base)
    xdg = os.environ.get("XDG_CACHE_HOME")
    return (Path(xdg) if xdg else Path.home() / ".cache") / "jaxswarm"


def cache_dir() -> Path:
    return cache_root() / "kernels"


def compiler() -> str:
    """The C++ compiler's path; ``KernelBuildError`` if there is none."""
    name = os.environ.get("CXX", "c++")
    path = shutil.which(name)
    if path is None:
        raise KernelBuildError(
            f"its kernel needs a C++ compiler and {name!r} was not found",
            "install one (Debian/Ubuntu: apt install g++) or set $CXX, or use forward = 'folded'",
        )
    return path


def _version(cxx: str) -> str:
    result = subprocess.run([cxx, "--version"], capture_output=True, text=True, check=False)
    return result.stdout.splitlines()[0] if result.stdout else cxx


@functools.cache
def native_target(cxx: str) -> str:
    """What ``-march=native`` turns on for ``cxx`` on this CPU (GCC/Clang's own listing of the
    target options; else the empty string): part of a build's key, so that hosts sharing a
    cache folder never load a kernel built for other instructions (an AVX-512 build on an AVX2
    host dies of an illegal instruction)."""
    command = [cxx, "-march=native", "-Q", "--help=target"]
    result = subprocess.run(command, capture_output=True, text=True, check=False)
    if result.returncode == 0 and result.stdout:
        return result.stdout
    macros = subprocess.run(  # Clang has no -Q: the predefined macros say the same
        [cxx, "-march=native", "-dM", "-E", "-x", "c++", os.devnull],
        capture_output=True,
        text=True,
        check=False,
    )
    return "\n".join(sorted(macros.stdout.splitlines()))


def build_key(source: Path, cxx: str) -> str:
    """The hash naming a build of ``source`` with ``cxx`` here (see the module docstring)."""
    digest = hashlib.sha256(source.read_bytes())
    for part in (" ".join(FLAGS), _version(cxx), native_target(cxx), jax.__version__):
        digest.update(part.encode())
    return digest.hexdigest()[:16]


def library_path(name: str) -> Path:
    """Where the built kernel ``name`` lives (built now if it is not there yet)."""
    if not hasattr(jax, "ffi") or not hasattr(jax.ffi, "include_dir"):
        raise KernelBuildError(
            f"it needs jax.ffi (jax >= 0.4.38) and this is jax {jax.__version__}",
            "upgrade jax or use forward = 'folded'",
        )
    source = SOURCES / KERNELS[name][0]
    cxx = compiler()
    include = jax.ffi.include_dir()
    target = cache_dir() / f"{name}-{build_key(source, cxx)}.so"
    if target.exists():
        return target
    target.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{name}-", suffix=".so", dir=target.parent)
    os.close(fd)
    command = [cxx, *FLAGS, f"-I{include}", str(source), "-o", tmp]
    result = subprocess.run(command, capture_output=True, text=True, check=False)
    if result.returncode != 0:
        Path(tmp).unlink(missing_ok=True)
        first = next((ln for ln in result.stderr.splitlines() if "error" in ln), result.stderr)
        raise KernelBuildError(
            f"building the {name} kernel with {cxx} failed ({first.strip()[:200]})",
            "fix the compiler or use forward = 'folded'",
        )
    os.replace(tmp, target)
    return target


_LOCK = threading.Lock()  # devices compile in parallel threads: one build and one registration


@functools.cache
def _registered(name: str) -> str:
    _, symbol, target = KERNELS[name]
    library = ctypes.cdll.LoadLibrary(str(library_path(name)))
    jax.ffi.register_ffi_target(target, jax.ffi.pycapsule(getattr(library, symbol)), platform="cpu")
    return target


def register(name: str) -> str:
    """Build (once per machine) and load kernel ``name``, register it with XLA for the CPU,
    and return its FFI target name. Idempotent and thread-safe within a process."""
    with _LOCK:
        return _registered(name)
