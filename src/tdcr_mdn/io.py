"""Atomic file writes: a reader never sees a half-written file.

Every writer goes to a temporary file in the destination folder, flushes and
fsyncs it, then renames it over the destination (atomic on POSIX). The file gets the mode a
plain ``open`` would give it (0o666 less the umask, e.g. 0o644: readable by the group),
not ``mkstemp``'s 0o600; :func:`created_mode` gives that mode for files and folders made
another way. A full disk raises :class:`DiskFullError` naming the file, and leaves no
temporary file behind.

Locks: :func:`file_lock` serialises short critical sections of processes sharing a store;
:func:`exclusive` keeps a job's folder to one process at a time (it waits, or refuses
naming the holder's pid).
"""

from __future__ import annotations

import contextlib
import errno
import fcntl
import hashlib
import json
import math
import os
import shutil
import tempfile
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import IO, Any

import numpy as np


class DiskFullError(OSError):
    """A write failed because the disk (or the user's quota) is full; ``path`` is the file.

    Args:
        path: the file that could not be written.
        cause: the low-level error (or its text).
        hint: what a rerun does, added by the caller that knows (e.g. "a rerun resumes").
    """

    def __init__(
        self,
        path: str | os.PathLike[str],
        cause: BaseException | str | None = None,
        hint: str | None = None,
    ) -> None:
        self.path = Path(path)
        self.cause = None if cause is None else str(cause)
        self.hint = hint
        folder = self.path.parent
        free = ""
        with contextlib.suppress(OSError):
            free = f", {shutil.disk_usage(folder).free} bytes free"
        why = f" ({self.cause})" if self.cause else ""
        super().__init__(
            errno.ENOSPC,
            f"cannot write {self.path}: the disk holding {folder} is full{free}{why}; "
            "free some space (or write to a bigger disk) and run again"
            + (f"; {hint}" if hint else ""),
        )

    def __str__(self) -> str:
        return str(self.strerror)

    def __reduce__(self) -> tuple[Any, ...]:  # picklable across worker processes
        return type(self), (str(self.path), self.cause, self.hint)


def _disk_full_cause(err: BaseException) -> OSError | None:
    """The ENOSPC/EDQUOT error (also numpy's errno-less ``"<n> requested and <m> written"``)
    behind ``err``: itself, or one it was raised from or during (torch's zip writer turns a
    full disk into a RuntimeError of its own); None when a full disk is not the cause."""
    seen: BaseException | None = err
    while seen is not None:
        if isinstance(seen, OSError) and (
            seen.errno in (errno.ENOSPC, errno.EDQUOT)
            or (seen.errno is None and "requested and" in str(seen) and "written" in str(seen))
        ):
            return seen
        seen = seen.__cause__ or seen.__context__
    return None


def _umask() -> int:
    """The process's umask, read without changing it where Linux tells (``/proc``)."""
    with contextlib.suppress(OSError, ValueError):
        with open("/proc/self/status", encoding="ascii") as status:
            for line in status:
                if line.startswith("Umask:"):
                    return int(line.split()[1], 8)
    old = os.umask(0o022)  # elsewhere: set and restore (the value is the same after)
    os.umask(old)
    return old


def created_mode(*, directory: bool = False) -> int:
    """The mode ``open`` (0o666) or ``mkdir`` (0o777) gives a new file or folder under the
    current umask, for files and folders made by ``mkstemp``/``mkdtemp`` (0o600/0o700)."""
    return (0o777 if directory else 0o666) & ~_umask()


@contextlib.contextmanager
def atomic_open(path: str | os.PathLike[str], mode: str = "wb") -> Iterator[IO[Any]]:
    """Open a temporary file next to ``path``; rename it onto ``path`` on success.

    On an exception the temporary file is removed and ``path`` is untouched; a full disk
    raises :class:`DiskFullError` naming ``path``.
    """
    if mode not in ("w", "wb"):
        raise ValueError(f"atomic_open mode={mode!r}: allowed are 'w' and 'wb'")
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    except OSError as err:
        if _disk_full_cause(err) is not None:
            raise DiskFullError(path, err) from err
        raise
    try:
        os.fchmod(fd, created_mode())
        with os.fdopen(fd, mode, **({} if "b" in mode else {"encoding": "utf-8"})) as f:
            yield f
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException as err:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        cause = None if isinstance(err, DiskFullError) else _disk_full_cause(err)
        if cause is not None:
            raise DiskFullError(path, cause) from err
        raise


def atomic_write_bytes(path: str | os.PathLike[str], data: bytes) -> None:
    """Write ``data`` to ``path`` atomically."""
    with atomic_open(path, "wb") as f:
        f.write(data)


def atomic_write_text(path: str | os.PathLike[str], text: str) -> None:
    """Write ``text`` (UTF-8) to ``path`` atomically."""
    with atomic_open(path, "w") as f:
        f.write(text)


def json_ready(obj: Any) -> Any:
    """``obj`` with every non-finite float (NaN, inf) as None: strict JSON, which bare
    ``NaN`` is not (DVC, browsers and ``jq`` refuse it); tuples become lists."""
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {k: json_ready(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [json_ready(v) for v in obj]
    return obj


def atomic_write_json(path: str | os.PathLike[str], obj: Any, *, indent: int = 2) -> None:
    """Write ``obj`` as strict JSON (sorted keys, trailing newline; non-finite floats as
    null, :func:`json_ready`) to ``path`` atomically."""
    text = json.dumps(json_ready(obj), indent=indent, sort_keys=True, allow_nan=False)
    atomic_write_text(path, text + "\n")


def atomic_save_npy(path: str | os.PathLike[str], array: np.ndarray) -> str:
    """Save ``array`` in ``.npy`` format atomically; return the sha256 of the file."""
    with atomic_open(path, "wb") as f:
        np.save(f, np.ascontiguousarray(array), allow_pickle=False)
    return sha256_file(path)


def atomic_savefig(fig: Any, path: str | os.PathLike[str], **kwargs: Any) -> Path:
    """Save a matplotlib figure atomically (format taken from the suffix)."""
    path = Path(path)
    kwargs.setdefault("format", path.suffix.lstrip(".") or "png")
    with atomic_open(path, "wb") as f:
        fig.savefig(f, **kwargs)
    return path


def sha256_file(path: str | os.PathLike[str], chunk: int = 1 << 20) -> str:
    """Hex sha256 of a file's bytes."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        while block := f.read(chunk):
            h.update(block)
    return h.hexdigest()


@contextlib.contextmanager
def file_lock(path: str | os.PathLike[str]) -> Iterator[None]:
    """Hold an exclusive advisory lock on ``path`` (created if absent) for the block.

    Processes that share a store (parallel joblib workers of a sweep) serialise their
    find-or-create steps with it.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "a+") as handle:
        fcntl.flock(handle, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(handle, fcntl.LOCK_UN)


class BusyError(RuntimeError):
    """Another process holds the lock of the same job (see :func:`exclusive`)."""


def _holder(handle: IO[str]) -> str:
    handle.seek(0)
    pid = handle.read().strip()
    return f"process {pid}" if pid.isdigit() else "another process"


@contextlib.contextmanager
def exclusive(
    path: str | os.PathLike[str],
    what: str,
    *,
    wait: bool = False,
    on_wait: Callable[[str], None] | None = None,
) -> Iterator[None]:
    """Hold the lock file ``path`` for ``what`` (e.g. ``"data set data/nano"``) for the block.

    The holder's pid is written into the lock file. When another process holds it:
    ``wait=False`` raises :class:`BusyError` naming ``what``, that process and the lock
    file; ``wait=True`` calls ``on_wait(message)`` once and waits for it. The lock dies with
    its process, so a killed job never leaves a stale lock behind.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "a+", encoding="utf-8") as handle:
        try:
            fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            message = f"{what} is in use by {_holder(handle)} (lock file {path})"
            if not wait:
                raise BusyError(
                    f"{message}: wait for that run to finish, or stop it, and run again"
                ) from None
            if on_wait is not None:
                on_wait(f"{message}: waiting for it to finish")
            fcntl.flock(handle, fcntl.LOCK_EX)
        try:
            # unbuffered: the pid is a courtesy, which a full disk may refuse
            with contextlib.suppress(OSError):
                os.ftruncate(handle.fileno(), 0)
                os.write(handle.fileno(), str(os.getpid()).encode())
            yield
        finally:
            with contextlib.suppress(OSError):
                os.ftruncate(handle.fileno(), 0)
            fcntl.flock(handle, fcntl.LOCK_UN)


def read_json(path: str | os.PathLike[str]) -> Any:
    """The JSON document at ``path``, or None when there is no such file.

    A file that is not valid JSON raises ValueError naming it (never a silent None).
    """
    path = Path(path)
    if not path.is_file():
        return None
    try:
        return json.loads(decode_text(path.read_bytes(), str(path)))
    except json.JSONDecodeError as err:
        raise ValueError(f"{path}: not valid JSON ({err}); delete it or restore it") from None


def sha256_json(obj: Any) -> str:
    """Hex sha256 of the canonical JSON of ``obj`` (sorted keys; other types by ``str``)."""
    return hashlib.sha256(json.dumps(obj, sort_keys=True, default=str).encode()).hexdigest()


_BOMS = {b"\xff\xfe\0\0": "UTF-32-LE", b"\0\0\xfe\xff": "UTF-32-BE", b"\xff\xfe": "UTF-16-LE",
         b"\xfe\xff": "UTF-16-BE"}  # fmt: skip


def decode_text(data: bytes, where: str) -> str:
    """``data`` (the bytes of the text file ``where``) as UTF-8 text, without a byte-order
    mark; another encoding raises ValueError naming the file, the encoding and the fix."""
    found = next((name for bom, name in _BOMS.items() if data.startswith(bom)), None)
    if found is None and b"\x00" in data[:4096]:
        found = "UTF-16 or UTF-32 (NUL bytes)"
    if found is None:
        try:
            return data.decode("utf-8-sig")
        except UnicodeDecodeError as err:
            found = f"not UTF-8 (byte 0x{data[err.start]:02x} at offset {err.start})"
    raise ValueError(
        f"{where}: text encoded as {found}, expected UTF-8: convert it, e.g. "
        f"`iconv -f <its encoding> -t UTF-8 {where} > converted` (or save it as UTF-8)"
    )
