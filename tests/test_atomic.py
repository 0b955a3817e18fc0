"""Atomic writes: no half-written file, ordinary permissions."""

import pytest


def test_atomic_outputs_get_ordinary_permissions(tmp_path):
    import os

    from pipeline.atomic import write_text

    target = tmp_path / "out.json"
    write_text(target, "{}")
    mask = os.umask(0)
    os.umask(mask)
    assert (target.stat().st_mode & 0o777) == (0o666 & ~mask)
    assert [p.name for p in tmp_path.iterdir()] == ["out.json"]  # no temporary left behind


def test_a_failed_write_leaves_the_old_file_and_no_temporary(tmp_path):
    from pipeline.atomic import atomic_path

    target = tmp_path / "part.stl"
    target.write_text("old")
    with pytest.raises(RuntimeError):
        with atomic_path(target) as tmp:
            tmp.write_text("half")
            raise RuntimeError("writer failed")
    assert target.read_text() == "old"
    assert [p.name for p in tmp_path.iterdir()] == ["part.stl"]


def test_resume_removes_a_killed_writers_temporaries_and_nothing_else(tmp_path):
    # SIGKILL during a checkpoint write leaves `.checkpoint.XXXXXXXX.tmp.npz` behind
    from pipeline.atomic import remove_temporaries

    (tmp_path / ".checkpoint.ab12CD34.tmp.npz").write_bytes(b"half")
    (tmp_path / "checkpoint.npz").write_bytes(b"whole")
    (tmp_path / ".hidden.npz").write_bytes(b"user's")
    assert [p.name for p in remove_temporaries(tmp_path)] == [".checkpoint.ab12CD34.tmp.npz"]
    assert sorted(p.name for p in tmp_path.iterdir()) == [".hidden.npz", "checkpoint.npz"]
