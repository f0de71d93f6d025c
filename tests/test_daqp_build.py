"""The host-optimised DAQP build: which binary runs, and when tools/build-daqp-for-host builds one."""

import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from sphere_mpc.control.mpc import daqp_build, qp_solver_build

SCRIPT = Path(__file__).resolve().parents[1] / "tools" / "build-daqp-for-host"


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


def _run_script(tmp_path, flags: str, **env) -> subprocess.CompletedProcess:
    cpuinfo = tmp_path / "cpuinfo"
    cpuinfo.write_text(f"processor\t: 0\nflags\t\t: {flags}\n")
    full_env = {**os.environ, "SPHERE_MPC_CPUINFO": str(cpuinfo), **env}
    return subprocess.run(["bash", str(SCRIPT), sys.executable], capture_output=True, text=True, env=full_env,
                          timeout=60)


@pytest.mark.skipif(shutil.which("bash") is None, reason="needs bash")
def test_build_script_keeps_the_generic_wheel_on_a_cpu_without_x86_64_v3(tmp_path):
    # a Sandy Bridge-like flag set: AVX but no AVX2/FMA; the script must not touch the installed solver
    out = _run_script(tmp_path, "fpu sse sse2 ssse3 sse4_1 sse4_2 avx xsave popcnt")
    assert out.returncode == 0, out.stderr
    assert "generic wheel kept" in out.stdout and "avx2" in out.stdout


@pytest.mark.skipif(shutil.which("bash") is None, reason="needs bash")
def test_build_script_honours_the_opt_out(tmp_path):
    out = _run_script(tmp_path, "avx avx2 bmi1 bmi2 f16c fma abm movbe xsave", SPHERE_MPC_GENERIC_DAQP="1")
    assert out.returncode == 0 and "SPHERE_MPC_GENERIC_DAQP" in out.stdout


def test_installed_daqp_solves_a_box_qp_to_the_closed_form_optimum():
    """Whichever binary is installed (generic or rebuilt), a separable box QP has the clipped solution."""
    import daqp

    rng = np.random.default_rng(3)
    d = rng.uniform(1.0, 5.0, 40)
    f = rng.normal(0.0, 10.0, 40)
    lo, hi = np.zeros(40), np.full(40, 1.5)
    x, _, flag, _ = daqp.solve(np.diag(d), f, np.zeros((0, 40)), hi, lo, np.zeros(40, np.int32))
    assert flag == 1
    np.testing.assert_allclose(x, np.clip(-f / d, lo, hi), atol=1e-9)
