"""Helpers shared by the text parsers: line splitting and strict number tokens.

Every parser in :mod:`aramvs.data` reads untrusted text; these helpers make the failure
modes uniform (a :class:`~aramvs.errors.SceneFormatError` naming file and line) and keep
Python's permissive conversions out (``float("1_0")``, ``int("\u0661")``, the 4300-digit
``int`` limit, ``float("nan")``).
"""
from __future__ import annotations

import math
import re
from pathlib import Path

from aramvs.errors import SceneFormatError
from aramvs.fsutil import read_file

_FLOAT = re.compile(r"[+-]?(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?", re.ASCII)
_NONFINITE = re.compile(r"[+-]?(?:nan|inf|infinity)", re.IGNORECASE)
_INT = re.compile(r"[+-]?\d{1,18}", re.ASCII)
_UINT = re.compile(r"\d{1,18}", re.ASCII)
_LINE_BREAK = re.compile(r"\r\n|\n|\r")


def decode_text(data: bytes, path: Path, what: str) -> str:
    """UTF-8 text of a file (a BOM is dropped), or a SceneFormatError naming it."""
    try:
        text = data.decode("utf-8-sig")
    except UnicodeDecodeError as e:
        raise SceneFormatError(path, f"{what} is not UTF-8 text (byte {e.start})") from None
    if "\x00" in text:
        raise SceneFormatError(path, f"{what} contains NUL bytes (binary file?)")
    return text


def read_text(path: str | Path, what: str) -> str:
    path = Path(path)
    try:
        data = read_file(path)
    except OSError as e:
        raise SceneFormatError(path, f"cannot read {what}: {e.strerror or e}") from None
    return decode_text(data, path, what)


def token_lines(text: str, *, comment: str | None = None) -> list[tuple[int, list[str]]]:
    """Non-empty lines as ``(1-based line number, whitespace-split tokens)``.

    Lines are split on ``\\n``, ``\\r\\n`` and ``\\r`` only, so numbers match what an
    editor shows. Lines whose first token starts with ``comment`` are skipped.
    """
    out = []
    for i, ln in enumerate(_LINE_BREAK.split(text)):
        toks = ln.split()
        if toks and not (comment and toks[0].startswith(comment)):
            out.append((i + 1, toks))
    return out


def to_float(tok: str, path: Path, line: int | None, what: str = "number") -> float:
    """A finite float from an ASCII decimal token."""
    if _FLOAT.fullmatch(tok):
        v = float(tok)
        if math.isfinite(v):
            return v
        raise SceneFormatError(path, f"{what} {tok[:30]!r} overflows", line=line)
    if _NONFINITE.fullmatch(tok):
        raise SceneFormatError(path, f"non-finite {what} {tok!r}", line=line)
    raise SceneFormatError(path, f"expected a {what}, got {tok[:30]!r}", line=line)


def to_int(tok: str, path: Path, line: int | None, what: str = "integer", *, unsigned: bool = True) -> int:
    """An int from an ASCII decimal token of at most 18 digits."""
    if (_UINT if unsigned else _INT).fullmatch(tok):
        return int(tok)
    kind = "non-negative integer" if unsigned else "integer"
    raise SceneFormatError(path, f"expected a {what} ({kind}), got {tok[:30]!r}", line=line)


def leading_count(rows: list[tuple[int, list[str]]], path: Path, file_kind: str, noun: str) -> int:
    """The count on the first line of ``rows`` (from :func:`token_lines`), which must hold
    exactly one non-negative integer ("the number of <noun>"); errors name file and line."""
    if not rows:
        raise SceneFormatError(path, f"empty {file_kind} file")
    n0, t0 = rows[0]
    if len(t0) != 1:
        raise SceneFormatError(path, f"first line must be the number of {noun}, got {' '.join(t0)[:40]!r}", line=n0)
    return to_int(t0[0], path, n0, f"number of {noun}")
