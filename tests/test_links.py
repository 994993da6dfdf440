"""The link rule (orchestration/core/folders.py): an entry planted in a run or campaign folder
never makes the tool write, rename or delete anything outside that folder.

Expected values: the rule of docs/guarantees.md. Each test plants entries (a symbolic link
to a file or a folder outside, a dangling link, a hard link to a file outside, a FIFO, a
folder where the tool keeps a file, a file where it keeps a folder), lets the tool work on
the folder, and asserts (1) that everything outside is entry for entry and byte for byte
what it was (:func:`snapshot`), and (2) that the folder is refused, with an error naming
the entry, exactly when the rule says so: a link, or an entry of the wrong kind, where the
tool keeps one of its entries; a hard link only where the tool writes in place (the lock).
"""

from __future__ import annotations

import errno
import os
import stat
from pathlib import Path

import pytest

from orchestration.core.folders import Folder, FolderError


# --------------------------------------------------------------------------- helpers
def snapshot(root: Path) -> dict[str, tuple]:
    """Every entry under ``root`` (links not followed): kind, and bytes, link target or
    modification time of a file, a link, a folder."""
    out = {}
    for dirpath, dirnames, filenames in os.walk(root, followlinks=False):
        for name in dirnames + filenames:
            p = Path(dirpath) / name
            st_ = os.lstat(p)
            rel = str(p.relative_to(root))
            if stat.S_ISLNK(st_.st_mode):
                out[rel] = ("link", os.readlink(p))
            elif stat.S_ISREG(st_.st_mode):
                out[rel] = ("file", p.read_bytes(), st_.st_mtime_ns)
            elif stat.S_ISDIR(st_.st_mode):
                out[rel] = ("dir", st_.st_mtime_ns)
            else:
                out[rel] = ("other", stat.S_IFMT(st_.st_mode))
    return out


@pytest.fixture
def outside(tmp_path) -> Path:
    """Files of the user's, outside every folder of the tool (the snapshot leaves out the
    link count: removing a hard link planted in a folder of the tool removes that name only)."""
    root = tmp_path / "outside"
    (root / "tree" / "sub").mkdir(parents=True)
    (root / "keep.txt").write_text("precious\n")
    (root / "tree" / "part-00000.parquet").write_text("not a part\n")
    (root / "tree" / "run.json").write_text('{"mine": true}\n')
    (root / "tree" / "sub" / "notes.txt").write_text("notes\n")
    return root


HOWS = ("symlink-file", "symlink-dir", "symlink-dangling", "hardlink", "fifo", "dir", "file")


def plant(folder: Path, rel: str, how: str, outside: Path) -> None:
    """Put an entry ``rel`` of kind ``how`` into ``folder`` (its parents made as folders)."""
    p = folder / rel
    p.parent.mkdir(parents=True, exist_ok=True)
    if how == "symlink-file":
        p.symlink_to(outside / "keep.txt")
    elif how == "symlink-dir":
        p.symlink_to(outside / "tree", target_is_directory=True)
    elif how == "symlink-dangling":
        p.symlink_to(outside / "nothing-here")
    elif how == "hardlink":
        os.link(outside / "keep.txt", p)
    elif how == "fifo":
        os.mkfifo(p)
    elif how == "dir":
        p.mkdir()
        (p / "inside.txt").write_text("x")
    elif how == "file":
        p.write_text("a file of the user's\n")


# --------------------------------------------------------------------------- Folder itself
def test_a_folder_that_is_a_link_is_refused_and_its_target_untouched(tmp_path, outside):
    before = snapshot(outside)
    (tmp_path / "O").symlink_to(outside / "tree", target_is_directory=True)
    with pytest.raises(FolderError, match="is a symbolic link"):
        Folder.open(tmp_path / "O")
    assert snapshot(outside) == before


def test_entries_are_replaced_never_written_through(tmp_path, outside):
    """A rename replaces a planted link or hard link; the file it pointed to is unchanged."""
    before = snapshot(outside)
    f = Folder.open(tmp_path / "d", create=True)
    (tmp_path / "d" / "a").symlink_to(outside / "keep.txt")
    os.link(outside / "keep.txt", tmp_path / "d" / "b")
    f.write_atomic("a", b"new a")
    f.write_atomic("b", b"new b")
    assert (tmp_path / "d" / "a").read_bytes() == b"new a" and not (tmp_path / "d" / "a").is_symlink()
    assert (tmp_path / "d" / "b").read_bytes() == b"new b"
    f.close()
    assert snapshot(outside) == before


def test_in_place_writes_refuse_links_hard_links_and_fifos(tmp_path, outside):
    f = Folder.open(tmp_path / "d", create=True)
    plant(tmp_path / "d", "s", "symlink-file", outside)
    plant(tmp_path / "d", "h", "hardlink", outside)
    plant(tmp_path / "d", "p", "fifo", outside)  # O_NONBLOCK: refused, not blocked on
    before = snapshot(outside)
    for name, says in (("s", "symbolic link"), ("h", "hard link"), ("p", "FIFO")):
        with pytest.raises(FolderError, match=says):
            f.open_in_place(name)
        with pytest.raises(FolderError):
            f.open_read(name) if name != "h" else f.child(name)
    f.close()
    assert snapshot(outside) == before


def test_remove_tree_unlinks_links_inside_never_follows_them(tmp_path, outside):
    before = snapshot(outside)
    d = tmp_path / "d"
    (d / "t" / "deep").mkdir(parents=True)
    (d / "t" / "deep" / "x").write_text("x")
    (d / "t" / "to-tree").symlink_to(outside / "tree", target_is_directory=True)
    (d / "t" / "deep" / "to-keep").symlink_to(outside / "keep.txt")
    with Folder.open(d) as f:
        f.remove_tree("t")
        assert f.names() == []
    assert snapshot(outside) == before


def test_a_full_disk_error_is_no_link_problem(tmp_path, monkeypatch):
    """Errors of the file system stay what they are (OSError), not a refusal of the folder."""
    f = Folder.open(tmp_path, create=True)

    def full(*a, **k):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    monkeypatch.setattr(os, "fsync", full)
    with pytest.raises(OSError) as exc:
        f.write_atomic("x", b"data")
    assert not isinstance(exc.value, FolderError) and exc.value.errno == errno.ENOSPC
    monkeypatch.undo()
    assert f.names() == []  # the temporary file went
    f.close()
