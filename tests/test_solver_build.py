"""The DAQP guard: a binary compiled for more than the CPU has is never loaded (SIGILL), but replaced by the
generic copy or refused with one line. CPUs and binaries are faked: cpuinfo texts and recorded flags."""

import importlib.machinery
import importlib.util
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

from sphere_mpc.errors import SolverError
from sphere_mpc.solver_build import (
    GENERIC_COPY_DIR,
    build_name,
    choose_extension,
    cpu_flags,
    missing_flags,
    recorded_levels,
)

SRC = Path(__file__).resolve().parents[1] / "src"
EXT = importlib.machinery.EXTENSION_SUFFIXES[0]

# flag lines of real CPUs (trimmed): Sandy Bridge has AVX but not AVX2/FMA/BMI; Haswell has x86-64-v3
SANDY_BRIDGE = ("fpu vme de pse tsc msr pae mce cx8 apic sep mtrr pge mca cmov pat pse36 clflush mmx fxsr sse sse2 "
                "ht syscall nx rdtscp lm constant_tsc pni pclmulqdq ssse3 cx16 sse4_1 sse4_2 popcnt aes xsave avx "
                "lahf_lm")
HASWELL = SANDY_BRIDGE + " fma movbe f16c abm bmi1 avx2 bmi2"
# what gcc -frecord-gcc-switches leaves in .GCC.command.line / .comment
HOST_BINARY = b"\x7fELF\0...GNU C17 12.2.0 -march=x86-64-v3 -O3 -fPIC -frecord-gcc-switches\0..."
GENERIC_BINARY = b"\x7fELF\0...GCC: (GNU) 10.2.1 20210130 (Red Hat 10.2.1-11)\0..."


def cpuinfo(flags: str) -> str:
    return "".join(f"processor\t: {i}\nvendor_id\t: GenuineIntel\nflags\t\t: {flags}\n\n" for i in range(2))


def test_cpu_flags_are_read_from_the_first_flags_line():
    assert cpu_flags(cpuinfo("sse2 avx avx2")) == {"sse2", "avx", "avx2"}
    assert cpu_flags("processor : 0\n") == frozenset()


def test_the_host_build_needs_every_x86_64_v3_feature_and_the_generic_wheel_none():
    assert recorded_levels(HOST_BINARY) == {"x86-64-v3"} and build_name(HOST_BINARY) == "x86-64-v3"
    assert recorded_levels(GENERIC_BINARY) == frozenset() and build_name(GENERIC_BINARY) == "generic"
    assert recorded_levels(b"-march=native -O2") == frozenset()  # not a level: nothing to check against
    # the features Sandy Bridge lacks of x86-64-v3 (Intel's list: AVX2, BMI1, BMI2, F16C, FMA, LZCNT, MOVBE)
    assert missing_flags(HOST_BINARY, cpu_flags(cpuinfo(SANDY_BRIDGE))) == [
        "abm", "avx2", "bmi1", "bmi2", "f16c", "fma", "movbe"]
    assert missing_flags(HOST_BINARY, cpu_flags(cpuinfo(HASWELL))) == []
    assert missing_flags(GENERIC_BINARY, frozenset()) == []
    assert missing_flags(HOST_BINARY, None) == []  # CPU unknown (not x86-64 Linux): nothing refused
    assert "avx512f" in missing_flags(b"-march=x86-64-v4", cpu_flags(cpuinfo(HASWELL)))


def _install(tmp_path, host: bytes, generic: bytes | None = None, version: str = "0.11.0") -> Path:
    so = tmp_path / f"daqp{EXT}"
    so.write_bytes(host)
    if generic is not None:
        copy = tmp_path / GENERIC_COPY_DIR.format(version=version) / so.name
        copy.parent.mkdir()
        copy.write_bytes(generic)
    return so


def test_a_build_the_cpu_runs_is_loaded_as_installed(tmp_path):
    so = _install(tmp_path, HOST_BINARY)
    assert choose_extension([so], cpu_flags(cpuinfo(HASWELL)), "0.11.0") is None
    assert choose_extension([_install(tmp_path, GENERIC_BINARY)], cpu_flags(cpuinfo(SANDY_BRIDGE)), "0.11.0") is None


def test_a_host_build_on_an_older_cpu_is_replaced_by_the_generic_copy_of_the_same_version(tmp_path):
    so = _install(tmp_path, HOST_BINARY, GENERIC_BINARY, version="0.11.0")
    old = cpu_flags(cpuinfo(SANDY_BRIDGE))
    assert choose_extension([so], old, "0.11.0") == tmp_path / "daqp-0.11.0-generic" / so.name
    with pytest.raises(SolverError, match="lacks abm avx2"):  # a copy of another version is no fallback
        choose_extension([so], old, "0.12.0")


def test_a_host_build_on_an_older_cpu_without_a_copy_is_refused_with_the_fixing_command(tmp_path):
    so = _install(tmp_path, HOST_BINARY)
    with pytest.raises(SolverError) as err:
        choose_extension([so], cpu_flags(cpuinfo(SANDY_BRIDGE)), "0.11.0")
    msg = str(err.value)
    assert "\n" not in msg and "x86-64-v3" in msg and "avx2" in msg
    assert f"{sys.executable} -m pip install --force-reinstall --no-deps --only-binary daqp daqp==0.11.0" in msg


def _run(tmp_path, code: list[str], flags: str) -> subprocess.CompletedProcess:
    (tmp_path / "cpuinfo").write_text(cpuinfo(flags))
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(tmp_path), str(SRC)]),
           "SPHERE_MPC_CPUINFO": str(tmp_path / "cpuinfo"), "MPLBACKEND": "Agg"}
    return subprocess.run([sys.executable, *code], capture_output=True, text=True, env=env, timeout=300)


def test_the_cli_reports_a_host_build_the_cpu_cannot_run_in_one_line_instead_of_crashing(tmp_path):
    # a "daqp" extension that records -march=x86-64-v3 (not loadable at all: if the guard let it through,
    # the import would fail with a traceback; on a real older CPU, the real build dies of SIGILL)
    _install(tmp_path, HOST_BINARY)
    out = _run(tmp_path, ["-m", "sphere_mpc.cli", "simulate", "--controller", "mpc", "--duration-s", "0.1"],
               SANDY_BRIDGE)
    assert out.returncode == 2, out.stderr
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1 and re.match(r"sphere-mpc( simulate)?: error: the installed DAQP", lines[0]), out.stderr
    assert "lacks abm avx2 bmi1 bmi2 f16c fma movbe" in lines[0] and "pip install" in lines[0]


def test_a_host_build_the_cpu_cannot_run_falls_back_to_the_generic_copy_and_solves(tmp_path):
    # Real binaries: the installed extension stands for both builds. The "host" copy records
    # -march=x86-64-v3 (appended bytes, which the loader ignores); in the "generic" copy that record is
    # overwritten (same length). This CPU really runs both; only the cpuinfo the guard reads is older.
    real = Path(importlib.util.find_spec("daqp").origin).read_bytes()
    from sphere_mpc.solver_build import daqp_version

    version = daqp_version()
    _install(tmp_path, real + b"\0-march=x86-64-v3\0", real.replace(b"-march=x86-64-v3", b"-march=x86-64-vX"),
             version)
    code = ("import numpy as np; from sphere_mpc.solver_build import daqp; "
            "x, *_ = daqp.solve(np.diag([2.0, 4.0]), np.array([-8.0, 4.0]), np.zeros((0, 2)), np.ones(2), "
            "-np.ones(2), np.zeros(2, np.int32)); print(daqp.__file__); print(*x)")
    out = _run(tmp_path, ["-c", code], SANDY_BRIDGE)
    assert out.returncode == 0, out.stderr
    path, x = out.stdout.strip().splitlines()
    assert Path(path) == tmp_path / GENERIC_COPY_DIR.format(version=version) / f"daqp{EXT}"
    # min x1^2 - 8 x1 + 2 x2^2 + 4 x2 on the box [-1, 1]^2: the free minimiser (4, -1) clipped
    assert [float(v) for v in x.split()] == pytest.approx([1.0, -1.0], abs=1e-9)
    assert "generic build" in out.stderr and len(out.stderr.strip().splitlines()) == 1
