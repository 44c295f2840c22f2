"""Outputs that cannot destroy inputs, and are always complete.

The rules every command's output follows:

* ``check_output`` refuses, before anything is written, an output that is an input, lies inside
  an input or contains one (after resolving symlinks); an existing output without ``overwrite``;
  a file where a folder is expected and the reverse; a missing parent folder.
* ``atomic_path`` (files) writes to a temporary that is unique to the process in the output's
  folder, fsyncs it and renames it over the output: a reader (or a concurrent writer, or a crash
  at any moment) sees the previous complete file or the new complete one, never a partial one.
* ``atomic_dir`` (folders) builds the whole folder under a unique hidden name beside the output
  and moves it into place; a previous output is moved aside under a unique name, then removed.

A Ctrl-C that a library swallowed (an interrupt raised inside a weakref callback is ignored by
Python) is still honoured: the entry point's handler records it, and no output is published once
it was seen (``racecli.interrupts``).
"""

from __future__ import annotations

import contextlib
import glob
import os
import shutil
import tempfile
from collections.abc import Iterable, Iterator
from pathlib import Path

from racecli import interrupts
from racecli.errors import InputError, OutputExistsError

KINDS = ("file", "dir")


def _resolved(p: str | Path) -> Path:
    return Path(os.path.abspath(Path(p).expanduser())).resolve(strict=False)


def _flatten(inputs) -> list[Path]:
    out = []
    for i in inputs or ():
        if i is None:
            continue
        if isinstance(i, (list, tuple)):
            out += _flatten(i)
        else:
            out.append(Path(i))
    return out


def check_not_input(path: str | Path, inputs: Iterable, what: str = "output") -> Path:
    """Refuse an output that equals, contains or lies inside any input (symlinks resolved)."""
    out = _resolved(path)
    for i in _flatten(inputs):
        src = _resolved(i)
        if src == out:
            raise InputError(f"{what} {path} is the input {i}; inputs are never modified or replaced")
        if src in out.parents:
            raise InputError(f"{what} {path} lies inside the input {i}; write it outside every input")
        if out in src.parents:
            raise InputError(f"{what} {path} contains the input {i}; choose an output that holds no input")
    return out


def check_output(path: str | Path, overwrite: bool, inputs: Iterable = (), kind: str = "file") -> Path:
    """Check an output before anything is written (see the module docstring); returns ``Path(path)``."""
    if kind not in KINDS:
        raise ValueError(f"kind must be one of {KINDS}")
    if not str(path).strip():
        raise InputError("output path is empty")
    path = Path(path)
    check_not_input(path, inputs)
    parent = path.parent if str(path.parent) else Path(".")
    if not parent.exists():
        raise InputError(f"output folder {parent} does not exist")
    if not parent.is_dir():
        raise InputError(f"output folder {parent} is not a folder")
    if path.exists() or path.is_symlink():
        if kind == "file" and path.is_dir():
            raise InputError(f"output {path} is an existing folder; expected a file path")
        if kind == "dir" and not path.is_dir():
            raise InputError(f"output {path} is an existing file; expected a folder path")
        if not overwrite:
            raise OutputExistsError(path)
        if path.is_symlink():
            raise InputError(f"output {path} is a symbolic link; race replaces only plain files and folders")
    return path


def _fsync_file(path: Path) -> None:
    with open(path, "rb+") as fh:
        os.fsync(fh.fileno())


def _fsync_dir(path: Path) -> None:
    with contextlib.suppress(OSError):
        fd = os.open(path, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)


def _ordinary_permissions(path: Path, mode: int) -> None:
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(path, mode & ~umask)  # mkstemp/mkdtemp make 0600/0700; outputs get ordinary permissions


def temp_file_beside(path: Path, suffix: str | None = None) -> Path:
    """A new empty file, unique to this call, in ``path``'s folder (hidden name)."""
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=suffix or (path.suffix + ".tmp"), dir=path.parent or ".")
    os.close(fd)
    _ordinary_permissions(Path(tmp), 0o666)
    return Path(tmp)


def temporaries_of(path: str | Path) -> set[Path]:
    """The hidden temporaries that writers of ``path`` create beside it (``temp_file_beside``,
    ``atomic_dir``): a worker killed mid-write leaves one behind, and only the process that ran the
    worker can tell it is stale (see ``sweep_temporaries``)."""
    path = Path(path)
    parent = path.parent if str(path.parent) else Path(".")
    if not parent.is_dir():
        return set()
    return {q for q in parent.glob(f".{glob.escape(path.name)}.*") if q.name.endswith((".partial", ".tmp", ".old"))}


class sweep_temporaries(contextlib.AbstractContextManager):
    """Around a parallel run whose workers write ``paths``: on exit (also on error), remove the
    temporaries of those paths that appeared during the run. Every worker of the run has ended by
    then, so such a file is what a killed worker left, never a live writer's."""

    def __init__(self, paths: Iterable):
        self._paths = [Path(p) for p in paths if p is not None]
        self._before = set().union(*(temporaries_of(p) for p in self._paths)) if self._paths else set()

    def __exit__(self, *exc):
        for p in self._paths:
            for q in temporaries_of(p) - self._before:
                if q.is_dir() and not q.is_symlink():
                    shutil.rmtree(q, ignore_errors=True)
                else:
                    with contextlib.suppress(FileNotFoundError):
                        q.unlink()
        return False


def commit_file(tmp: Path, path: Path, overwrite: bool) -> None:
    """fsync ``tmp`` and rename it over ``path`` (after a last interrupt and existence check)."""
    interrupts.check()
    _fsync_file(tmp)
    if (path.exists() or path.is_symlink()) and not overwrite:  # appeared meanwhile
        raise OutputExistsError(path)
    if path.is_dir() and not path.is_symlink():
        raise InputError(f"output {path} is an existing folder; expected a file path")
    os.replace(tmp, path)
    _fsync_dir(path.parent if str(path.parent) else Path("."))


@contextlib.contextmanager
def atomic_path(path: str | Path, overwrite: bool = False, suffix: str | None = None,
                inputs: Iterable = ()) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; on success it replaces ``path`` atomically, on any
    error (or KeyboardInterrupt) it is deleted, so no partial output is ever left at ``path``."""
    path = check_output(path, overwrite, inputs)
    tmp = temp_file_beside(path, suffix)
    try:
        yield tmp
        commit_file(tmp, path, overwrite)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            tmp.unlink()
        raise


@contextlib.contextmanager
def atomic_dir(path: str | Path, overwrite: bool = False, inputs: Iterable = (), create: bool = True) -> Iterator[Path]:
    """Yield a staging folder beside ``path`` (``create=False``: a path inside a fresh hidden folder,
    not yet created, for tools that refuse existing folders); on success it becomes ``path``, on any
    error it is removed. An existing output (only with ``overwrite``) is replaced whole."""
    path = check_output(path, overwrite, inputs, kind="dir")
    holder = Path(tempfile.mkdtemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent or "."))
    staged = holder if create else holder / path.name
    try:
        yield staged
        interrupts.check()
        if not staged.is_dir():
            raise RuntimeError(f"nothing was written to the staging folder {staged}")
        _ordinary_permissions(staged, 0o777)
        publish_dir(staged, path, overwrite)
    finally:
        shutil.rmtree(holder, ignore_errors=True)


def _exchange(a: Path, b: Path) -> bool:
    """Swap two paths atomically (Linux renameat2 RENAME_EXCHANGE); False where unsupported."""
    import ctypes
    import errno
    import sys

    if not sys.platform.startswith("linux"):
        return False
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        fn = libc.renameat2
    except (OSError, AttributeError):
        return False
    fn.argtypes = [ctypes.c_int, ctypes.c_char_p, ctypes.c_int, ctypes.c_char_p, ctypes.c_uint]
    at_fdcwd, rename_exchange = -100, 2
    if fn(at_fdcwd, os.fsencode(a), at_fdcwd, os.fsencode(b), rename_exchange) == 0:
        return True
    err = ctypes.get_errno()
    if err in (errno.EINVAL, errno.ENOSYS, errno.EOPNOTSUPP, errno.EXDEV):
        return False
    raise OSError(err, os.strerror(err), str(b))


def publish_dir(staged: Path, path: Path, overwrite: bool) -> None:
    """Move the finished folder ``staged`` to ``path``. A previous ``path`` (only with
    ``overwrite``) is swapped out in one atomic step where the OS allows (so a reader, a concurrent
    writer or a crash sees the old folder or the new one, never neither), else moved aside under a
    unique hidden name first; the old folder is then removed."""
    import errno

    for _ in range(5):  # a concurrent writer may publish between our check and our rename
        if not (path.exists() or path.is_symlink()):
            try:
                os.replace(staged, path)
                break
            except OSError as exc:
                if exc.errno not in (errno.ENOTEMPTY, errno.EEXIST):
                    raise
        if not overwrite:
            raise OutputExistsError(path)
        if path.is_symlink() or not path.is_dir():
            raise InputError(f"output {path} is no longer a folder; another program replaced it meanwhile")
        if _exchange(staged, path):
            shutil.rmtree(staged, ignore_errors=True)  # staged now holds the previous output
            break
        aside = Path(tempfile.mkdtemp(prefix=f".{path.name}.", suffix=".old", dir=path.parent or "."))
        try:
            os.replace(path, aside / "old")
            os.replace(staged, path)
            break
        except FileNotFoundError:
            continue  # another writer moved it meanwhile: try again
        finally:
            shutil.rmtree(aside, ignore_errors=True)
    else:
        raise InputError(f"output {path} kept changing while it was written (another process writing it?)")
    _fsync_dir(path.parent if str(path.parent) else Path("."))


def write_text_atomic(path: str | Path, text: str, overwrite: bool = False, inputs: Iterable = ()) -> Path:
    with atomic_path(path, overwrite, inputs=inputs) as tmp:
        tmp.write_text(text)
    return Path(path)


def sha256_file(path: str | Path) -> str:
    """Streaming sha256 of a file (provenance of inputs)."""
    import hashlib

    with open(path, "rb") as fh:
        return hashlib.file_digest(fh, "sha256").hexdigest()
