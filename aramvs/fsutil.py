"""File-system helpers: atomic writes, paths that cannot leave an output folder, and reads in
few system calls."""
from __future__ import annotations

import contextlib
import os
import tempfile
from pathlib import Path
from typing import Iterator

from aramvs.errors import SceneFormatError

# the process umask, read once (os.umask can only be read by setting it)
_UMASK = os.umask(0o022)
os.umask(_UMASK)


@contextlib.contextmanager
def atomic_path(path: str | Path, suffix: str | None = None) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; on success rename it onto ``path``.

    Nothing is ever left under the final name unless the block finished; on error the
    temporary file is removed. The temporary name keeps the final suffix (some writers,
    e.g. OpenCV and open3d, choose the format from it).
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    sfx = path.suffix if suffix is None else suffix
    fd, tmp = tempfile.mkstemp(prefix=f".{path.stem}.", suffix=f".tmp{sfx}", dir=path.parent)
    os.close(fd)
    tmp = Path(tmp)
    os.chmod(tmp, 0o666 & ~_UMASK)  # mkstemp makes the file private; results get ordinary permissions
    try:
        yield tmp
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()


def write_bytes_atomic(path: str | Path, data: bytes) -> None:
    with atomic_path(path) as tmp:
        with open(tmp, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())


def write_text_atomic(path: str | Path, text: str) -> None:
    write_bytes_atomic(path, text.encode("utf-8"))


def safe_child(root: str | Path, name: str, *, source: str | Path | None = None) -> Path:
    """``root / name`` where ``name`` comes from an untrusted file; refuse escapes.

    Absolute names, ``..`` components and names that resolve outside ``root`` raise a
    :class:`SceneFormatError` naming ``source`` (the file the name was read from).
    """
    root = Path(root)
    p = Path(name)
    if not name or p.is_absolute() or ".." in p.parts or "\x00" in name:
        raise SceneFormatError(source, f"unsafe file name {name!r} (must stay inside {root})")
    full = (root / p).resolve()
    if not full.is_relative_to(root.resolve()):
        raise SceneFormatError(source, f"file name {name!r} resolves outside {root}")
    return root / p


#: bytes of a file's start and end that :func:`read_ends` reads
ENDS = 1 << 16


def read_file(path: str | Path) -> bytes:
    """A file's bytes in four system calls for a regular file (open, its size, one read,
    close) where ``Path.read_bytes`` makes six or more. Each call gives up the interpreter
    lock and waits to get it back: beside a thread running Python, up to a switch interval
    (5 ms) each (bench/beside_busy.py). A file that is shorter or longer than its size said
    is read to its end.

    Raises:
        OSError: as ``open`` and ``read`` (missing file, a folder, no permission).
    """
    fd = os.open(path, os.O_RDONLY | getattr(os, "O_BINARY", 0))
    try:
        size = os.fstat(fd).st_size
        data = os.read(fd, size + 1)  # the whole of a regular file; one byte more sees it grown
        if len(data) == size:
            return data
        chunks = [data]
        while True:
            more = os.read(fd, max(size, 1 << 16))
            if not more:
                return b"".join(chunks)
            chunks.append(more)
    finally:
        os.close(fd)


def read_ends(path: str | Path, n: int = ENDS) -> tuple[bytes, bytes, int]:
    """A file's first and last ``n`` bytes (one block where the file is no longer) and its
    size, in five system calls or fewer (open, size, two positioned reads, close).

    Raises:
        OSError: as ``open`` and ``read``.
    """
    if not hasattr(os, "pread"):  # Windows: a file object
        with open(path, "rb") as f:
            f.seek(0, 2)
            total = f.tell()
            f.seek(0)
            head = f.read(n)
            f.seek(max(total - n, 0))
            return head, f.read(), total
    fd = os.open(path, os.O_RDONLY)
    try:
        total = os.fstat(fd).st_size
        head = os.pread(fd, n, 0)
        if total <= n and len(head) == total:
            return head, head, total
        tail = os.pread(fd, n, max(total - n, 0))
        return head, tail, total
    finally:
        os.close(fd)
