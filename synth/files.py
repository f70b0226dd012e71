"""Output files written atomically, and output paths checked before any long run.

Shared by the synthesis flow (Verilog, the Quartus plan, estimates) and the command line
(:mod:`sim.io` re-exports it): a file is written to a temporary name beside its target and renamed into
place only when complete, so a failure never leaves half a file; an output directory is built under a
temporary name and appears only when complete (:func:`atomic_dir`). A path that cannot be written
raises :class:`OutputError` with a one-line message, before the work (:func:`check_writable`,
:func:`check_dir`: they really write a temporary file there) or at write time.
"""

from __future__ import annotations

import contextlib
import os
import pathlib
import shutil
import tempfile

__all__ = ["OutputError", "check_writable", "check_dir", "atomic_output", "atomic_dir"]


class OutputError(Exception):
    """An output file or directory that cannot be written (the message says which and why)."""


def _probe(directory, what) -> None:
    """Create and remove a temporary file in ``directory``: the one reliable test that it can be written.

    ``os.access`` is not one: as root it says yes for /proc and for a directory another mount makes
    read-only to the writer, and the failure then comes at write time, after the work."""
    try:
        fd, tmp = tempfile.mkstemp(prefix=".siftrtl-probe.", dir=str(directory))
    except OSError as e:
        raise OutputError(f"{what}: cannot write in directory {directory} ({e.strerror or e})") from None
    os.close(fd)
    os.unlink(tmp)


def _check_target(path) -> pathlib.Path:
    """The checks of :func:`check_writable` that create nothing."""
    p = pathlib.Path(path)
    parent = p.parent if str(p.parent) else pathlib.Path(".")
    if p.is_dir():
        raise OutputError(f"{path}: is a directory")
    if p.exists() and not p.is_file():
        # the rename into place would replace a device or a pipe (/dev/null, /dev/stdout) by a file
        raise OutputError(f"{path}: is not a regular file (outputs are written to a temporary file and renamed)")
    if not parent.is_dir():
        raise OutputError(f"{path}: directory {parent} does not exist")
    return p


def check_writable(path) -> pathlib.Path:
    """Fail early (before any long run) when ``path`` cannot be written: a temporary file is created and
    removed beside it, as :func:`atomic_output` will do."""
    p = _check_target(path)
    _probe(p.parent if str(p.parent) else pathlib.Path("."), path)
    return p


@contextlib.contextmanager
def atomic_output(path, mode="w"):
    """Yield a temporary path beside ``path``; move it onto ``path`` only if the block succeeds.

    The temporary name keeps the extension of ``path`` (matplotlib and other writers choose the format
    from it). An ``OSError`` while writing or renaming (a full disk, a directory gone) becomes
    :class:`OutputError`; on any failure the temporary file is removed and ``path`` is untouched."""
    p = _check_target(path)
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{p.name}.", suffix=p.suffix or ".tmp", dir=str(p.parent or "."))
    except OSError as e:
        raise OutputError(f"{path}: cannot write in directory {p.parent} ({e.strerror or e})") from None
    os.close(fd)
    try:
        yield tmp
        um = os.umask(0)
        os.umask(um)
        os.chmod(tmp, 0o666 & ~um)   # mkstemp makes 0600; give the file the permissions open() would
        os.replace(tmp, p)
    except OSError as e:
        raise OutputError(f"{path}: cannot write ({e.strerror or e})") from None
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)


def _existing_ancestor(out: pathlib.Path, what) -> pathlib.Path:
    """The nearest ancestor of ``out`` that exists; it must be a directory."""
    anc = out.parent
    while not anc.exists() and anc != anc.parent:
        anc = anc.parent
    if not anc.is_dir():
        raise OutputError(f"{what}: cannot create directory ({anc} is not a directory)")
    return anc


def check_dir(out_dir) -> pathlib.Path:
    """Fail with :class:`OutputError` when ``out_dir`` cannot be, or be made, a writable directory.

    Creates nothing (a temporary file is made and removed where :func:`atomic_dir` will build), so a
    mistake found later leaves no empty directory behind."""
    out = pathlib.Path(out_dir)
    if out.exists() and not out.is_dir():
        raise OutputError(f"{out_dir}: exists and is not a directory")
    _probe(out if out.is_dir() else _existing_ancestor(out, out_dir), out_dir)
    return out


def _merge(src: pathlib.Path, dst: pathlib.Path, what) -> None:
    """Move every file under ``src`` to the same place under ``dst``, each by one rename."""
    for f in sorted(q for q in src.rglob("*") if not q.is_dir()):
        target = dst / f.relative_to(src)
        if target.is_dir():
            raise OutputError(f"{what}: {target} is a directory")
        target.parent.mkdir(parents=True, exist_ok=True)
        os.replace(f, target)


@contextlib.contextmanager
def atomic_dir(out_dir):
    """Yield a temporary directory to build ``out_dir`` in; it appears only when the block succeeds.

    A new ``out_dir`` is built beside its final place (in its nearest existing ancestor, on the same
    file system) and renamed into place, with any missing parents; into an existing ``out_dir`` the
    files are built in a hidden directory inside it and each renamed into place at the end. On any
    failure the temporary directory is removed: no empty or partial directory is left."""
    out = check_dir(out_dir)
    exists = out.is_dir()
    base = out if exists else _existing_ancestor(out, out_dir)
    try:
        tmp = pathlib.Path(tempfile.mkdtemp(prefix=f".{out.name or 'out'}.", suffix=".tmp", dir=str(base)))
    except OSError as e:
        raise OutputError(f"{out_dir}: cannot write in directory {base} ({e.strerror or e})") from None
    try:
        yield tmp
        um = os.umask(0)
        os.umask(um)
        os.chmod(tmp, 0o777 & ~um)   # mkdtemp makes 0700; give the directory the permissions mkdir would
        if not exists:
            out.parent.mkdir(parents=True, exist_ok=True)
            try:
                os.rename(tmp, out)
            except OSError:
                if not out.is_dir():     # anything but "someone made it meanwhile"
                    raise
        if tmp.exists():
            _merge(tmp, out, out_dir)
    except OSError as e:
        raise OutputError(f"{out_dir}: cannot write ({e.strerror or e})") from None
    finally:
        if tmp.exists():
            shutil.rmtree(tmp, ignore_errors=True)
