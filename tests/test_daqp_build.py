"""The host-optimised DAQP build: which binary runs, and what tools/build-daqp-for-host does on every path
(it must never break `make`: exit 0 and one line why, the generic build kept or put back).

The script runs against a fake venv: ``bin/python`` is the real interpreter with a fake site folder first on
its path (``daqp`` there is a copy of the installed extension, its recorded flags set per test), and
``python -m pip`` runs a fake pip (a shell script per test). Nothing touches the real venv."""

import importlib.machinery
import importlib.util
import os
import shutil
import stat
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from sphere_mpc.control.mpc import daqp_build, qp_solver_build
from sphere_mpc.solver_build import build_name, daqp_version

ROOT = Path(__file__).resolve().parents[1]
SCRIPT = ROOT / "tools" / "build-daqp-for-host"
EXT = importlib.machinery.EXTENSION_SUFFIXES[0]
V3_FLAGS = "fpu sse sse2 pni ssse3 cx16 sse4_1 sse4_2 popcnt lahf_lm avx avx2 bmi1 bmi2 f16c fma abm movbe xsave"
SANDY_BRIDGE = "fpu sse sse2 pni ssse3 cx16 sse4_1 sse4_2 popcnt lahf_lm avx xsave"

needs_bash = pytest.mark.skipif(shutil.which("bash") is None, reason="needs bash")


def test_daqp_build_reads_the_recorded_compiler_flags(tmp_path):
    host = tmp_path / "host.so"
    host.write_bytes(b"\x7fELF...GNU C17 12.2.0 -march=x86-64-v3 -O3 -fPIC...")
    generic = tmp_path / "generic.so"
    generic.write_bytes(b"\x7fELF...GNU C17 -O3 -fPIC...")
    assert daqp_build(str(host)) == "x86-64-v3"
    assert daqp_build(str(generic)) == "generic"
    assert daqp_build(str(tmp_path / "missing.so")) == "unknown"
    assert daqp_build() in ("x86-64-v3", "generic")  # the installed one
    assert qp_solver_build().startswith("daqp ") and qp_solver_build().endswith(daqp_build())


def _real_extension() -> bytes:
    return Path(importlib.util.find_spec("daqp").origin).read_bytes()


# the installed binary as either build: the record appended (the loader ignores trailing bytes) or blanked
HOST = _real_extension() + b"\0-march=x86-64-v3\0"
GENERIC = _real_extension().replace(b"-march=x86-64-v3", b"-march=x86-64-vX")


class FakeVenv:
    def __init__(self, root: Path, installed: bytes, pip: str = "exit 1"):
        self.root, self.site = root, root / "site"
        self.site.mkdir(parents=True)
        self.ext = self.site / f"daqp{EXT}"
        self.ext.write_bytes(installed)
        self.copy = self.site / f"daqp-{daqp_version()}-generic" / self.ext.name
        bindir = root / "bin"
        bindir.mkdir()
        self.pip_calls = root / "pip-calls"
        self.python = self._script(bindir / "python", f"""
            if [ "$1" = -m ] && [ "$2" = pip ]; then shift 2; echo "$*" >> {self.pip_calls}; exec {root}/pip "$@"; fi
            PYTHONPATH={self.site}:{ROOT / "src"} exec {sys.executable} "$@"
            """)
        self._script(root / "pip", pip)

    @staticmethod
    def _script(path: Path, body: str) -> Path:
        path.write_text("#!/bin/sh\n" + "\n".join(line.strip() for line in body.strip().splitlines()) + "\n")
        path.chmod(path.stat().st_mode | stat.S_IXUSR)
        return path

    def run(self, flags: str = V3_FLAGS, **env) -> subprocess.CompletedProcess:
        cpuinfo = self.root / "cpuinfo"
        cpuinfo.write_text(f"processor\t: 0\nflags\t\t: {flags}\n")
        full = {k: v for k, v in os.environ.items() if k != "SPHERE_MPC_GENERIC_DAQP"}
        full.update({"SPHERE_MPC_CPUINFO": str(cpuinfo), "SPHERE_MPC_UNAME": "Linux x86_64", **env})
        out = subprocess.run(["bash", str(SCRIPT), str(self.python)], capture_output=True, text=True, env=full,
                             timeout=120)
        assert out.returncode == 0, out.stderr  # never breaks make
        return out

    def installed(self) -> str:
        return build_name(self.ext.read_bytes())

    def pip_args(self) -> list[str]:
        return self.pip_calls.read_text().splitlines() if self.pip_calls.exists() else []


def _last_line(out: subprocess.CompletedProcess) -> str:
    return out.stdout.strip().splitlines()[-1]


@needs_bash
def test_a_cpu_without_x86_64_v3_keeps_the_generic_wheel_and_names_what_it_lacks(tmp_path):
    venv = FakeVenv(tmp_path, GENERIC)
    out = venv.run(SANDY_BRIDGE)
    assert out.stdout.count("\n") == 1 and "generic wheel kept" in out.stdout
    assert "lacks abm avx2 bmi1 bmi2 f16c fma movbe" in out.stdout
    assert venv.installed() == "generic" and venv.pip_args() == []


@needs_bash
def test_a_host_build_copied_to_an_older_cpu_is_replaced_by_the_saved_generic_binary(tmp_path):
    venv = FakeVenv(tmp_path, HOST)
    venv.copy.parent.mkdir()
    venv.copy.write_bytes(GENERIC)
    out = venv.run(SANDY_BRIDGE)
    assert "generic build restored" in out.stdout and venv.ext.read_bytes() == GENERIC
    assert venv.pip_args() == []  # offline-safe: no download needed


@needs_bash
@pytest.mark.parametrize("uname", ["Darwin arm64", "Linux aarch64", "Darwin x86_64"])
def test_only_x86_64_linux_gets_the_host_build(tmp_path, uname):
    venv = FakeVenv(tmp_path, GENERIC)
    out = venv.run(SPHERE_MPC_UNAME=uname)
    assert f"generic wheel kept (host build on x86-64 Linux only; this is {uname})" in out.stdout
    assert venv.installed() == "generic" and venv.pip_args() == []


@needs_bash
def test_the_opt_out_keeps_the_generic_wheel(tmp_path):
    venv = FakeVenv(tmp_path, GENERIC)
    out = venv.run(SPHERE_MPC_GENERIC_DAQP="1")
    assert "SPHERE_MPC_GENERIC_DAQP" in out.stdout and venv.pip_args() == []


@needs_bash
def test_no_c_compiler_keeps_the_generic_wheel_without_calling_pip(tmp_path):
    venv = FakeVenv(tmp_path, GENERIC)
    out = venv.run(CC="/bin/false")
    assert _last_line(out) == (f"daqp {daqp_version()}: generic wheel kept "
                               "(no C compiler for -march=x86-64-v3 (CC=/bin/false))")
    assert venv.installed() == "generic" and venv.pip_args() == []


@needs_bash
def test_a_failed_pip_call_keeps_the_generic_wheel_and_says_why_in_one_line(tmp_path):
    venv = FakeVenv(tmp_path, GENERIC, pip='echo "ERROR: No matching distribution found for daqp" >&2; exit 1')
    out = venv.run(CC=shutil.which("cc") or "/bin/false")
    if "no C compiler" in out.stdout:
        pytest.skip("no C compiler here: the pip path is not reached")
    last = _last_line(out)
    assert "source build failed, generic wheel kept" in last and "No matching distribution found" in last
    assert venv.installed() == "generic" and venv.ext.read_bytes() == GENERIC
    assert venv.pip_args()[0].startswith("install --no-cache-dir --no-binary daqp")
    assert venv.copy.read_bytes() == GENERIC  # saved before pip ran


@needs_bash
def test_a_pip_that_fails_half_way_is_undone_from_the_saved_generic_binary(tmp_path):
    venv = FakeVenv(tmp_path, GENERIC)
    FakeVenv._script(tmp_path / "pip", f"echo broken > {venv.ext}; exit 1")
    out = venv.run(CC=shutil.which("cc") or "/bin/false")
    if "no C compiler" in out.stdout:
        pytest.skip("no C compiler here: the pip path is not reached")
    assert "source build failed" in _last_line(out) and venv.ext.read_bytes() == GENERIC


@needs_bash
def test_a_successful_build_installs_the_host_binary_and_keeps_the_generic_one(tmp_path):
    venv = FakeVenv(tmp_path, GENERIC)
    built = tmp_path / "built.so"
    built.write_bytes(HOST)
    FakeVenv._script(tmp_path / "pip", f'[ "$CFLAGS" = "-march=x86-64-v3 -frecord-gcc-switches" ] || exit 3\n'
                                       f"cp {built} {venv.ext}")
    out = venv.run(CC=shutil.which("cc") or "/bin/false")
    if "no C compiler" in out.stdout:
        pytest.skip("no C compiler here: the pip path is not reached")
    assert "built for x86-64-v3" in _last_line(out), out.stdout
    assert venv.installed() == "x86-64-v3" and venv.copy.read_bytes() == GENERIC
    # run again: nothing to do
    assert "already built" in _last_line(venv.run())


@needs_bash
def test_offline_the_real_pip_fails_and_the_script_still_exits_0_with_the_generic_wheel(tmp_path):
    """A real venv and its real pip, with every index unreachable (as offline)."""
    venv = tmp_path / "venv"
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(venv)], check=True, timeout=120)
    site = next((venv / "lib").glob("python*/site-packages"))
    # the shared venv's packages (numpy, pip, ...) after this venv's own: a generic daqp of the same version
    (site / "zz-shared.pth").write_text(str(Path(np.__file__).parents[1]) + "\n")
    dist = Path(importlib.util.find_spec("daqp").origin).parent
    (site / f"daqp{EXT}").write_bytes(GENERIC)
    for info in dist.glob(f"daqp-{daqp_version()}.dist-info"):
        shutil.copytree(info, site / info.name)
    env = {**os.environ, "PYTHONPATH": str(ROOT / "src"), "SPHERE_MPC_UNAME": "Linux x86_64",
           "PIP_CONFIG_FILE": os.devnull, "PIP_NO_INDEX": "1", "PIP_FIND_LINKS": "",
           "PIP_INDEX_URL": "http://127.0.0.1:9/simple", "CC": shutil.which("cc") or "/bin/false"}
    cpuinfo = tmp_path / "cpuinfo"
    cpuinfo.write_text(f"flags\t\t: {V3_FLAGS}\n")
    env["SPHERE_MPC_CPUINFO"] = str(cpuinfo)
    env.pop("SPHERE_MPC_GENERIC_DAQP", None)
    out = subprocess.run(["bash", str(SCRIPT), str(venv / "bin" / "python")], capture_output=True, text=True,
                         env=env, timeout=300)
    assert out.returncode == 0, out.stderr
    last = out.stdout.strip().splitlines()[-1]
    assert "source build failed, generic wheel kept (pip: ERROR: " in last, out.stdout
    assert build_name((site / f"daqp{EXT}").read_bytes()) == "generic"


def test_installed_daqp_solves_a_box_qp_to_the_closed_form_optimum():
    """Whichever binary is installed (generic or rebuilt), a separable box QP has the clipped solution."""
    from sphere_mpc.solver_build import daqp

    rng = np.random.default_rng(3)
    d = rng.uniform(1.0, 5.0, 40)
    f = rng.normal(0.0, 10.0, 40)
    lo, hi = np.zeros(40), np.full(40, 1.5)
    x, _, flag, _ = daqp.solve(np.diag(d), f, np.zeros((0, 40)), hi, lo, np.zeros(40, np.int32))
    assert flag == 1
    np.testing.assert_allclose(x, np.clip(-f / d, lo, hi), atol=1e-9)
