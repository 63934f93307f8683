"""Atomic file writes: the one place that writes artifacts to disk.

Every writer makes its temporary file with :func:`tempfile.mkstemp` in the
target's own folder (so two processes writing the same target never share a
temporary name, and :func:`os.replace` stays on one file system), writes it in
full, flushes it to disk and renames it over the target. A reader therefore
sees the old file or the new one, never a partial one, and a process killed
mid-write leaves at most a stray ``.<name>.*.tmp`` file behind.

Artifacts are ``.npz`` (no pickle), JSON, CSV, YAML text and figures.
"""

from __future__ import annotations

import contextlib
import csv
import io
import json
import math
import os
import tempfile
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from pathlib import Path
from typing import IO, Any

import numpy as np

__all__ = ["atomic_open", "jsonable", "load_npz", "write_bytes", "write_csv", "write_json",
           "write_npz", "write_text", "write_with"]


def _umask_mode() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return 0o666 & ~mask


#: the mode a plain ``open(path, "w")`` would give (0o666 less the umask)
_FILE_MODE = _umask_mode()


@contextlib.contextmanager
def atomic_open(path: str | os.PathLike, mode: str = "w", **kwargs: Any) -> Iterator[IO]:
    """Open a unique temporary file beside ``path``; on success it replaces ``path``.

    Parameters
    ----------
    path : path
        The target; its folder must exist.
    mode : {"w", "wb"}
        Text or binary.
    **kwargs
        Passed to :func:`open` (e.g. ``newline=""`` for CSV).

    On an exception inside the ``with`` block the temporary file is removed and
    the target is left as it was.
    """
    if mode not in ("w", "wb"):
        raise ValueError(f"mode must be 'w' or 'wb', got {mode!r}")
    path = Path(path)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        os.fchmod(fd, _FILE_MODE)  # mkstemp makes 0600; artifacts get the usual mode
        with os.fdopen(fd, mode, **kwargs) as fh:
            yield fh
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise


def write_bytes(path: str | os.PathLike, data: bytes) -> Path:
    """Write ``data`` to ``path`` atomically; returns the path."""
    with atomic_open(path, "wb") as fh:
        fh.write(data)
    return Path(path)


def write_text(path: str | os.PathLike, text: str) -> Path:
    """Write ``text`` (UTF-8) to ``path`` atomically; returns the path."""
    with atomic_open(path, "w", encoding="utf-8") as fh:
        fh.write(text)
    return Path(path)


def jsonable(v: Any) -> Any:
    """Plain JSON data from nested dicts/lists/tuples/numpy values.

    Non-finite floats become ``None`` (NaN) or the strings ``"inf"`` / ``"-inf"``,
    so the file stays standard JSON.
    """
    if isinstance(v, Mapping):
        return {str(k): jsonable(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [jsonable(x) for x in v]
    if isinstance(v, np.ndarray):
        return jsonable(v.tolist())
    if isinstance(v, (np.floating, float)):
        f = float(v)
        return f if math.isfinite(f) else (None if math.isnan(f) else str(f))
    if isinstance(v, np.integer):
        return int(v)
    if isinstance(v, np.bool_):
        return bool(v)
    return v


def write_json(path: str | os.PathLike, data: Any, *, indent: int | None = 1,
               newline: bool = True, parents: bool = False) -> Path:
    """Write ``jsonable(data)`` as JSON atomically; returns the path.

    ``newline``: end the file with a newline; ``parents``: make the target's folder
    (and its parents) first.
    """
    if parents:
        Path(path).parent.mkdir(parents=True, exist_ok=True)
    return write_text(path, json.dumps(jsonable(data), indent=indent) + ("\n" if newline else ""))


def write_npz(path: str | os.PathLike, **arrays: Any) -> Path:
    """Write arrays to an ``.npz`` atomically (object arrays refused: no pickle)."""
    for k, v in arrays.items():
        if np.asarray(v).dtype == object:
            raise TypeError(f"write_npz: array {k!r} has dtype object (would need pickle)")
    buf = io.BytesIO()
    np.savez(buf, **arrays)
    return write_bytes(path, buf.getvalue())


def load_npz(path: str | os.PathLike, what: str | None = None,
             require: Iterable[str] = ()) -> dict[str, np.ndarray]:
    """All arrays of an ``.npz`` (``allow_pickle=False``), copied out of the file.

    Raises ``ValueError`` naming the file when it is truncated or not an npz. With
    ``what`` (e.g. ``"policy"``), a missing file raises ``FileNotFoundError("<what> file
    not found: <path>")`` and a file lacking one of the arrays named in ``require`` raises
    ``ValueError("<path> is not a <what> file: missing [...]")``.
    """
    path = Path(path)
    if what is not None and not path.is_file():
        raise FileNotFoundError(f"{what} file not found: {path}")
    try:
        with np.load(path, allow_pickle=False) as z:
            data = {k: z[k].copy() for k in z.files}
    except FileNotFoundError:
        raise
    except Exception as exc:  # BadZipFile, EOFError, ValueError, OSError, ...
        raise ValueError(f"{path}: not a readable .npz file ({type(exc).__name__}: {exc})") \
            from None
    missing = set(require) - set(data)
    if missing:
        raise ValueError(f"{path} is not a {what or 'matching'} file: missing {sorted(missing)}")
    return data


def write_csv(path: str | os.PathLike, rows: Sequence[Mapping[str, Any]],
              fieldnames: Sequence[str] | None = None) -> Path:
    """Write dict rows as CSV atomically; the columns default to every key in order."""
    if fieldnames is None:
        fieldnames = []
        for r in rows:
            fieldnames += [k for k in r if k not in fieldnames]
    with atomic_open(path, "w", newline="", encoding="utf-8") as fh:
        w = csv.DictWriter(fh, fieldnames=list(fieldnames))
        w.writeheader()
        for r in rows:
            w.writerow({k: jsonable(r.get(k, "")) for k in fieldnames})
    return Path(path)


def write_with(path: str | os.PathLike, writer: Callable[[Path], Any]) -> Path:
    """Atomically write a file that a library writes by name (e.g. ``fig.savefig``).

    ``writer(tmp)`` writes the unique temporary path ``tmp`` (same suffix as
    ``path``, so the library picks the format), which then replaces ``path``.
    """
    path = Path(path)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.stem}.", suffix=".tmp" + path.suffix,
                               dir=path.parent)
    os.fchmod(fd, _FILE_MODE)
    os.close(fd)
    try:
        writer(Path(tmp))
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise
    return path


def marked_span(text: str, begin: str, end: str) -> tuple[int, int] | None:
    """``(i, j)``: ``text[i:j]`` runs from the start of marker ``begin`` to the end of the
    first ``end`` after it (a generated block in a README), or None without both."""
    i = text.find(begin)
    j = -1 if i < 0 else text.find(end, i + len(begin))
    return None if j < 0 else (i, j + len(end))
