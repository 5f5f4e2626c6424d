"""Torch files (checkpoints, ``mdn.pt``) read with every failure named, written atomically.

:func:`load_torch_file` reads with ``weights_only=True`` after checking the zip archive
``torch.save`` writes (its CRCs catch a truncated or bit-flipped file that torch itself
would load or reject with a bare ``OSError``); every failure is a ValueError naming the
file, what it is, the cause and the fix. :func:`save_torch_file_atomically` writes through
a temporary file in the same folder (fsync, rename), so a full disk or a kill never leaves
a half-written file under the real name.
"""

from __future__ import annotations

import os
import pickle
import zipfile
from pathlib import Path
from typing import Any

import torch

from tdcr_mdn.io import atomic_open

ZIP_MAGIC = b"PK\x03\x04"


def _damage(path: Path) -> str | None:
    """Why ``path`` is not a whole torch zip archive (None when it is one)."""
    if not path.exists():
        return "it does not exist"
    if path.is_dir():
        return "it is a folder, not a file"
    size = path.stat().st_size
    if size == 0:
        return "it is empty (0 bytes; written on a full disk or killed while writing?)"
    try:
        with open(path, "rb") as f:
            head = f.read(4)
    except OSError as err:
        return f"it cannot be read ({err.strerror or err})"
    if head != ZIP_MAGIC:
        kind = "text" if all(32 <= b < 127 or b in (9, 10, 13) for b in head) else "bytes"
        return f"it is not a torch file: it starts with {kind} {head!r}, not a zip archive"
    try:
        with zipfile.ZipFile(path) as archive:
            bad = archive.testzip()
    except (zipfile.BadZipFile, EOFError, OSError, RuntimeError) as err:
        return f"it is a truncated or damaged zip archive of {size} bytes ({err})"
    except Exception as err:  # zlib and struct errors of a damaged member header
        return f"it is a damaged zip archive of {size} bytes ({type(err).__name__}: {err})"
    if bad is not None:
        return f"it is corrupt: its member {bad!r} fails its CRC check (bit flip or partial write)"
    return None


def load_torch_file(path: str | os.PathLike[str], *, what: str, fix: str) -> Any:
    """``torch.load(path, map_location="cpu", weights_only=True)``, checked.

    Args:
        path: the file.
        what: what it is, for the message (``"checkpoint"``, ``"network file"``).
        fix: what the user can do about a bad file (``"rerun with force=true or delete it"``).

    Raises:
        ValueError: naming ``path``, ``what``, the cause and ``fix``, for a missing file, a
            folder, an empty, text, truncated or corrupt file, or one that holds objects
            that only ``weights_only=False`` (arbitrary code) could load.
    """
    path = Path(path)
    cause = _damage(path)
    if cause is None:
        try:
            return torch.load(path, map_location="cpu", weights_only=True)
        except pickle.UnpicklingError as err:
            found = [line.strip() for line in str(err).splitlines() if "Unsupported" in line]
            cause = (
                "it holds objects other than tensors and plain values, which only an unsafe "
                "load (weights_only=False, arbitrary code) could read: not loaded"
                + (f" ({found[0][:160]})" if found else "")
            )
        except Exception as err:  # torch raises KeyError, EOFError, OSError, RuntimeError
            first = (str(err).strip().splitlines() or [""])[0].split(". ")[0][:160]
            cause = f"torch cannot read it ({type(err).__name__}: {first})"
    raise ValueError(f"{what} {path}: {cause}; {fix}")


def save_torch_file_atomically(obj: Any, path: str | os.PathLike[str]) -> Path:
    """``torch.save(obj)`` to ``path`` through a temporary file in the same folder (fsync,
    rename): ``path`` holds the old file or the whole new one, never a part; a full disk
    raises :class:`tdcr_mdn.io.DiskFullError` naming ``path``."""
    path = Path(path)
    with atomic_open(path, "wb") as f:
        torch.save(obj, f)
    return path
