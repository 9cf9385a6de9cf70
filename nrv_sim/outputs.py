"""The one output path of the project: atomic files, checked before any work.

Rules (README "Bad input"):

* An output only ever replaces a *regular file* (or takes a new name). A directory, a device
  (``/dev/full``, ``/dev/null``), a pipe or a socket at the target, a missing or unwritable
  output directory: :class:`~nrv_sim.errors.InputError` (one line, exit status 2) from
  :func:`check_target`, which the commands call before they start any work.
* Every output is written to a temporary file next to its target (same directory, so the
  rename is atomic), flushed to disk, and renamed over the target only when it is complete.
* :class:`Outputs` stages several outputs of one run and commits them together: all
  temporaries are written and checked first, then renamed; when anything fails (an exception,
  Ctrl-C) every temporary is removed, so a failing run leaves nothing it did not finish and
  never destroys an existing file.

Pure module: no rclpy, no matplotlib.
"""
from __future__ import annotations

import os
import secrets
import stat
from pathlib import Path

from .errors import InputError

__all__ = ["check_target", "check_output_dir", "Outputs", "write_text", "write_bytes", "write_with",
           "replace_file"]


def _umask_mode() -> int:
    um = os.umask(0)
    os.umask(um)
    return 0o666 & ~um


def _err(path, what, reason):
    """InputError naming the option (``--csv = 'a.csv'``) or, without one, the file."""
    if what is None:
        return InputError(path, None, None, reason)
    return InputError(None, what, str(path), reason)


def _through_dev_or_proc(p: Path) -> bool:
    """Does the path (or any symlink on the way) name something in /dev (but /dev/shm) or /proc?"""
    q = Path(os.path.abspath(p))
    for _ in range(40):
        s = str(q)
        if (s.startswith("/dev/") and not s.startswith("/dev/shm/")) or s.startswith("/proc/"):
            return True
        if not q.is_symlink():
            return False
        q = Path(os.path.normpath(q.parent / os.readlink(q)))
    return True


def check_target(path, what: str | None = None, suffix: str | None = None) -> Path:
    """Check that ``path`` may be written as an output file; returns the path to write
    (a symlink to a regular file resolves to that file). Raises InputError when the target is a
    directory, a device or another non-regular file, or its directory is missing or unwritable."""
    if path is None or str(path) == "":
        raise _err(path, what, "empty output path")
    p = Path(path)
    if "\x00" in str(p):
        raise _err(path, what, "NUL character in the output path")
    if _through_dev_or_proc(p):      # /dev/stdout -> /proc/self/fd/1 -> a terminal, pipe or file
        raise _err(path, what, "is not a regular file (a device or stream is never replaced)")
    if p.is_symlink():
        p = Path(os.path.realpath(p))
    try:
        st = os.stat(p)
    except FileNotFoundError:
        st = None
    except NotADirectoryError:
        raise _err(path, what, "a parent of the output path is not a directory") from None
    except OSError as e:
        raise _err(path, what, f"cannot access ({e.strerror})") from None
    if st is not None:
        if stat.S_ISDIR(st.st_mode):
            raise _err(path, what, "is a directory (an output file only replaces a regular file)")
        if not stat.S_ISREG(st.st_mode):
            raise _err(path, what, "is not a regular file (a device, pipe or socket is never replaced)")
    if suffix is not None and p.suffix.lower() != suffix:
        raise _err(path, what, f"the file name must end in {suffix}")
    parent = p.parent if str(p.parent) else Path(".")
    try:
        pst = os.stat(parent)
    except FileNotFoundError:
        raise _err(path, what, "output directory does not exist") from None
    except NotADirectoryError:
        raise _err(path, what, "a parent of the output path is not a directory") from None
    except OSError as e:
        raise _err(path, what, f"cannot access the output directory ({e.strerror})") from None
    if not stat.S_ISDIR(pst.st_mode):
        raise _err(path, what, "output directory does not exist")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise _err(path, what, "output directory is not writable")
    return p


def check_output_dir(path, what: str | None = None, *, must_not_exist: bool = False) -> Path:
    """Check an output *directory* (a report or bag folder): it may exist as a directory (unless
    ``must_not_exist``) or be created in an existing, writable parent. Raises InputError."""
    if path is None or str(path) == "":
        raise _err(path, what, "empty output path")
    p = Path(path)
    if p.exists() or p.is_symlink():
        if not p.is_dir():
            raise _err(path, what, "exists and is not a directory")
        if must_not_exist:
            raise _err(path, what, "already exists (never replaced)")
        if not os.access(p, os.W_OK | os.X_OK):
            raise _err(path, what, "directory is not writable")
        return p
    parent = p.parent if str(p.parent) else Path(".")
    if not parent.is_dir():
        raise _err(path, what, "parent directory does not exist")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise _err(path, what, "parent directory is not writable")
    return p


def _fsync(path: Path):
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def replace_file(tmp, final, what: str | None = None) -> Path:
    """Rename the complete file ``tmp`` over ``final`` (atomic), re-checking at the last moment
    that ``final`` is still a regular file or absent (no race replaces a device or directory).
    On refusal ``tmp`` is removed."""
    tmp, final = Path(tmp), Path(final)
    try:
        final = check_target(final, what)
        os.replace(tmp, final)
    except InputError:
        tmp.unlink(missing_ok=True)
        raise
    except OSError as e:
        tmp.unlink(missing_ok=True)
        raise _err(final, what, f"cannot write ({e.strerror})") from None
    return final


class Outputs:
    """The outputs of one run, committed together.

    >>> with Outputs() as out:                 # doctest: +SKIP
    ...     csv_tmp = out.add("a.csv", "--csv")  # checked now, before any work
    ...     png_tmp = out.add("a.png", "--plot")
    ...     ... work, then write csv_tmp and png_tmp ...
    # leaving the block normally commits both; an exception removes both temporaries

    ``add`` checks the target (:func:`check_target`) and returns the temporary path to write
    (next to the target, same suffix, so writers that infer the format from the name work).
    """

    def __init__(self):
        self._staged: list[tuple[Path, Path, str | None]] = []
        self._done = False

    def add(self, path, what: str | None = None, suffix: str | None = None) -> Path:
        final = check_target(path, what, suffix)
        for _, f, w in self._staged:
            if os.path.abspath(f) == os.path.abspath(final):
                raise _err(path, what, f"the same file is also given as {w or f}")
        tmp = final.with_name(f".{final.name}.{os.getpid()}.{secrets.token_hex(4)}.tmp{final.suffix}")
        self._staged.append((tmp, final, what))
        return tmp

    def commit(self) -> list[Path]:
        """Check every temporary was written, flush them to disk, then rename them all."""
        if self._done:
            return [f for _, f, _ in self._staged]
        mode = _umask_mode()
        try:
            for tmp, final, what in self._staged:
                if not tmp.is_file():
                    raise _err(final, what, "was not written")
                try:
                    os.chmod(tmp, mode)
                    _fsync(tmp)
                except OSError as e:
                    raise _err(final, what, f"cannot write ({e.strerror})") from None
                check_target(final, what)      # still a regular file or absent
            for tmp, final, what in self._staged:
                replace_file(tmp, final, what)
        except BaseException:
            self.discard()
            raise
        self._done = True
        return [f for _, f, _ in self._staged]

    def discard(self) -> None:
        """Remove every temporary (idempotent)."""
        for tmp, _, _ in self._staged:
            try:
                tmp.unlink(missing_ok=True)
            except OSError:
                pass
        self._done = True

    def __enter__(self) -> "Outputs":
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is None:
            self.commit()
        else:
            self.discard()


def write_with(path, writer, what: str | None = None) -> Path:
    """One atomic output: ``writer(tmp_path)`` writes the content, then it is committed."""
    out = Outputs()
    tmp = out.add(path, what)
    try:
        writer(tmp)
    except OSError as e:
        out.discard()
        raise _err(path, what, f"cannot write ({e.strerror})") from None
    except BaseException:
        out.discard()
        raise
    return out.commit()[0]


def write_text(path, text: str, what: str | None = None, encoding: str = "utf-8") -> Path:
    return write_with(path, lambda t: Path(t).write_text(text, encoding=encoding), what)


def write_bytes(path, data: bytes, what: str | None = None) -> Path:
    return write_with(path, lambda t: Path(t).write_bytes(data), what)
