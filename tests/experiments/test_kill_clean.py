"""Killed runs leave nothing behind (issue 12 section 2): SIGTERM takes Ctrl-C's path, workers die with their
parent (SIGKILL included), stale temporary files are removed at start only by the run that holds the store."""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import psutil
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sphere_mpc.atomic import is_temp_name, remove_stale_temp_files
from sphere_mpc.experiments import pipeline
from sphere_mpc.experiments.cli import main as reproduce_main
from sphere_mpc.experiments.runner import TrialStore
from sphere_mpc.lifecycle import FolderBusyError, FolderLock

HERE = Path(__file__).resolve().parent
linux_only = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="process groups read from /proc")


def _env() -> dict[str, str]:
    return dict(os.environ, PYTHONPATH=os.pathsep.join([str(HERE), os.environ.get("PYTHONPATH", "")]))


def _group(pgid: int) -> list[psutil.Process]:
    alive = []
    for p in psutil.process_iter():
        try:
            if os.getpgid(p.pid) == pgid and p.status() != psutil.STATUS_ZOMBIE:
                alive.append(p)
        except (ProcessLookupError, psutil.Error):
            pass
    return alive


def _wait_group_gone(pgid: int, timeout_s: float) -> list[psutil.Process]:
    deadline = time.monotonic() + timeout_s
    while (alive := _group(pgid)) and time.monotonic() < deadline:
        time.sleep(0.1)
    return alive


def _start_toy_reproduce(out: Path, n: int, sleep_s: float) -> subprocess.Popen:
    cmd = [sys.executable, str(HERE / "killable_reproduce.py"), str(n), str(sleep_s), "--out", str(out),
           "--workers", "2", "--no-progress"]
    return subprocess.Popen(cmd, env=_env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)


# ---- temporary files ---------------------------------------------------------------------------------
_NAME = st.text(st.characters(min_codepoint=33, max_codepoint=126, exclude_characters="/"), min_size=1,
                max_size=40).filter(lambda n: n not in {".", "..", "trials"})


@settings(max_examples=200, deadline=None)
@given(_NAME)
def test_every_temporary_name_atomic_writes_make_is_recognised(tmp_path_factory, name):
    d = tmp_path_factory.mktemp("t")
    fd, tmp = tempfile.mkstemp(dir=d, prefix=f".{name}.", suffix=".tmp")  # what atomic_write_bytes makes
    os.close(fd)
    assert is_temp_name(os.path.basename(tmp))


@settings(max_examples=200, deadline=None)
@given(st.lists(_NAME, min_size=1, max_size=12, unique=True))
def test_stale_cleanup_removes_only_the_stores_own_temporary_files(tmp_path_factory, names):
    d = tmp_path_factory.mktemp("s")
    (d / "trials" / "ab").mkdir(parents=True)
    for i, name in enumerate(names):
        (d / ("trials/ab" if i % 2 else ".") / name).write_text("x")
    expected = sorted(n for n in names if is_temp_name(n))
    assert remove_stale_temp_files(d) == len(expected)
    left = sorted(p.name for p in d.rglob("*") if p.is_file())
    assert left == sorted(n for n in names if n not in expected)


def test_names_that_only_look_temporary_are_kept(tmp_path):
    keep = ["a.tmp", ".a.tmp", ".a.json.ABCDEFGH.tmp", ".a.json.abcdefg.tmp", ".a.json.abcdefghi.tmp",
            "a.json.abcdefgh.tmp", ".a.json.abcdefgh.tmp.bak", "x.json"]
    for n in keep:
        (tmp_path / n).write_text("x")
    (tmp_path / ".a.json.k2_x9abc.tmp").write_text("x")
    assert remove_stale_temp_files(tmp_path) == 1
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(keep)


def _stale_files(out: Path) -> list[Path]:
    key = "ab" + "0" * 62
    files = [out / "trials" / "ab" / f".{key}.json.q1w2e3r4.tmp", out / ".report.html.zz9_8y7x.tmp"]
    for f in files:
        f.parent.mkdir(parents=True, exist_ok=True)
        f.write_text('{"half": ')
    (out / "trials" / "ab" / "notes.tmp").write_text("mine")
    return files


def test_start_removes_stale_temporary_files_while_holding_the_store(tmp_path, monkeypatch, capsys):
    out = tmp_path / "r"
    stale = _stale_files(out)
    seen = {}

    def fake_pipeline(o, *a, **k):
        seen["stale_left"] = [f for f in stale if f.exists()]
        with pytest.raises(FolderBusyError, match="another run"):
            FolderLock(out).acquire()  # held for the run's lifetime
        raise KeyboardInterrupt

    monkeypatch.setattr(pipeline, "run_pipeline", fake_pipeline)
    assert reproduce_main(["--out", str(out), "--workers", "1"]) == 130
    assert seen["stale_left"] == []
    assert (out / "trials" / "ab" / "notes.tmp").read_text() == "mine"
    FolderLock(out).acquire().release()  # released at the end


def test_a_second_run_on_the_same_store_is_refused_in_one_line(tmp_path, monkeypatch, capsys):
    out = tmp_path / "r"
    stale = _stale_files(out)
    holder = subprocess.Popen(
        [sys.executable, "-c", "import sys, time; from sphere_mpc.lifecycle import FolderLock; "
         "FolderLock(sys.argv[1]).acquire(); print('held', flush=True); time.sleep(60)", str(out)],
        stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "held"
        monkeypatch.setattr(pipeline, "run_pipeline", lambda *a, **k: pytest.fail("ran beside another run"))
        assert reproduce_main(["--out", str(out), "--workers", "1"]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and f"another run (pid {holder.pid})" in err[0], err
        assert all(f.exists() for f in stale)  # the other run's files are not ours to remove
    finally:
        holder.kill()  # SIGKILL: the kernel drops its lock
        holder.wait()
    FolderLock(out).acquire().release()


# ---- signals and worker processes ----------------------------------------------------------------------
def _wait_stored(out: Path, n: int, proc: subprocess.Popen, timeout_s: float = 60) -> None:
    store, deadline = TrialStore(out), time.monotonic() + timeout_s
    while store.count() < n and time.monotonic() < deadline and proc.poll() is None:
        time.sleep(0.05)
    assert proc.poll() is None and store.count() >= n, "the run did not get going"


@linux_only
@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGKILL,
                                 pytest.param(signal.SIGINT, marks=pytest.mark.slow)])
def test_killing_reproduce_leaves_no_process_and_keeps_finished_trials(tmp_path, sig):
    """The signal goes to the parent alone (as `kill PID` sends it): its workers and the resource tracker end
    too, within a few seconds, and every file under a final name is complete."""
    out = tmp_path / "r"
    proc = _start_toy_reproduce(out, 400, 0.2)
    try:
        _wait_stored(out, 4, proc)
        workers = [c.pid for c in psutil.Process(proc.pid).children(recursive=True)]
        assert len(workers) >= 2  # the pool (and the resource tracker) are up
        proc.send_signal(sig)
        _, err = proc.communicate(timeout=30)
        alive = _wait_group_gone(proc.pid, 5.0)
        assert alive == [], [p.cmdline() for p in alive]
    finally:
        for p in _group(proc.pid):
            p.kill()
    if sig != signal.SIGKILL:
        assert proc.returncode == 128 + sig, err
        last = err.strip().splitlines()[-1]
        name = "Ctrl-C" if sig == signal.SIGINT else sig.name
        assert f"interrupted ({name})" in last and "rerun to resume" in last, err
        assert not list(out.rglob("*.tmp"))  # no half-written file
    for p in (out / "trials").glob("*/*.json"):
        json.loads(p.read_text())


@linux_only
@pytest.mark.slow
def test_rerun_after_sigkill_loads_what_was_stored_and_leaves_no_temporary_file(tmp_path):
    out = tmp_path / "r"
    proc = _start_toy_reproduce(out, 30, 0.1)
    try:
        _wait_stored(out, 4, proc)
        proc.kill()
        proc.wait(timeout=30)
        assert _wait_group_gone(proc.pid, 5.0) == []
    finally:
        for p in _group(proc.pid):
            p.kill()
    stale = _stale_files(out)[0]  # a kill mid-write (rare to catch in the act: planted)
    finished = {p: p.read_bytes() for p in (out / "trials").glob("*/*.json")}
    rerun = _start_toy_reproduce(out, 30, 0.1)  # the same trials
    stdout, err = rerun.communicate(timeout=120)
    assert rerun.returncode == 0, err
    m = re.search(r"(\d+) trials computed, (\d+) loaded", stdout)
    assert (int(m.group(1)), int(m.group(2))) == (30 - len(finished), len(finished))
    assert all(p.read_bytes() == b for p, b in finished.items())
    assert not stale.exists() and not [p for p in out.rglob("*") if is_temp_name(p.name)]


@linux_only
@pytest.mark.slow
@pytest.mark.parametrize("sig", [signal.SIGKILL, signal.SIGTERM])
def test_real_quick_reproduce_killed_then_rerun(tmp_path, sig):
    """The acceptance check's sequence on the real studies: kill the parent alone mid-run, nothing of the run
    is alive 5 s later, the rerun loads exactly what was stored, computes the rest, and leaves no temporary
    file."""
    out = tmp_path / "r"
    cmd = [sys.executable, "-m", "sphere_mpc.experiments.cli", "--quick", "--trials", "12", "--out", str(out),
           "--no-progress"]
    env = dict(os.environ, MPLBACKEND="Agg")
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)
    try:
        _wait_stored(out, 8, proc, timeout_s=300)
        proc.send_signal(sig)
        _, err = proc.communicate(timeout=60)
        assert _wait_group_gone(proc.pid, 5.0) == []
    finally:
        for p in _group(proc.pid):
            p.kill()
    assert proc.returncode == (-signal.SIGKILL if sig == signal.SIGKILL else 143), err
    finished = {p: p.read_bytes() for p in (out / "trials").glob("*/*.json")}
    r = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=1800)
    assert r.returncode == 0, r.stderr
    computed, loaded = map(int, re.search(r"(\d+) trials computed, (\d+) loaded", r.stdout).groups())
    assert loaded == len(finished) and computed == TrialStore(out).count() - len(finished)
    assert all(p.read_bytes() == b for p, b in finished.items())
    assert not [p for p in out.rglob("*") if is_temp_name(p.name)]
