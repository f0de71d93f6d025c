"""Commands the docs tell a user to paste, run as written (a shell parses the markdown's text), so that the
docs cannot drift from the code."""

import json
import os
import re
import shlex
import shutil
import subprocess
import sys
import time
from pathlib import Path

import pytest

DOCS = Path(__file__).resolve().parents[1] / "docs"
WORKER_TAIL = "dask worker tcp://HOST:PORT"

pytestmark = pytest.mark.skipif(shutil.which("bash") is None, reason="needs bash")


def documented_block(doc: Path, marker: str) -> str:
    """The fenced block right after ``<!-- tested: MARKER ... -->`` in ``doc`` (indentation removed)."""
    m = re.search(rf"<!-- tested: {re.escape(marker)}\b.*?-->\s*\n(\s*)```\w*\n(.*?)\n\s*```", doc.read_text(), re.S)
    assert m, f"{doc.name}: no fenced block marked 'tested: {marker}'"
    return "\n".join(line.removeprefix(m.group(1)) for line in m.group(2).splitlines())


def _dask_worker_command(tail: str) -> str:
    """The documented command with its ``python`` made this interpreter and its worker part replaced."""
    cmd = documented_block(DOCS / "reproduce.md", "dask-worker")
    assert cmd.startswith("python ") and cmd.endswith(WORKER_TAIL), cmd
    return shlex.quote(sys.executable) + cmd.removeprefix("python").removesuffix(WORKER_TAIL) + tail


def _expected_env() -> dict[str, str]:
    # computed in a fresh interpreter: this one's numpy may already run under the test conftest's env
    code = "import json; from sphere_mpc.experiments.runner import deterministic_env as d; print(json.dumps(d()))"
    return json.loads(subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True,
                                     timeout=120).stdout)


def test_the_documented_dask_worker_prefix_hands_the_deterministic_env_to_the_program_it_starts():
    want = _expected_env()
    # the value that broke `env $(...)`: several words
    assert " " in want.get("NPY_DISABLE_CPU_FEATURES", "x y"), want
    printer = "import json, os, sys; print(json.dumps([sys.argv[1:], dict(os.environ)]))"
    tail = f"{shlex.quote(sys.executable)} -c {shlex.quote(printer)} tcp://127.0.0.1:1 --nthreads 1"
    env = {k: v for k, v in os.environ.items() if k not in want}  # the command must set them, not inherit them
    out = subprocess.run(["bash", "-c", _dask_worker_command(tail)], capture_output=True, text=True, env=env,
                         timeout=120)
    assert out.returncode == 0, out.stderr
    argv, env = json.loads(out.stdout)
    assert argv == ["tcp://127.0.0.1:1", "--nthreads", "1"]  # the program's own arguments pass through
    assert {k: env.get(k) for k in want} == want


@pytest.mark.slow
def test_the_documented_command_starts_a_dask_worker_with_the_deterministic_env(tmp_path):
    """The real thing: the documented line, with a local scheduler's address, gives a worker whose
    environment is deterministic_env()."""
    from distributed import Client, LocalCluster

    want = _expected_env()
    with LocalCluster(n_workers=0, host="127.0.0.1", dashboard_address=None) as cluster:
        env = {**os.environ, "PATH": f"{Path(sys.executable).parent}{os.pathsep}{os.environ['PATH']}"}
        for k in want:
            env.pop(k, None)  # the worker must get them from the command, not inherit them
        tail = f"dask worker {cluster.scheduler_address} --nthreads 1 --no-dashboard --local-directory {tmp_path}"
        worker = subprocess.Popen(["bash", "-c", _dask_worker_command(tail)], env=env, stdout=subprocess.DEVNULL,
                                  stderr=subprocess.PIPE, text=True)
        try:
            with Client(cluster) as client:
                deadline = time.monotonic() + 120
                while not client.scheduler_info()["workers"]:
                    assert worker.poll() is None, worker.stderr.read()
                    assert time.monotonic() < deadline, "the worker never connected"
                    time.sleep(0.2)
                seen = client.run(lambda keys: {k: os.environ.get(k) for k in keys}, list(want))
            assert list(seen.values()) == [want]
        finally:
            worker.terminate()
            worker.wait(timeout=30)


def test_the_public_api_example_runs_as_written(tmp_path):
    """docs/api.md's example, pasted into a fresh interpreter: it must run and print what it says."""
    code = documented_block(DOCS / "api.md", "api-example")
    script = tmp_path / "example.py"
    script.write_text(code)
    env = {**os.environ, "MPLBACKEND": "Agg"}
    out = subprocess.run([sys.executable, str(script)], capture_output=True, text=True, timeout=300, env=env,
                         cwd=tmp_path)
    assert out.returncode == 0, out.stderr[-2000:]
    text = out.stdout
    assert "MPC-PID: overshoot" in text and "completed" in text
    agree = float(re.search(r"backends agree to (\S+) rad", text).group(1))
    assert agree < 1e-5  # the two rigid bodies (tests/sim/test_backends.py derives the bound)
    z = float(re.search(r"altitude (\S+) m", text).group(1))
    assert abs(z - 1.0) < 1e-6  # a quarter of the weight per rotor hovers
    assert "optimal" in text and "mpc-pid" in text
