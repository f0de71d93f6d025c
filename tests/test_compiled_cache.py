"""The package never runs stale compiled code: after a change to a module a cached numba function reads
from (which numba itself does not notice), importing sphere_mpc drops the caches and the new value is seen.
Run for real: subprocesses on a temporary copy of src/."""

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from sphere_mpc.compiled_cache import PACKAGE_DIR, compiled_sources, imported_modules

SRC = Path(__file__).resolve().parents[1] / "src"

# a compiled function in one module that reads a constant from a plain module (no numba import there):
# numba freezes GAIN into the cached machine code and checks only probe_caller.py's own source
CALLEE = "GAIN = {gain}\n"
CALLER = """import numba

from .probe_const import GAIN


@numba.njit(cache=True)
def scaled(x):
    return GAIN * x
"""


def _tree(tmp_path: Path, package: str = "sphere_mpc") -> Path:
    """A copy of src/sphere_mpc (without caches) with the probe modules, or a bare package ``package``
    holding only the probe modules (no cache check: numba's own behaviour)."""
    root = tmp_path / package
    if package == "sphere_mpc":
        shutil.copytree(PACKAGE_DIR, root, ignore=shutil.ignore_patterns("__pycache__"))
    else:
        root.mkdir()
        (root / "__init__.py").write_text("")
    (root / "probe_const.py").write_text(CALLEE.format(gain=2.0))
    (root / "probe_caller.py").write_text(CALLER)
    return root


def _env(tmp_path: Path, **extra) -> dict:
    # numba's in-tree cache unless a test names another, compiled code on
    env = {k: v for k, v in os.environ.items() if k not in ("NUMBA_CACHE_DIR", "NUMBA_DISABLE_JIT")}
    return {**env, "PYTHONPATH": str(tmp_path), **extra}


def _scaled(tmp_path: Path, package: str = "sphere_mpc", **env) -> float:
    code = f"from {package}.probe_caller import scaled; print(scaled(10.0))"
    env = _env(tmp_path, **env)
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=300)
    assert out.returncode == 0, out.stderr
    return float(out.stdout)


def _set_gain(root: Path, gain: float) -> None:
    path = root / "probe_const.py"
    old = path.stat()
    path.write_text(CALLEE.format(gain=gain))
    os.utime(path, ns=(old.st_atime_ns, old.st_mtime_ns + 1_000_000))  # a coarse clock must still see it


def _caches(root: Path) -> list[Path]:
    return sorted(root.rglob("__pycache__/probe_caller.*.nb[ic]"))


def test_a_changed_constant_in_a_callee_module_is_seen_and_an_unrelated_edit_keeps_the_caches(tmp_path):
    root = _tree(tmp_path)
    assert _scaled(tmp_path) == 20.0
    cached = {p: p.stat().st_mtime_ns for p in _caches(root)}
    assert cached  # the first run filled numba's cache
    assert set(json.loads((root / "__pycache__" / "numba-sources.json").read_text())) == {"stat", "sources", "roots"}
    cli = root / "cli.py"
    cli.write_text(cli.read_text() + "\n# an edit outside compiled code\n")
    assert _scaled(tmp_path) == 20.0
    assert {p: p.stat().st_mtime_ns for p in _caches(root)} == cached  # loaded, not recompiled
    _set_gain(root, 3.0)
    assert _scaled(tmp_path) == 30.0


@pytest.mark.slow
def test_caches_under_numba_cache_dir_are_dropped_too(tmp_path):
    root = _tree(tmp_path)
    elsewhere = tmp_path / "numba-cache"
    assert _scaled(tmp_path, NUMBA_CACHE_DIR=str(elsewhere)) == 20.0
    assert list(elsewhere.rglob("probe_caller.*.nbc")) and not _caches(root)  # numba cached there, not in-tree
    _set_gain(root, 4.0)
    assert _scaled(tmp_path, NUMBA_CACHE_DIR=str(elsewhere)) == 40.0
    # a change seen by a run with the in-tree cache still empties the other root before it is used again
    _set_gain(root, 5.0)
    assert _scaled(tmp_path) == 50.0
    assert _scaled(tmp_path, NUMBA_CACHE_DIR=str(elsewhere)) == 50.0


@pytest.mark.slow
def test_numba_alone_runs_the_stale_value_which_is_why_the_check_exists(tmp_path):
    # the same probe in a package without the check: numba loads the old machine code
    _tree(tmp_path, "bare")
    assert _scaled(tmp_path, "bare") == 20.0
    _set_gain(tmp_path / "bare", 3.0)
    assert _scaled(tmp_path, "bare") == 20.0


@pytest.mark.slow
def test_workers_that_start_together_after_a_change_all_see_it(tmp_path):
    root = _tree(tmp_path)
    assert _scaled(tmp_path) == 20.0
    _set_gain(root, 5.0)
    code = "from sphere_mpc.probe_caller import scaled; print(scaled(10.0))"
    env = _env(tmp_path)
    procs = [subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                              text=True, env=env) for _ in range(4)]
    outs = [p.communicate(timeout=300) for p in procs]
    assert [p.returncode for p in procs] == [0] * 4, [e for _, e in outs]
    assert [float(o) for o, _ in outs] == [50.0] * 4
    json.loads((root / "__pycache__" / "numba-sources.json").read_text())  # a whole stamp, not a torn one
    assert _scaled(tmp_path) == 50.0


def test_the_digest_covers_compiled_modules_and_what_they_import_but_not_the_commands():
    names = {p.relative_to(PACKAGE_DIR).as_posix() for p in compiled_sources(PACKAGE_DIR)}
    # numba modules, and plain modules whose values compiled code reads
    assert {"model/plant.py", "sim/kernel.py", "control/mpc.py", "params.py", "model/__init__.py"} <= names
    assert "cli.py" not in names and "bench.py" not in names


def test_import_statements_are_resolved_to_absolute_module_names():
    text = ("import numba\nimport numpy as np, os\nfrom ..model.linear import A, B as C\nfrom . import pid\n"
            "from .delay import (\n    _NO_PIECES,\n    _nb_propagate,\n)\n")
    assert imported_modules(text, "sphere_mpc.control.mpc", is_pkg=False) == {
        "numba", "numpy", "os", "sphere_mpc.model.linear", "sphere_mpc.model.linear.A", "sphere_mpc.model.linear.B",
        "sphere_mpc.control", "sphere_mpc.control.pid", "sphere_mpc.control.delay",
        "sphere_mpc.control.delay._NO_PIECES", "sphere_mpc.control.delay._nb_propagate"}
    assert imported_modules("from .kernel import x\n", "sphere_mpc.sim", is_pkg=True) == {
        "sphere_mpc.sim.kernel", "sphere_mpc.sim.kernel.x"}
