"""Atomic writes never go through a symbolic link (issue 21)."""

from __future__ import annotations

import os

import pytest

from vsibf.core.atomic import atomic_path, write_text


def _tmp_name(dest):
    return dest.with_name(f".{dest.stem}.tmp{os.getpid()}{dest.suffix}")


def test_planted_symlink_at_the_temporary_name_is_not_followed(tmp_path):
    victim = tmp_path / "victim.txt"
    victim.write_text("precious")
    dest = tmp_path / "out" / "table.csv"
    dest.parent.mkdir()
    os.symlink(victim, _tmp_name(dest))
    write_text(dest, "new\n")
    assert victim.read_text() == "precious"
    assert dest.read_text() == "new\n" and not dest.is_symlink()
    assert sorted(p.name for p in dest.parent.iterdir()) == ["table.csv"]


def test_symlink_at_the_destination_is_replaced_not_followed(tmp_path):
    victim = tmp_path / "victim.txt"
    victim.write_text("precious")
    dest = tmp_path / "fig.png"
    os.symlink(victim, dest)
    write_text(dest, "figure")
    assert victim.read_text() == "precious"
    assert not dest.is_symlink() and dest.read_text() == "figure"


def test_leftover_temporary_of_the_same_pid_is_replaced(tmp_path):
    dest = tmp_path / "t.csv"
    _tmp_name(dest).write_text("left by a killed process")
    write_text(dest, "good")
    assert dest.read_text() == "good" and not _tmp_name(dest).exists()


def test_writer_that_leaves_a_symlink_is_refused(tmp_path):
    victim = tmp_path / "victim.txt"
    victim.write_text("precious")
    dest = tmp_path / "t.csv"
    dest.write_text("old")
    with pytest.raises(OSError, match="not a regular file after writing"):
        with atomic_path(dest) as tmp:
            os.symlink(victim, tmp)
    assert dest.read_text() == "old" and victim.read_text() == "precious"
    assert not _tmp_name(dest).is_symlink()
