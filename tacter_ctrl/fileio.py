"""Files the product writes and the folders it caches in: the one home for both.

* :func:`atomic_write` writes bytes or text so that a reader sees the old file or the whole
  new one, never half of it, and a crash leaves no partial file under the final name: a
  temporary file in the same folder, flushed and fsynced, then ``os.replace`` and an fsync of
  the folder. The new file gets the permissions a plain ``open(path, "w")`` would give
  (``0o666`` less the umask), not ``mkstemp``'s private ``0o600``.
* :func:`atomic_output` does the same for writers that want a file name (``savefig``,
  ``np.savez``, mesh exporters): write to the yielded temporary path.
* :func:`cache_dir` is the one cache-folder rule: ``$TACTER_CACHE_DIR/<kind>`` when the
  variable is set, else ``~/.cache/tacter/<kind>`` (kinds: ``sdf`` distance grids, ``casadi``
  compiled model code).

Lowest layer: imports nothing of the product.
"""

from __future__ import annotations

import contextlib
import os
import tempfile
from collections.abc import Iterator
from pathlib import Path

__all__ = ["atomic_output", "atomic_write", "cache_dir", "default_mode"]


def default_mode() -> int:
    """Permission bits of a new file: ``0o666`` less the process umask."""
    umask = os.umask(0)
    os.umask(umask)
    return 0o666 & ~umask


def _fsync_dir(folder: Path) -> None:
    try:
        fd = os.open(folder, os.O_RDONLY)
    except OSError:
        return  # not every platform opens folders; the rename is atomic all the same
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


@contextlib.contextmanager
def atomic_output(path: str | Path, *, durable: bool = True,
                  mode: int | None = None) -> Iterator[Path]:
    """Context manager: yields a temporary path beside ``path``; on a clean exit the file
    written there replaces ``path`` atomically, on an exception it is removed.

    Parameters
    ----------
    path : str or Path
        Final file name (its folder is created when missing).
    durable : bool
        fsync the file and its folder (survives a power cut, not only a crash).
    mode : int or None
        Permission bits (None: ``0o666`` less the umask).
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.",
                               suffix=path.suffix + ".tmp")
    os.close(fd)
    tmp_path = Path(tmp)
    try:
        yield tmp_path
        if durable:
            with open(tmp_path, "rb+") as fh:
                os.fsync(fh.fileno())
        os.chmod(tmp_path, default_mode() if mode is None else mode)
        os.replace(tmp_path, path)
    except BaseException:
        tmp_path.unlink(missing_ok=True)
        raise
    if durable:
        _fsync_dir(path.parent)


def atomic_write(path: str | Path, data: bytes | str, *, durable: bool = True,
                 mode: int | None = None) -> Path:
    """Write ``data`` (bytes, or text as UTF-8) to ``path`` atomically; returns the path.

    See :func:`atomic_output` for ``durable`` and ``mode``.
    """
    payload = data.encode() if isinstance(data, str) else bytes(data)
    with atomic_output(path, durable=durable, mode=mode) as tmp:
        tmp.write_bytes(payload)
    return Path(path)


def cache_dir(kind: str) -> Path:
    """Cache folder of one kind of artefact: ``$TACTER_CACHE_DIR/<kind>`` or
    ``~/.cache/tacter/<kind>`` (not created here)."""
    if not kind or "/" in kind or kind.startswith("."):
        raise ValueError(f"cache kind must be a plain folder name, got {kind!r}")
    root = os.environ.get("TACTER_CACHE_DIR")
    base = Path(root) if root else Path.home() / ".cache" / "tacter"
    return base / kind
