"""datafile.write_atomic: what a replaced or a new file looks like to the lab's other users."""
from __future__ import annotations

import os
import stat

import pytest

from neucf_hw.datafile import write_atomic


def mode(path) -> int:
    return stat.S_IMODE(os.stat(path).st_mode)


def test_a_new_file_gets_the_umask_mode_not_the_temporary_files_0600(tmp_path) -> None:
    old = os.umask(0o022)
    try:
        write_atomic(tmp_path / "results.json", "[]")
        write_atomic(tmp_path / "frame.png", b"\x89PNG")
    finally:
        os.umask(old)
    assert mode(tmp_path / "results.json") == 0o644 and mode(tmp_path / "frame.png") == 0o644
    assert (tmp_path / "frame.png").read_bytes() == b"\x89PNG"


def test_a_replaced_file_keeps_its_mode_and_a_link_stays_a_link(tmp_path) -> None:
    target = tmp_path / "calib" / "lab-2026.yaml"
    target.parent.mkdir()
    target.write_text("old")
    os.chmod(target, 0o640)
    link = tmp_path / "lab.yaml"
    link.symlink_to(target)
    write_atomic(link, "new")
    assert link.is_symlink() and target.read_text() == "new" and mode(target) == 0o640


def test_a_folder_in_the_way_is_named_not_the_temporary_file(tmp_path) -> None:
    with pytest.raises(IsADirectoryError) as err:
        write_atomic(tmp_path, "x")
    assert str(err.value) == f"[Errno 21] is a directory: '{tmp_path}'"
    assert [p.name for p in tmp_path.iterdir()] == []
