"""Output files written whole or not at all (drake_push.files): no
temporary left on failure, stale temporaries of killed writers ignored and
cleaned, names that fit the file system, and the checks made before a run."""

from __future__ import annotations

import os
import re
import time

import pytest

from drake_push.files import (
    STALE_AFTER_S,
    OutputPathError,
    check_output_path,
    same_file,
    temporary_affixes,
    write_atomically,
    write_text_atomically,
)

pytestmark = pytest.mark.quick  # the first check (pytest -m quick): every layer in under 2 minutes


def test_a_failed_write_leaves_the_old_file_and_no_temporary(tmp_path):
    out = tmp_path / "out.json"
    out.write_text("old")

    def fail(target: str) -> None:
        with open(target, "w") as stream:
            stream.write("half")
        raise OSError("disk full")

    with pytest.raises(OSError, match="disk full"):
        write_atomically(out, fail)
    assert out.read_text() == "old" and list(tmp_path.iterdir()) == [out]


def test_an_interrupted_write_leaves_no_temporary(tmp_path):
    out = tmp_path / "out.json"

    def interrupt(target: str) -> None:
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        write_atomically(out, interrupt)
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("length", [6, 200, 240, 250, 255])
@pytest.mark.parametrize("letter", ["x", "é"])
def test_any_name_the_file_system_takes_can_be_written(tmp_path, length, letter):
    """The temporary's name (a dot, the name, 8 random characters and the
    suffix) stays under 255 bytes, hashed when the name is too long."""
    width = len(letter.encode())
    name = letter * ((length - 5) // width) + "x" * ((length - 5) % width) + ".json"
    assert len(os.fsencode(name)) == length
    out = tmp_path / name
    seen = []
    write_atomically(out, lambda target: (seen.append(target), open(target, "w").write("{}")))
    assert out.read_text() == "{}" and list(tmp_path.iterdir()) == [out]
    temporary = os.path.basename(seen[0])
    assert len(os.fsencode(temporary)) <= 255 and temporary.startswith(".")
    assert temporary.endswith(".json")  # np.savez adds .npz to names without it


def test_the_same_long_name_always_gets_the_same_prefix():
    name = "y" * 251 + ".npz"
    assert temporary_affixes(name) == temporary_affixes("/elsewhere/" + name)
    assert temporary_affixes(name) != temporary_affixes("z" * 251 + ".npz")


def _temporary(folder, name, age_s, random="abcd_123"):
    prefix, suffix = temporary_affixes(folder / name)
    path = folder / f"{prefix}{random}{suffix}"
    path.write_bytes(b"")
    stamp = time.time() - age_s
    os.utime(path, (stamp, stamp))
    return path


@pytest.mark.parametrize("name", ["rules.npz", "r" * 250 + ".npz"])
def test_stale_temporaries_are_removed_and_young_ones_kept(tmp_path, name):
    """A writer killed before its rename left a 0-byte temporary: the next
    write of that file removes it once it is old, and leaves alone a young
    one (another writer's, still at work) and every other file."""
    stale = _temporary(tmp_path, name, STALE_AFTER_S + 60)
    young = _temporary(tmp_path, name, 5, random="efgh_456")
    other = _temporary(tmp_path, "other.npz", STALE_AFTER_S + 60)
    write_text_atomically(tmp_path / name, "new")
    assert not stale.exists() and young.exists() and other.exists()
    assert (tmp_path / name).read_text() == "new"


def test_a_symbolic_link_is_kept_and_its_target_written(tmp_path):
    (tmp_path / "real").mkdir()
    real = tmp_path / "real" / "out.json"
    real.write_text("old")
    link = tmp_path / "link.json"
    link.symlink_to(real)
    write_text_atomically(link, "new")
    assert link.is_symlink() and real.read_text() == "new"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["link.json", "real"]


@pytest.mark.parametrize(
    "make, message",
    [
        (lambda d: d, "is a folder"),
        (lambda d: d / "missing" / "out.json", "does not exist"),
        (lambda d: d / ("a" * 256), "the file name is too long (256 bytes; at most 255)"),
        (lambda d: d / "missing" / ("a" * 300), "the file name is too long"),
        (lambda d: "", "an empty file name"),
        (lambda d: "/dev/null", "not a regular file"),
    ],
    ids=["folder", "no-folder", "long-name", "long-name-no-folder", "empty", "device"],
)
def test_outputs_that_cannot_be_written_are_refused_beforehand(tmp_path, make, message):
    with pytest.raises(OutputPathError, match=re.escape(message)):
        check_output_path(make(tmp_path))


def test_a_lock_file_beside_the_output_must_fit_too(tmp_path):
    out = tmp_path / ("r" * 250 + ".npz")  # 254 bytes: fits, but not with ".lock"
    assert check_output_path(out) == out
    with pytest.raises(OutputPathError, match="and 5 for its lock file"):
        check_output_path(out, reserve=len(".lock"))


@pytest.mark.skipif(os.geteuid() == 0, reason="root writes anywhere")
def test_a_read_only_folder_is_refused(tmp_path):
    folder = tmp_path / "ro"
    folder.mkdir()
    folder.chmod(0o555)
    try:
        with pytest.raises(OutputPathError, match="is not writable"):
            check_output_path(folder / "out.json")
    finally:
        folder.chmod(0o755)


def test_same_file_sees_through_links_and_spellings(tmp_path):
    a = tmp_path / "a.yaml"
    a.write_text("x")
    (tmp_path / "hard.yaml").hardlink_to(a)
    (tmp_path / "soft.yaml").symlink_to(a)
    assert same_file(a, tmp_path / "hard.yaml") and same_file(a, tmp_path / "soft.yaml")
    assert same_file(a, tmp_path / "sub" / ".." / "a.yaml")
    assert same_file(tmp_path / "new.json", tmp_path / "." / "new.json")  # neither exists
    assert not same_file(a, tmp_path / "b.yaml")
