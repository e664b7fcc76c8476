"""Writing files so that a reader never sees half of one, nor a mix of two runs.

* :func:`atomic_write` writes one file: a temporary file beside the target, flushed and
  fsynced, then ``os.replace``. An interrupted or failed write leaves either the old file or
  the complete new one, and no temporary file.
* :class:`OutputSet` writes a set of files (the figures and missions of one ``plan`` run)
  into a fresh temporary folder beside the target folder, then moves them in together with
  a manifest, and removes the older files of the set that this run did not produce. By
  default it replaces or removes only the files the folder's manifest lists, as they were
  written: any other file in its way is refused, never overwritten.
* :func:`check_output_dir`, :func:`check_output_file` and :func:`check_output_set` refuse a
  bad ``--out`` before any work is done.

Conventions that hold for every file written here:

Modes
    A new file gets the mode the umask gives (0644 under the usual 022), as ``open`` would
    create it; a file that is replaced keeps its mode.
Symbolic links
    A link at the target is replaced by the new regular file; the file it pointed to is left
    untouched. uavpath so never writes to a file other than the path it is given (a link left
    in an output folder cannot redirect a write), and a set of outputs stays in one folder,
    where it can be swapped in as a whole. The target folder itself may be a link to a
    folder: the files go into the folder it points to.
Special files
    A target that is a character device, a FIFO or a socket (``/dev/null``, a pipe) cannot
    be replaced by a rename; it is written in place.
Errors
    An ``OSError`` names the target (not the temporary file), so that one line such as
    ``out/astar.plan: No space left on device`` says what failed.
Interruption
    SIGINT and SIGTERM (when a Python handler, such as the CLI's, turns them into
    ``KeyboardInterrupt``) are held back for the few system calls that create, rename or
    remove temporary files, so that the cleanup in ``finally`` always knows what to remove;
    they are delivered right after. SIGKILL cannot be held: a commit cut short by it is
    undone (or, when its manifest was in, finished) by the next set written into that
    folder, or :func:`check_output_set` of it, with a :class:`RestoredWarning`.
"""

from __future__ import annotations

import contextlib
import errno
import glob
import hashlib
import json
import os
import secrets
import shutil
import signal
import socket
import stat
import tempfile
import threading
import warnings
from collections.abc import Callable, Iterable, Iterator, Mapping
from pathlib import Path
from types import TracebackType
from typing import IO, Any

from .errors import UavpathError

try:  # a lock against a second run committing into the same folder at the same moment
    import fcntl
except ImportError:  # pragma: no cover - not on POSIX
    fcntl = None  # type: ignore[assignment]

__all__ = [
    "RestoredWarning",
    "atomic_write",
    "atomic_write_text",
    "OutputSet",
    "check_output_dir",
    "check_output_file",
    "check_output_set",
]

_SIGNALS = tuple(s for s in (signal.SIGINT, getattr(signal, "SIGTERM", None)) if s is not None)


class _Fatal(BaseException):
    """A held-back signal whose action is the default one (SIGTERM without a handler: the
    process ends); raised inside the hold so that the caller can undo its work first."""

    def __init__(self, sig: int) -> None:
        super().__init__(sig)
        self.sig = sig


class _Held:
    """The signals that arrived during a :func:`_signals_held` block."""

    def __init__(self) -> None:
        self.pending: list[int] = []
        self.saved: dict[int, Any] = {}

    def deliver(self) -> None:
        """Act on the signals that arrived, now, inside the hold: call their handlers (the
        CLI's raises ``KeyboardInterrupt``), or raise :class:`_Fatal` for a default action.

        A caller calls it where an exception can still be undone; those not delivered here
        are delivered when the block ends.
        """
        while self.pending:
            sig = self.pending.pop(0)
            handler = self.saved.get(sig)
            if callable(handler):
                handler(sig, None)
            else:
                raise _Fatal(sig)


@contextlib.contextmanager
def _signals_held() -> Iterator[_Held]:
    """Hold back SIGINT and SIGTERM for the block, then deliver those that arrived.

    Outside the main thread, where Python runs no signal handler, this does nothing.
    """
    held = _Held()
    if threading.current_thread() is not threading.main_thread():
        yield held
        return
    fatal = None
    try:
        for sig in _SIGNALS:
            handler = signal.getsignal(sig)
            if handler in (signal.SIG_IGN, None):  # ignored, or a handler not set by Python
                continue
            held.saved[sig] = handler
            signal.signal(sig, lambda s, _frame: held.pending.append(s))
        yield held
    except _Fatal as e:
        fatal = e.sig
    finally:
        for sig, handler in held.saved.items():
            signal.signal(sig, handler)
        # raise_signal runs the restored handler at once: the CLI's raises KeyboardInterrupt,
        # the default SIGTERM action ends the process, as it would have without the hold.
        for sig in dict.fromkeys([*held.pending, *([] if fatal is None else [fatal])]):
            signal.raise_signal(sig)
    if fatal is not None:  # the default action did not end the process (it was changed)
        raise KeyboardInterrupt


def _named(e: OSError, path: Path, tmp: str | None = None, *, always: bool = False) -> OSError:
    """``e`` naming ``path`` when it names no file or the temporary one ``tmp`` (or
    ``always``): the user should read which of their files failed, not a temporary name."""
    if not always and e.filename is not None and str(e.filename) != tmp:
        return e
    out = OSError(e.errno, e.strerror or os.strerror(e.errno or 0), str(path))
    out.__cause__ = e
    return out


def _dir_error(path: Path) -> OSError:
    if path.is_dir():
        return IsADirectoryError(errno.EISDIR, "is a directory", str(path))
    return NotADirectoryError(errno.ENOTDIR, "is a file, not a directory", str(path))


def _first_existing(path: Path) -> Path | None:
    for p in (path, *path.parents):
        if os.path.lexists(p):
            return p
    return None


#: At most this many bytes of a target's name go into the names of its temporary file or
#: folder, so that ``.NAME.XXXXXXXX.tmp`` fits the 255 bytes a file name may have on the
#: usual filesystems even when NAME itself takes all of them.
_STEM_BYTES = 200


def _stem(name: str) -> str:
    """``name`` cut to :data:`_STEM_BYTES` bytes (UTF-8, on a character boundary), for the
    names of temporary files and folders derived from it."""
    b = os.fsencode(name)
    if len(b) <= _STEM_BYTES:
        return name
    return b[:_STEM_BYTES].decode("utf-8", "ignore")


def _check_name_lengths(path: Path) -> None:
    """Raise ``OSError(ENAMETOOLONG)`` naming the first part of ``path`` longer than the
    filesystem allows in a name (``NAME_MAX``, 255 bytes on the usual ones): refused
    before any work rather than when the first file is written."""
    parts = [path, *path.parents][::-1]
    for p in parts:
        n = len(os.fsencode(p.name))
        if n <= 255:
            continue
        try:
            limit = os.pathconf(_first_existing(p.parent) or ".", "PC_NAME_MAX")
        except (OSError, ValueError):
            limit = 255
        if n > limit:
            raise OSError(
                errno.ENAMETOOLONG,
                f"File name too long ({n} bytes; a name may have at most {limit} here)",
                str(p),
            )


def _check_dirs_to(path: Path) -> None:
    """Raise ``NotADirectoryError`` when the nearest existing ancestor of ``path`` (or
    ``path`` itself) is not a directory: a folder cannot be made there."""
    p = _first_existing(path)
    if p is not None and not p.is_dir():
        if p.is_symlink() and not p.exists():  # lexists, but leads nowhere
            why = f"is a dangling symbolic link (to {os.readlink(p)}), not a directory"
        elif p == path:
            why = "is a file, not a directory"
        else:
            why = "not a directory"
        raise NotADirectoryError(errno.ENOTDIR, why, str(p))


def _make_dirs(path: Path) -> list[Path]:
    """Make ``path`` and its missing parents; return the ones made, outermost first."""
    _check_dirs_to(path)
    missing = [p for p in (path, *path.parents) if not os.path.lexists(p)][::-1]
    made: list[Path] = []
    try:
        for p in missing:
            try:
                p.mkdir()
                made.append(p)
            except FileExistsError:  # made meanwhile by someone else: fine if a folder
                if not p.is_dir():
                    raise _dir_error(p) from None
    except BaseException:
        _remove_dirs(made)
        raise
    return made


def _remove_dirs(made: list[Path]) -> None:
    """Remove the folders :func:`_make_dirs` made, innermost first, where they are empty."""
    for p in reversed(made):
        with contextlib.suppress(OSError):
            p.rmdir()


def check_output_file(path: str | os.PathLike[str], *, flag: str = "--out") -> Path:
    """Refuse a path that cannot become a file, before any work is done.

    Parameters
    ----------
    path : str or path-like
        Where a file will be written.
    flag : str
        The option that gave it, for the message.

    Returns
    -------
    Path

    Raises
    ------
    UavpathError
        For the empty string, which would otherwise mean "the current folder" or nothing.
    IsADirectoryError
        When a folder of that name exists.
    NotADirectoryError
        When a parent on the path is a file.
    OSError
        ``ENAMETOOLONG``: a name on the path is longer than the filesystem allows.
    """
    if str(path) == "":
        raise UavpathError(f"{flag} must name a file, got ''")
    p = Path(path)
    _check_name_lengths(p)
    if p.is_dir():
        raise IsADirectoryError(errno.EISDIR, "is a directory", str(p))
    _check_dirs_to(p.parent)
    return p


def check_output_dir(path: str | os.PathLike[str], *, flag: str = "--out") -> Path:
    """Refuse a path that cannot become a folder, before any work is done.

    The CLI calls it for every ``--out`` that names a folder (``plan``, ``tune``,
    ``experiment``, ``report``).

    Parameters
    ----------
    path : str or path-like
        The folder that will be written into (made when missing).
    flag : str
        The option that gave it, for the message.

    Returns
    -------
    Path

    Raises
    ------
    UavpathError
        For the empty string.
    NotADirectoryError
        When ``path``, or the nearest existing folder on the way to it, is a file (or a
        dangling symbolic link).
    OSError
        ``ENAMETOOLONG``: a name on the path is longer than the filesystem allows.
    """
    if str(path) == "":
        raise UavpathError(f"{flag} must name a folder, got ''")
    p = Path(path)
    _check_name_lengths(p)
    _check_dirs_to(p)
    return p


def _create_temp(path: Path, binary: bool) -> tuple[str, IO[Any]]:
    """A new file beside ``path``, named ``.NAME.XXXX.tmp``, made with the umask's mode.

    ``open(..., "x")`` makes it as a plain ``open`` would (``tempfile.mkstemp`` would make it
    0600), and refuses a name that exists, so the random name is ours once it returns.
    """
    for _ in range(100):
        tmp = str(path.parent / f".{_stem(path.name)}.{secrets.token_hex(4)}.tmp")
        try:
            if binary:
                return tmp, open(tmp, "xb")  # closed by the caller
            return tmp, open(tmp, "x", encoding="utf-8")
        except FileExistsError:
            continue
        except OSError as e:  # read-only, no permission: name the file, not the temporary
            raise _named(e, path, tmp) from None
    raise FileExistsError(errno.EEXIST, "no free temporary name", str(path))


def _fsync_dir(path: Path) -> None:
    """Make a rename in ``path`` durable; best effort (not every system opens folders)."""
    with contextlib.suppress(OSError):
        fd = os.open(path, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)


def atomic_write(
    path: str | os.PathLike[str], write: Callable[[IO[Any]], object], *, binary: bool = False
) -> Path:
    """Write a file atomically: ``write(f)`` on a temporary file beside it, then a rename.

    Parameters
    ----------
    path : str or path-like
        The file; its folder is made when missing.
    write : callable
        Called once with the open file (text in UTF-8, or binary).
    binary : bool
        Open the file in binary mode.

    Returns
    -------
    Path
        ``path``.

    Raises
    ------
    IsADirectoryError
        When ``path`` is a folder (nothing is written).
    OSError
        When the system fails (a full disk, a read-only folder); it names ``path``. Nothing
        is left behind: the old file, if any, is unchanged.

    Notes
    -----
    A new file gets the umask's mode, a replaced file keeps its own; a symbolic link at
    ``path`` is replaced, not followed; a character device or FIFO is written in place (see
    the module's notes).
    """
    path = Path(path)
    try:
        st = os.lstat(path)
    except FileNotFoundError:
        st = None
    except OSError as e:  # ENOTDIR: a parent is a file
        raise _named(e, path) from None
    if st is not None and stat.S_ISDIR(st.st_mode):
        raise IsADirectoryError(errno.EISDIR, "is a directory", str(path))
    if st is not None and not stat.S_ISREG(st.st_mode) and not stat.S_ISLNK(st.st_mode):
        try:  # a device or a pipe: there is nothing to rename over
            with open(path, "wb") if binary else open(path, "w", encoding="utf-8") as f:
                write(f)
        except OSError as e:
            raise _named(e, path) from None
        return path
    _make_dirs(path.parent)
    tmp: str | None = None
    f: IO[Any] | None = None
    try:
        with _signals_held():
            tmp, f = _create_temp(path, binary)
        if st is not None and stat.S_ISREG(st.st_mode):
            os.chmod(f.fileno(), stat.S_IMODE(st.st_mode))
        write(f)
        f.flush()
        os.fsync(f.fileno())
        f.close()
        with _signals_held():
            os.replace(tmp, path)
            tmp = None
        _fsync_dir(path.parent)
    except OSError as e:
        raise _named(e, path, tmp) from None
    finally:
        if f is not None:
            # After a failed write (a full disk), closing tries to flush the rest of the
            # buffer and fails again: the first error is the one to report, and the
            # temporary file below must still be removed.
            with contextlib.suppress(OSError):
                f.close()
        if tmp is not None:
            with _signals_held(), contextlib.suppress(FileNotFoundError):
                os.unlink(tmp)
    return path


def atomic_write_text(path: str | os.PathLike[str], text: str) -> Path:
    """Write ``text`` to ``path`` in UTF-8 with :func:`atomic_write`."""
    return atomic_write(path, lambda f: f.write(text))


def _digest(path: Path) -> dict[str, Any]:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return {"bytes": path.stat().st_size, "sha256": h.hexdigest()}


#: Why a file in an output folder is not replaced (the ``strerror`` of the FileExistsError).
_AWAY = "move it away or write into another folder"
_NOT_LISTED = "in the way: no earlier uavpath run wrote it ({manifest} does not list it); " + _AWAY
_CHANGED = "changed since the uavpath run that wrote it (not the file {manifest} lists); " + _AWAY
_BAD_MANIFEST = "not the manifest of a uavpath run ({why}); " + _AWAY


def _listed(real: Path, manifest: str, shown: Path) -> dict[str, dict[str, Any]]:
    """The files the manifest in folder ``real`` lists (name -> its size and SHA-256); empty
    without a manifest.

    Raises
    ------
    FileExistsError
        A file of the manifest's name that is not one (unreadable, not JSON, no ``files``
        object), named as ``shown / manifest``: replacing it would lose a file.
    IsADirectoryError
        A folder of the manifest's name.
    """
    p = real / manifest
    try:
        st = os.lstat(p)
    except FileNotFoundError:
        return {}
    except OSError as e:
        raise _named(e, shown / manifest) from None
    if stat.S_ISDIR(st.st_mode):
        raise IsADirectoryError(errno.EISDIR, "is a directory", str(shown / manifest))
    why = None
    if not stat.S_ISREG(st.st_mode):
        why = "not a regular file"
    elif st.st_size > 64 << 20:
        why = "too large"
    else:
        try:
            doc = json.loads(p.read_bytes().decode("utf-8"))
        except (OSError, UnicodeDecodeError, ValueError) as e:
            why = f"unreadable: {type(e).__name__}"
        else:
            if not isinstance(doc, dict) or not isinstance(doc.get("files"), dict):
                why = "no files object"
    if why is not None:
        raise FileExistsError(errno.EEXIST, _BAD_MANIFEST.format(why=why), str(shown / manifest))
    out = {}
    for name, entry in doc["files"].items():
        # Only plain names of this folder: a manifest never reaches a file elsewhere.
        if (
            isinstance(name, str)
            and name not in ("", ".", "..", manifest)
            and Path(name).name == name
            and isinstance(entry, dict)
            and isinstance(entry.get("bytes"), int)
            and isinstance(entry.get("sha256"), str)
        ):
            out[name] = entry
    return out


def _as_listed(path: Path, entry: dict[str, Any] | None) -> bool:
    """Whether ``path`` is the regular file ``entry`` (of :func:`_listed`) describes: the same
    size, then the same SHA-256 (a link or a device is not)."""
    if entry is None:
        return False
    try:
        st = os.lstat(path)
    except OSError:
        return False
    if not stat.S_ISREG(st.st_mode) or st.st_size != entry["bytes"]:
        return False
    try:
        return _digest(path)["sha256"] == entry["sha256"]
    except OSError:
        return False


def _refuse_foreign(
    real: Path, shown: Path, names: list[str], listed: dict[str, dict[str, Any]], manifest: str
) -> None:
    """Raise for the first of ``names`` present in ``real`` that is a folder, else for the
    first that is a file the manifest does not list as it is now (see :class:`OutputSet`,
    ``owns=None``); a folder first, as the commit refuses it first."""
    for n in names:
        p = real / n
        if p.is_dir() and not p.is_symlink():
            raise IsADirectoryError(errno.EISDIR, "is a directory", str(shown / n))
    for n in names:
        p = real / n
        if os.path.lexists(p) and not _as_listed(p, listed.get(n)):
            why = (_CHANGED if n in listed else _NOT_LISTED).format(manifest=manifest)
            raise FileExistsError(errno.EEXIST, why, str(shown / n))


def check_output_set(
    path: str | os.PathLike[str], names: Iterable[str], *, manifest: str = "run.json"
) -> Path:
    """Refuse, before any work is done, a folder into which an :class:`OutputSet` (with
    ``owns=None``) that may write ``names`` would refuse to commit.

    Parameters
    ----------
    path : str or path-like
        The folder (it need not exist).
    names : iterable of str
        The file names the set may write.
    manifest : str
        The manifest's file name.

    Returns
    -------
    Path

    Raises
    ------
    UavpathError, NotADirectoryError
        As :func:`check_output_dir`.
    IsADirectoryError
        A folder where one of ``names`` (or the manifest) goes.
    FileExistsError
        A file of one of ``names`` that the folder's manifest does not list, or lists with
        other contents (changed since); a file the manifest lists that has changed since
        (the set would remove it); or a file of the manifest's name that is not a manifest.
    """
    p = check_output_dir(path)
    names = list(names)
    real = Path(os.path.realpath(p))
    _reap_stages(real, p)  # a set a killed run left half-replaced is put back first
    if not real.is_dir():
        return p
    listed = _listed(real, manifest, p)
    _refuse_foreign(real, p, [*names, *_stale(real, listed, names)], listed, manifest)
    return p


def _stale(real: Path, listed: Mapping[str, Any], names: Iterable[str]) -> list[str]:
    """The files of ``listed`` in folder ``real`` other than ``names``: those a set that
    writes ``names`` removes (a folder of a listed name is not a file of the set)."""
    new = set(names)
    return sorted(
        n
        for n in listed
        if n not in new
        and os.path.lexists(real / n)
        and not ((real / n).is_dir() and not (real / n).is_symlink())
    )


#: A temporary folder's owner file: the process that made it (its pid and start time, and
#: the host), so that a later run can tell a folder left by a process that died (SIGKILL, a
#: crash, a power cut), which no handler could remove, from one still in use.
_OWNER = ".uavpath-owner"


def _process_start(pid: int) -> str | None:
    """The start time of process ``pid`` (clock ticks since boot, Linux), None elsewhere."""
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[19]
    except (OSError, IndexError):
        return None


def _own(stage: Path, target: Path | None = None, manifest: str | None = None) -> None:
    """Write ``stage``'s owner file: this process, and the target folder (its real path)
    and the manifest's name of the set it stages, which a later run needs to put an older
    set back when this process dies in the middle of its commit."""
    doc = {
        "pid": os.getpid(),
        "start": _process_start(os.getpid()),
        "host": socket.gethostname(),
        "target": None if target is None else str(target),
        "manifest": manifest,
    }
    (stage / _OWNER).write_text(json.dumps(doc), encoding="utf-8")


def _abandoned(stage: Path) -> bool:
    """Whether ``stage``'s owner is known to have died: an owner file naming this host and a
    pid that is gone, or that a newer process has taken (another start time)."""
    try:
        doc = json.loads((stage / _OWNER).read_text(encoding="utf-8"))
        pid, start, host = int(doc["pid"]), doc.get("start"), doc.get("host")
    except (OSError, ValueError, TypeError, KeyError):
        return False  # no owner file (being made, or an older uavpath): leave it
    if host != socket.gethostname():
        return False  # a network folder: that process is not ours to see
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return True
    except OSError:
        pass  # it exists (another user's)
    now = _process_start(pid)
    return start is not None and now is not None and now != start


#: The folder in a stage that holds the older set's files during a commit's moves.
_OLD = ".uavpath-old"


class RestoredWarning(UserWarning):
    """An older set of files put back into its folder: the run that was replacing it was
    killed (SIGKILL, a crash, a power cut) in the middle of its moves."""


def _owner(stage: Path) -> dict[str, Any]:
    try:
        doc = json.loads((stage / _OWNER).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return {}
    return doc if isinstance(doc, dict) else {}


def _reap_stages(real: Path, shown: Path | None = None) -> None:
    """Clean up after the runs into ``real`` whose process died (``shown`` names ``real``
    in messages).

    A temporary folder whose commit had not begun is removed. One whose commit had begun
    (it holds ``.uavpath-old``) is finished or undone, under the folder's lock, by
    :func:`_restore`: when the new manifest had been moved in the commit was complete and
    only its cleanup was cut short; otherwise the new files that had been moved in go
    back into the temporary folder, the older files come back, and a
    :class:`RestoredWarning` says so. A folder that cannot be put back so (a file
    changed since, an older uavpath's stage without its target recorded) is left alone.
    """
    found: list[Path] = []
    with contextlib.suppress(OSError):
        found += real.parent.glob(f".{glob.escape(_stem(real.name))}.*.tmp")
    if real.is_dir():
        with contextlib.suppress(OSError):
            found += real.glob(".uavpath-*.tmp")
    for d in found:
        if not d.is_dir() or d.is_symlink() or not _abandoned(d):
            continue
        doc = _owner(d)
        if doc.get("target", str(real)) != str(real):
            continue  # another folder's, whose name begins alike
        if not (d / _OLD).exists():
            shutil.rmtree(d, ignore_errors=True)
            continue
        manifest = doc.get("manifest")
        if doc.get("target") is None or not isinstance(manifest, str):
            continue  # an older uavpath's: what to put back where is unknown
        with _folder_lock(real):
            if d.is_dir():  # not restored meanwhile by another run
                said = _restore(d, real, shown or real, manifest)
                if said:
                    warnings.warn(RestoredWarning(said), stacklevel=3)


def _restore(stage: Path, real: Path, shown: Path, manifest: str) -> str | None:
    """Finish or undo the commit of ``stage`` into ``real``, cut short by the death of its
    process; return the line that says what was put back (None when nothing was).

    The commit's moves (:meth:`OutputSet._swap`) leave these traces: the older set's files
    moved out are in ``stage/.uavpath-old``; a new file moved in is missing from ``stage``
    and stands in ``real`` as the new manifest (``stage/manifest``, moved in last) lists
    it. So, when ``stage/manifest`` is gone and ``real/manifest`` is there, the commit was
    complete; else each new file moved in goes back to ``stage`` and each older file to
    ``real``, as :meth:`OutputSet._undo` would have done.
    """
    old = stage / _OLD
    if not os.path.lexists(stage / manifest):
        if os.path.lexists(real / manifest):  # complete: only the cleanup was cut short
            shutil.rmtree(stage, ignore_errors=True)
        return None
    try:
        new = json.loads((stage / manifest).read_text(encoding="utf-8"))["files"]
        olds = sorted(os.listdir(old))
    except (OSError, ValueError, KeyError, TypeError):
        return None
    if not isinstance(new, dict):
        return None
    moved_in = [
        n
        for n in new
        if isinstance(n, str)
        and Path(n).name == n
        and not os.path.lexists(stage / n)
        and os.path.lexists(real / n)
    ]
    if not all(_as_listed(real / n, new[n]) for n in moved_in):
        return None  # changed since the run died: not ours to move
    if any(os.path.lexists(real / n) and n not in moved_in for n in olds):
        return None  # something else took an older file's name meanwhile
    pid = _owner(stage).get("pid")
    with _signals_held():
        for n in moved_in:
            os.replace(real / n, stage / n)
        for n in olds:
            os.replace(old / n, real / n)
        _fsync_dir(real)
        shutil.rmtree(stage, ignore_errors=True)
    if not olds and not moved_in:
        return None  # killed before the first move: the folder was as it is
    return (
        f"{shown}: a uavpath run (pid {pid}) was killed while moving its files in; put the "
        f"older run's files back: {', '.join(olds) or 'none'}"
        + (f" (and took out the {len(moved_in)} new file(s) moved in)" if moved_in else "")
    )


@contextlib.contextmanager
def _folder_lock(real: Path) -> Iterator[None]:
    """An exclusive lock on folder ``real`` (``flock``, best effort): two runs that commit
    into it, or restore it, take turns."""
    fd = None
    if fcntl is not None:
        with contextlib.suppress(OSError):
            fd = os.open(real, os.O_RDONLY)
    try:
        if fd is not None:
            with contextlib.suppress(OSError):
                fcntl.flock(fd, fcntl.LOCK_EX)
        yield
    finally:
        if fd is not None:
            os.close(fd)  # releases the lock


class OutputSet:
    """Write the files of one run into a folder as one set.

    Use it as a context manager: the files are written into :meth:`path` (a fresh temporary
    folder beside the target, on the same filesystem), and when the block ends without an
    error they are moved into the target together with a manifest. When the block raises
    (an error, ``KeyboardInterrupt``, SIGTERM under the CLI), the target is left as it was
    and the temporary folder is removed.

    Parameters
    ----------
    target : str or path-like
        The folder; it and its parents are made when missing (and removed again when the
        run does not complete).
    owns : callable or None
        Which files of the target belong to the older set, to be replaced or removed.

        None (the default, ``plan``'s): those the target's manifest lists, each as it was
        written (its size and SHA-256). Every one that this run does not write is removed at
        the commit, whatever its name, so that the folder holds one run's files (the names
        are in :attr:`removed`). No file uavpath did not write is overwritten or removed: a
        file this run writes or removes that the manifest does not list, or lists with other
        contents (the user's own ``report.html``, a mission edited since, a link), and a
        file of the manifest's name that is not a manifest, are refused before anything
        moves (``FileExistsError`` naming it). :func:`check_output_set` makes the same test
        before any work; the commit makes it again under the folder's lock.

        A callable: ``owns(name)`` is True for the names of the target's files that belong
        to this kind of set, whoever wrote them; those that this run does not write are
        removed at the commit, so that no file of an older run is left beside the new ones
        under a name the run could have written.
    manifest : str
        The manifest's file name.
    info : mapping
        What the manifest says of the run (JSON values), besides its files.

    Attributes
    ----------
    files : list of str
        After the commit: the names written, the manifest last.
    removed : list of str
        After the commit: the older set's files that this run did not write, removed.

    Notes
    -----
    The manifest guarantees the following to a reader of the target folder:

    * It is the first file moved out and the last moved in: while the old set is being
      replaced the folder holds no manifest, and once the manifest is there every file it
      lists is the one this run wrote.
    * It lists each file of the run with its size and SHA-256, so that a reader which read
      the manifest before a later run replaced the files can tell, and no file it does not
      list belongs to this run.
    * The move is all or nothing: a failure or an interrupt (held back for the moves, then
      delivered) during it puts the old files back.

    Two runs that commit into one folder at once are serialised by a lock on the folder.
    Only a flat set is supported (files, no sub-folders).
    """

    def __init__(
        self,
        target: str | os.PathLike[str],
        *,
        owns: Callable[[str], bool] | None = None,
        manifest: str = "run.json",
        info: Mapping[str, Any] | None = None,
    ) -> None:
        self.target = Path(target)
        self.owns = owns
        self.manifest = manifest
        self.info = dict(info or {})
        self.files: list[str] = []
        self.removed: list[str] = []
        self._stage: Path | None = None
        self._made: list[Path] = []

    def path(self, name: str | None = None) -> Path:
        """Where to write ``name`` now (the temporary folder itself when None)."""
        if self._stage is None:
            raise RuntimeError("OutputSet.path is for use inside the with block")
        if name is None:
            return self._stage
        if name in ("", ".", "..", self.manifest) or Path(name).name != name:
            raise ValueError(f"not a file name of the set: {name!r}")
        return self._stage / name

    def __enter__(self) -> OutputSet:
        check_output_dir(self.target)
        real = Path(os.path.realpath(self.target))
        self._real = real
        try:
            # Held: a signal delivered at the end of the block finds both recorded, and
            # the cleanup below removes them.
            _reap_stages(real, self.target)
            with _signals_held():
                self._made = _make_dirs(real.parent)
                self._stage = self._make_stage(real)
                _own(self._stage, real, self.manifest)
        except BaseException:
            with _signals_held():
                if self._stage is not None:
                    shutil.rmtree(self._stage, ignore_errors=True)
                    self._stage = None
                _remove_dirs(self._made)
            raise
        return self

    @staticmethod
    def _make_stage(real: Path) -> Path:
        """The temporary folder: beside the target, or, when the target's parent cannot
        take it (read-only, or another filesystem than the target, a mount point), inside
        the target, hidden."""
        beside: OSError | None = None
        try:
            stage = Path(
                tempfile.mkdtemp(prefix=f".{_stem(real.name)}.", suffix=".tmp", dir=real.parent)
            )
        except OSError as e:
            stage, beside = None, e
        if stage is not None and (
            not real.is_dir() or os.stat(real).st_dev == os.stat(real.parent).st_dev
        ):
            return stage
        if stage is not None:
            stage.rmdir()
        elif not real.is_dir():
            assert beside is not None
            raise _named(beside, real, always=True) from None
        try:
            return Path(tempfile.mkdtemp(prefix=".uavpath-", suffix=".tmp", dir=real))
        except OSError as e:
            raise _named(e, real, always=True) from None

    def __exit__(
        self,
        kind: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        stage = self._stage
        assert stage is not None
        done = False
        try:
            if kind is None:
                self._commit(stage)
                done = True
        except OSError as e:
            exc = e
            raise
        finally:
            with _signals_held():
                # The older set's files first: a stage left with them (killed during
                # this cleanup) would otherwise look like a commit cut short.
                shutil.rmtree(stage / _OLD, ignore_errors=True)
                shutil.rmtree(stage, ignore_errors=True)
                if not done:
                    _remove_dirs(self._made)
            self._stage = None
            if isinstance(exc, OSError) and exc.filename is not None:
                # A writer failed on its file in the temporary folder: name the file of the
                # set, which the user knows, rather than the temporary one.
                rel = os.path.relpath(str(exc.filename), stage)
                if not rel.startswith(os.pardir):
                    raise _named(exc, self.target / rel, always=True) from None

    def _commit(self, stage: Path) -> None:
        real = self._real
        names = sorted(p.name for p in stage.iterdir() if not p.name.startswith(".uavpath-"))
        for n in names:
            if not (stage / n).is_file() or (stage / n).is_symlink():
                raise ValueError(f"an OutputSet holds files only, not {n!r}")
        doc = {**self.info, "files": {n: _digest(stage / n) for n in names}}
        atomic_write_text(stage / self.manifest, json.dumps(doc, indent=1) + "\n")
        made: list[Path] = []
        try:
            with _signals_held():
                made = _make_dirs(real)
            with _folder_lock(real):
                removed = self._swap(stage, real, names)
        except BaseException:
            _remove_dirs(made)
            raise
        self.files = [*names, self.manifest]
        self.removed = removed

    def _swap(self, stage: Path, real: Path, names: list[str]) -> list[str]:
        """Move the old set out (into ``stage/.uavpath-old``) and the new one in, or undo;
        return the names of the old set's files removed (not written by this run)."""
        for n in [*names, self.manifest]:  # refused before anything moves
            p = real / n
            if p.is_dir() and not p.is_symlink():
                raise IsADirectoryError(errno.EISDIR, "is a directory", str(self.target / n))
        if self.owns is None:  # read under the lock: the manifest of the run just before
            listed = _listed(real, self.manifest, self.target)
            stale = _stale(real, listed, names)
            _refuse_foreign(real, self.target, [*names, *stale], listed, self.manifest)
        else:
            owns = self.owns
            stale = sorted(
                n
                for n in os.listdir(real)
                if n not in names and n != self.manifest and owns(n) and not (real / n).is_dir()
            )
        old = stage / _OLD
        old.mkdir()
        done: list[tuple[str, str]] = []  # ("out" | "in", name), for the undo
        current = self.manifest
        with _signals_held() as held:
            try:
                # The manifest leaves first and comes back last, so that no manifest stands
                # beside a half-replaced set.
                self._move_out(real, old, self.manifest, done)
                for current in names:
                    self._move_out(real, old, current, done)
                    self._keep_mode(old / current, stage / current)
                    os.replace(stage / current, real / current)
                    done.append(("in", current))
                for current in stale:
                    self._move_out(real, old, current, done)
                current = self.manifest
                self._keep_mode(old / current, stage / current)
                os.replace(stage / current, real / current)
                done.append(("in", current))
                _fsync_dir(real)
                # A signal that came during the moves interrupts the run here, where the
                # moves can still be undone.
                held.deliver()
            except OSError as e:
                self._undo(stage, real, old, done)
                raise _named(e, self.target / current, always=True) from None
            except BaseException:
                self._undo(stage, real, old, done)
                raise
        return stale

    @staticmethod
    def _move_out(real: Path, old: Path, n: str, done: list[tuple[str, str]]) -> None:
        if os.path.lexists(real / n):
            os.replace(real / n, old / n)
            done.append(("out", n))

    @staticmethod
    def _keep_mode(previous: Path, new: Path) -> None:
        with contextlib.suppress(FileNotFoundError):
            st = os.lstat(previous)
            if stat.S_ISREG(st.st_mode):
                os.chmod(new, stat.S_IMODE(st.st_mode))

    @staticmethod
    def _undo(stage: Path, real: Path, old: Path, done: list[tuple[str, str]]) -> None:
        for way, n in reversed(done):
            with contextlib.suppress(OSError):  # best effort: go on with the rest
                if way == "in":
                    os.replace(real / n, stage / n)
                else:
                    os.replace(old / n, real / n)
        done.clear()
        _fsync_dir(real)
