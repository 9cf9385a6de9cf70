"""nrv_sim.outputs: the one output path (issue 13). Outputs only replace regular files, are
checked before any work, written to temporaries and committed together; a failure leaves
nothing and destroys nothing."""
from __future__ import annotations

import os
import shutil
import stat
import subprocess
import sys
import tempfile
from pathlib import Path

import pytest

from nrv_sim.errors import InputError
from nrv_sim.outputs import Outputs, check_output_dir, check_target, replace_file, write_text

ROOT = Path(__file__).resolve().parent.parent


def _listing(d: Path):
    return sorted(p.name for p in d.iterdir())


def test_pure_module():
    """No rclpy, no matplotlib: usable from every command and node."""
    code = ("import sys; import nrv_sim.outputs; "
            "bad = [m for m in ('rclpy', 'matplotlib') if m in sys.modules]; print(bad); sys.exit(bool(bad))")
    r = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stdout + r.stderr


def test_new_and_regular_files_are_written(tmp_path):
    p = tmp_path / "a.txt"
    write_text(p, "one\n")
    assert p.read_text() == "one\n"
    write_text(p, "two\n")
    assert p.read_text() == "two\n"
    assert _listing(tmp_path) == ["a.txt"]          # no temporaries
    um = os.umask(0)
    os.umask(um)
    assert stat.S_IMODE(p.stat().st_mode) == 0o666 & ~um


@pytest.mark.parametrize("kind, words", [
    ("dir", "is a directory"),
    ("fifo", "not a regular file"),
    ("missing_parent", "output directory does not exist"),
    ("parent_is_file", "not a directory"),
    ("empty", "empty output path"),
])
def test_refused_targets(tmp_path, kind, words):
    target = {"dir": tmp_path / "d", "fifo": tmp_path / "f", "missing_parent": tmp_path / "no" / "x",
              "parent_is_file": tmp_path / "file" / "x", "empty": ""}[kind]
    (tmp_path / "d").mkdir()
    os.mkfifo(tmp_path / "f")
    (tmp_path / "file").write_text("keep")
    before = _listing(tmp_path)
    with pytest.raises(InputError) as e:
        check_target(target, "--out")
    msg = str(e.value)
    assert "\n" not in msg and "--out" in msg and words in msg
    with pytest.raises(InputError):
        write_text(target, "x", "--out")
    assert _listing(tmp_path) == before and (tmp_path / "file").read_text() == "keep"


def test_device_refused_without_touching_it():
    """/dev/null is a character device: refused (never renamed over)."""
    with pytest.raises(InputError, match="not a regular file"):
        check_target("/dev/null", "--csv")
    with pytest.raises(InputError, match="not a regular file"):
        check_target("/dev/stdout", "--csv")     # a symlink through /proc to a stream
    assert Path("/dev/null").is_char_device()


def test_dev_full_as_root():
    if os.geteuid() != 0 or not Path("/dev/full").is_char_device():
        pytest.skip("needs root and /dev/full")
    with pytest.raises(InputError, match="not a regular file"):
        write_text("/dev/full", "x", "--csv")
    assert Path("/dev/full").is_char_device()


def _as_nobody(argv, cwd):
    """Run argv as the unprivileged user nobody (setpriv): the refusal paths that root never takes."""
    setpriv = shutil.which("setpriv")
    if setpriv is None:
        pytest.fail("setpriv (util-linux) is needed to test as a non-root user")
    pre = [] if os.geteuid() != 0 else [setpriv, "--reuid=nobody", "--regid=nogroup", "--clear-groups"]
    env = {**os.environ, "HOME": str(cwd), "NUMBA_CACHE_DIR": str(cwd / "numba")}
    return subprocess.run(pre + argv, cwd=cwd, capture_output=True, text=True, timeout=300, env=env)


def test_unwritable_directory():
    """A directory the user may not write is refused before any work, in one line. Root may write
    anywhere, so as root (CI) the check runs as the user nobody."""
    base = Path(tempfile.mkdtemp(prefix="nrv-ro-"))
    try:
        base.chmod(0o777)
        d = base / "ro"
        d.mkdir()
        d.chmod(0o555)
        code = ("from pathlib import Path; from nrv_sim.outputs import check_target; from nrv_sim.errors import InputError\n"
                "try:\n    check_target(Path('ro/x.csv'), '--csv')\nexcept InputError as e:\n    print(e)\n")
        r = _as_nobody([sys.executable, "-c", code], base)
        assert r.returncode == 0 and "not writable" in r.stdout and "--csv" in r.stdout, (r.stdout, r.stderr)
        r = _as_nobody([sys.executable, "-m", "nrv_sim", "fly", "--csv", "ro/x.csv"], base)     # the command
        lines = r.stderr.strip().splitlines()
        assert r.returncode == 2 and len(lines) == 1 and "--csv" in lines[0] and "not writable" in lines[0], r.stderr
        assert list(d.iterdir()) == []
    finally:
        for p in (base / "ro", base):
            if p.exists():
                p.chmod(0o755)
        shutil.rmtree(base)


def test_symlink_to_regular_file_writes_the_file(tmp_path):
    real = tmp_path / "real.csv"
    real.write_text("old")
    link = tmp_path / "link.csv"
    link.symlink_to(real)
    write_text(link, "new")
    assert link.is_symlink() and real.read_text() == "new"


def test_transaction_commits_together(tmp_path):
    with Outputs() as out:
        a = out.add(tmp_path / "a.csv", "--csv")
        b = out.add(tmp_path / "b.png", "--plot")
        assert a.parent == tmp_path and b.suffix == ".png"      # same dir, same suffix
        a.write_text("A")
        b.write_text("B")
        assert _listing(tmp_path) == sorted([a.name, b.name])   # nothing final before commit
    assert (tmp_path / "a.csv").read_text() == "A" and (tmp_path / "b.png").read_text() == "B"
    assert _listing(tmp_path) == ["a.csv", "b.png"]


def test_failure_leaves_nothing_and_keeps_existing(tmp_path):
    (tmp_path / "a.csv").write_text("precious")
    with pytest.raises(RuntimeError):
        with Outputs() as out:
            out.add(tmp_path / "a.csv", "--csv").write_text("half")
            out.add(tmp_path / "b.png", "--plot").write_text("half")
            raise RuntimeError("the work failed")
    assert _listing(tmp_path) == ["a.csv"] and (tmp_path / "a.csv").read_text() == "precious"


def test_unwritten_output_refuses_the_whole_commit(tmp_path):
    out = Outputs()
    out.add(tmp_path / "a.csv", "--csv").write_text("A")
    out.add(tmp_path / "b.png", "--plot")             # never written
    with pytest.raises(InputError, match="--plot.*was not written"):
        out.commit()
    assert _listing(tmp_path) == []


def test_race_target_became_a_directory(tmp_path):
    """Checked again at commit: a directory made meanwhile is not replaced, and no other output
    of the run is committed either."""
    out = Outputs()
    out.add(tmp_path / "a.csv", "--csv").write_text("A")
    out.add(tmp_path / "b.png", "--plot").write_text("B")
    (tmp_path / "b.png").mkdir()
    with pytest.raises(InputError, match="is a directory"):
        out.commit()
    assert _listing(tmp_path) == ["b.png"] and (tmp_path / "b.png").is_dir()


def test_same_target_twice(tmp_path):
    out = Outputs()
    out.add(tmp_path / "a.csv", "--csv")
    with pytest.raises(InputError, match="also given"):
        out.add(tmp_path / "a.csv", "--plot")


def test_replace_file_rechecks(tmp_path):
    tmp = tmp_path / "t"
    tmp.write_text("x")
    (tmp_path / "d").mkdir()
    with pytest.raises(InputError):
        replace_file(tmp, tmp_path / "d")
    assert not tmp.exists() and (tmp_path / "d").is_dir()


def test_check_output_dir(tmp_path):
    (tmp_path / "f").write_text("x")
    (tmp_path / "bag").mkdir()
    assert check_output_dir(tmp_path / "new", "--out") == tmp_path / "new"
    assert check_output_dir(tmp_path / "bag", "--out") == tmp_path / "bag"
    with pytest.raises(InputError, match="not a directory"):
        check_output_dir(tmp_path / "f", "--out")
    with pytest.raises(InputError, match="already exists"):
        check_output_dir(tmp_path / "bag", "--bag", must_not_exist=True)
    with pytest.raises(InputError, match="parent directory does not exist"):
        check_output_dir(tmp_path / "no" / "x", "--out")


def test_every_writer_uses_the_helper():
    """No private atomic-write copies left: os.replace / tempfile.mkstemp / Path.replace
    appear only in nrv_sim/outputs.py."""
    hits = []
    for pkg in ("nrv", "nrv_sim", "nrv_design", "nrv_timers", "nrv_ros"):   # nrv_bag: its own (imports nothing of ours)
        for f in (ROOT / pkg).rglob("*.py"):
            if f.name == "outputs.py":
                continue
            text = f.read_text()
            for needle in ("os.replace(", "mkstemp(", "tmp.replace(", "os.rename("):
                if needle in text:
                    hits.append(f"{pkg}/{f.name}: {needle}")
    assert not hits, hits
