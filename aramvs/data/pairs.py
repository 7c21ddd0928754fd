"""``pair.txt``: for every reference view, its source views ranked by score.

Layout::

    N
    ref_id
    k  src_1 score_1  src_2 score_2 ...
    ... (N blocks)

Blank lines are ignored. View ids are non-negative integers; scores are finite numbers
(negative scores occur, e.g. cosines of large viewing angles). A view listed twice, a
source listed twice for one reference and a view listed as its own source are errors.
"""
from __future__ import annotations

from pathlib import Path

from aramvs.data._text import decode_text, leading_count, to_float, to_int, token_lines
from aramvs.errors import SceneFormatError
from aramvs.fsutil import read_file, write_text_atomic

Pairs = dict[int, list[tuple[int, float]]]


def parse_pairs_lines(text: str, path: str | Path = "<pair.txt>") -> tuple[Pairs, dict[int, tuple[int, int]]]:
    """Like :func:`parse_pairs`, also returning where each reference is in the file:
    ``{ref: (line of its id, line of its source list)}``, for error messages."""
    path = Path(path)
    lines = token_lines(text)
    count = leading_count(lines, path, "pair", "views")
    if len(lines) != 1 + 2 * count:
        last = lines[-1][0]
        raise SceneFormatError(path, f"expected {count} views ({1 + 2 * count} non-empty lines), "
                               f"got {len(lines)} non-empty lines", line=last)
    out: Pairs = {}
    where: dict[int, tuple[int, int]] = {}
    for k in range(count):
        nr, tr = lines[1 + 2 * k]
        ns, ts = lines[2 + 2 * k]
        if len(tr) != 1:
            raise SceneFormatError(path, f"expected a view id, got {' '.join(tr)[:40]!r}", line=nr)
        ref = to_int(tr[0], path, nr, "view id")
        if ref in out:
            raise SceneFormatError(path, f"view {ref} listed twice", line=nr)
        m = to_int(ts[0], path, ns, "source count")
        if len(ts) != 1 + 2 * m:
            raise SceneFormatError(path, f"view {ref}: {m} sources need {2 * m} numbers, got {len(ts) - 1}", line=ns)
        srcs: list[tuple[int, float]] = []
        seen = set()
        for j in range(m):
            src = to_int(ts[1 + 2 * j], path, ns, f"source id of view {ref}")
            score = to_float(ts[2 + 2 * j], path, ns, f"score of view {ref}")
            if src == ref:
                raise SceneFormatError(path, f"view {ref} lists itself as a source", line=ns)
            if src in seen:
                raise SceneFormatError(path, f"view {ref} lists source {src} twice", line=ns)
            seen.add(src)
            srcs.append((src, score))
        out[ref] = srcs
        where[ref] = (nr, ns)
    return out, where


def parse_pairs(text: str, path: str | Path = "<pair.txt>") -> Pairs:
    """Parse pair.txt text into ``{ref: [(src, score), ...]}`` in file order.

    Raises:
        SceneFormatError: naming ``path`` and the line for any malformed content.
    """
    return parse_pairs_lines(text, path)[0]


def read_pairs(path: str | Path) -> Pairs:
    """Read a pair file; errors name the file and line."""
    return read_pairs_lines(path)[0]


def read_pairs_lines(path: str | Path) -> tuple[Pairs, dict[int, tuple[int, int]]]:
    """Read a pair file, also returning each reference's lines (see parse_pairs_lines)."""
    path = Path(path)
    try:
        data = read_file(path)
    except OSError as e:
        raise SceneFormatError(path, f"cannot read pair file: {e.strerror or e}") from None
    return parse_pairs_lines(decode_text(data, path, "pair file"), path)


def format_pairs(pairs: Pairs) -> str:
    """Text of a pair file (scores with 6 significant digits)."""
    lines = [str(len(pairs))]
    for ref, srcs in pairs.items():
        lines.append(str(ref))
        lines.append(" ".join([str(len(srcs))] + [f"{s} {sc:.6g}" for s, sc in srcs]))
    return "\n".join(lines) + "\n"


def write_pairs(path: str | Path, pairs: Pairs) -> None:
    """Write a pair file atomically."""
    write_text_atomic(path, format_pairs(pairs))
