import os

import pytest

from pipeline.store import safe_io


def test_atomic_write_replaces_a_planted_link_not_its_target(tmp_path):
    target = tmp_path / "victim.txt"
    target.write_text("keep me")
    link = tmp_path / "out.txt"
    link.symlink_to(target)
    safe_io.atomic_write_text(link, "new")
    assert target.read_text() == "keep me"
    assert not link.is_symlink() and link.read_text() == "new"


def test_failed_write_leaves_nothing_behind(tmp_path):
    path = tmp_path / "cube.nc"
    with pytest.raises(RuntimeError):
        with safe_io.atomic_path(path) as tmp:
            tmp.write_bytes(b"half")
            raise RuntimeError("disk full")
    assert list(tmp_path.iterdir()) == []


def test_append_refuses_a_symlink(tmp_path):
    target = tmp_path / "victim"
    target.write_text("")
    log = tmp_path / "runs.jsonl"
    log.symlink_to(target)
    with pytest.raises(OSError):
        safe_io.append_line(log, "{}")
    assert target.read_text() == ""
    plain = tmp_path / "plain.jsonl"
    safe_io.append_line(plain, "{}")
    safe_io.append_line(plain, "{}\n")
    assert plain.read_text() == "{}\n{}\n"
    assert os.path.exists(plain)
