"""Atomic writes: all or nothing under the final name, and ordinary permissions."""

import os
import stat

import pytest

from sphere_mpc import atomic
from sphere_mpc.atomic import atomic_write_bytes, atomic_write_text


def test_written_file_has_the_umask_permissions_not_mkstemps_0600(tmp_path):
    p = atomic_write_text(tmp_path / "sub" / "r.json", "{}\n")
    assert p.read_text() == "{}\n"
    assert stat.S_IMODE(os.stat(p).st_mode) == 0o666 & ~atomic._UMASK


def test_a_failed_write_leaves_the_old_file_and_no_temporary(tmp_path):
    p = atomic_write_bytes(tmp_path / "r.bin", b"old")

    with pytest.raises(TypeError):
        atomic_write_bytes(p, object())  # type: ignore[arg-type]
    assert p.read_bytes() == b"old"
    assert [f.name for f in tmp_path.iterdir()] == ["r.bin"]
