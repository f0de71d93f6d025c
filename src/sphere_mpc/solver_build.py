"""The QP solver's binary (DAQP): the instruction set it was compiled for, and whether this CPU can run it.

PyPI's daqp wheel targets baseline x86-64. ``tools/build-daqp-for-host`` rebuilds it with
``-march=x86-64-v3 -frecord-gcc-switches``, which leaves the compiler's command line in the binary. A venv
built on an AVX2 machine and copied to one without dies of SIGILL at the first AVX2 instruction, so the
package imports DAQP only as ``from sphere_mpc.solver_build import daqp``: that reads the recorded flags
before the extension runs any code and compares them with the CPU's (``/proc/cpuinfo``). A build the CPU
cannot run is replaced by the generic copy the build script keeps beside it, or refused with one line
(:class:`SolverError`) that names the fixing command.

Base layer: imports nothing of the package but :mod:`errors`.
"""

from __future__ import annotations

import importlib.util
import os
import platform
import re
import sys
from pathlib import Path
from types import ModuleType

from .errors import SolverError

#: x86-64 micro-architecture levels (the psABI's), as /proc/cpuinfo names their features: SSE3 is ``pni``,
#: LZCNT ``abm``, OSXSAVE shows as ``xsave``. The baseline level needs nothing beyond x86-64 itself.
_V2 = ("cx16", "lahf_lm", "popcnt", "pni", "sse4_1", "sse4_2", "ssse3")
_V3 = (*_V2, "avx", "avx2", "bmi1", "bmi2", "f16c", "fma", "abm", "movbe", "xsave")
_V4 = (*_V3, "avx512f", "avx512bw", "avx512cd", "avx512dq", "avx512vl")
LEVEL_FLAGS: dict[str, tuple[str, ...]] = {"x86-64": (), "x86-64-v2": _V2, "x86-64-v3": _V3, "x86-64-v4": _V4}
#: the level tools/build-daqp-for-host compiles for
HOST_LEVEL = "x86-64-v3"
#: folder beside the extension where the build script keeps PyPI's generic binary (``{version}``: daqp's)
GENERIC_COPY_DIR = "daqp-{version}-generic"

_MARCH = re.compile(rb"-march=([A-Za-z0-9_.-]+)")


def cpu_flags(cpuinfo: str) -> frozenset[str]:
    """The feature flags of the first CPU in a /proc/cpuinfo text (empty if it has no ``flags`` line)."""
    for line in cpuinfo.splitlines():
        key, _, value = line.partition(":")
        if key.strip() == "flags":
            return frozenset(value.split())
    return frozenset()


def host_cpu_flags() -> frozenset[str] | None:
    """This CPU's flags; ``None`` where they cannot be known (not x86-64 Linux, or cpuinfo unreadable).
    ``SPHERE_MPC_CPUINFO`` names another cpuinfo file (tests simulate other CPUs with it)."""
    path = os.environ.get("SPHERE_MPC_CPUINFO")
    if path is None:
        if sys.platform != "linux" or platform.machine() not in ("x86_64", "AMD64"):
            return None
        path = "/proc/cpuinfo"
    try:
        return cpu_flags(Path(path).read_text(errors="replace"))
    except OSError:
        return None


def recorded_levels(binary: bytes) -> frozenset[str]:
    """The x86-64 levels named by ``-march=`` in a binary's recorded compiler flags (empty: none recorded,
    as in PyPI's wheel; other ``-march`` values, e.g. ``native``, are not levels and cannot be checked)."""
    return frozenset(m.decode() for m in _MARCH.findall(binary)) & LEVEL_FLAGS.keys()


def build_name(binary: bytes) -> str:
    """``"x86-64-v3"`` for the host build (recorded ``-march=x86-64-v3``), else ``"generic"``."""
    return HOST_LEVEL if HOST_LEVEL in recorded_levels(binary) else "generic"


def missing_flags(binary: bytes, flags: frozenset[str] | None) -> list[str]:
    """The CPU features the binary was compiled for that ``flags`` lacks (``None`` flags: unknown, none)."""
    if flags is None:
        return []
    need = {f for level in recorded_levels(binary) for f in LEVEL_FLAGS[level]}
    return sorted(need - flags)


def extension_files(name: str = "daqp") -> list[Path]:
    """The compiled files of module ``name``, found without importing it: the module itself when it is an
    extension, else every extension inside its package. Empty when it is not installed."""
    spec = importlib.util.find_spec(name)
    if spec is None or spec.origin is None:
        return []
    origin = Path(spec.origin)
    if spec.submodule_search_locations is None:
        return [origin] if origin.suffix in (".so", ".pyd") else []
    return sorted(p for d in spec.submodule_search_locations for p in Path(d).rglob("*") if p.suffix in (".so", ".pyd"))


def installed_build() -> tuple[str, Path | None]:
    """``(build, file)`` of the installed DAQP, read without importing it: build ``"x86-64-v3"`` or
    ``"generic"`` (see :func:`build_name`), ``"none"`` when not installed, ``"unknown"`` when unreadable."""
    files = extension_files("daqp")
    if not files:
        return "none", None
    try:
        return build_name(files[0].read_bytes()), files[0]
    except OSError:
        return "unknown", files[0]


def daqp_version() -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("daqp")
    except PackageNotFoundError:
        return "?"


def choose_extension(files: list[Path], flags: frozenset[str] | None, version: str) -> Path | None:
    """``None`` when every file in ``files`` runs on a CPU with ``flags``; else the generic copy to load
    instead (single-file extension only). Raises :class:`SolverError` when there is none."""
    for path in files:
        try:
            lacks = missing_flags(path.read_bytes(), flags)
        except OSError:
            continue  # unreadable: the import itself will say what is wrong
        if not lacks:
            continue
        copy = path.parent / GENERIC_COPY_DIR.format(version=version) / path.name
        if len(files) == 1 and copy.is_file() and not missing_flags(copy.read_bytes(), flags):
            return copy
        levels = ", ".join(sorted(recorded_levels(path.read_bytes())))
        raise SolverError(
            f"the installed DAQP ({path}) was built for {levels} but this CPU lacks {' '.join(lacks)} "
            f"(it would crash with an illegal instruction); reinstall the generic wheel: {sys.executable} -m pip "
            f"install --force-reinstall --no-deps --only-binary daqp daqp=={version}")
    return None


def import_daqp() -> ModuleType:
    """``import daqp``, after checking that this CPU can run the installed binary (see the module doc)."""
    if "daqp" in sys.modules:
        return sys.modules["daqp"]
    copy = choose_extension(extension_files("daqp"), host_cpu_flags(), daqp_version())
    if copy is None:
        import daqp

        return daqp
    # the installed build cannot run here: load the generic copy under the same name instead
    print(f"sphere-mpc: this CPU cannot run the installed DAQP build; using its generic build ({copy}), slower",
          file=sys.stderr)
    spec = importlib.util.spec_from_file_location("daqp", copy)
    module = importlib.util.module_from_spec(spec)
    sys.modules["daqp"] = module
    try:
        spec.loader.exec_module(module)
    except BaseException:
        del sys.modules["daqp"]
        raise
    return module


def __getattr__(name: str):
    # ``from sphere_mpc.solver_build import daqp``: the guarded import, at the importer's import time (the
    # error must come before any controller is built: the MPC-PID would turn a solver error into fallbacks)
    if name == "daqp":
        return import_daqp()
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
