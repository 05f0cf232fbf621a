"""XYZ, TXT, CSV and PTS text: space, tab, comma or semicolon separated, optional header
or count lines; the first three numeric columns are x, y, z.

Bounded work per byte, whatever the bytes: lines are split into tokens (no regular
expression), every line is capped in length before it is decoded, and the rows are parsed by
compiled code (:mod:`analysis.io._rows`, plain decimal rows) or else numpy's C parser, in blocks
of ``BLOCK_BYTES``, so memory is one block plus the points.
"""

from __future__ import annotations

import io
import warnings
from pathlib import Path

import numpy as np

from analysis.errors import CorruptFileError, EmptyCloudError, TooManyPointsError
from analysis.io._common import DEFAULT_MAX_POINTS, CloudMetadata, human_bytes

# A point row is x y z and a few attributes (colour, intensity, normals, time, ...): no
# writer we know puts more than ~20 numbers on a row, 30 leaves room.
MIN_COLUMNS, MAX_COLUMNS = 3, 30
# 30 numbers of up to 40 characters each and their separators fit in 1.3 KB; a 4 KiB line is
# no point row. The cap is what keeps one 54 MB "line" from being decoded at all.
MAX_LINE_BYTES = 4096
# Bytes of text parsed at once (analysis.io._rows, or numpy): ~0.7M short rows, a few tens of MB while parsing
# (a block of nothing but newlines costs 16 bytes per byte in line-end positions: 64 MB).
BLOCK_BYTES = 4 * 1024 * 1024
# Header and count lines tolerated before the first row (PTS, CSV headers, comments).
MAX_HEADER_LINES = 100
# Bytes read per step while measuring an over-long line for its error message.
_MEASURE_STEP = 1024 * 1024
# A number token is at most this long ("-1.2345678901234567e-308" is 24).
_MAX_TOKEN = 64
# Line cap for declared columns (PLY/PCD ascii): a number and its separator in 48 bytes.
_BYTES_PER_NUMBER = 48
_NUMBER_CHARS = frozenset(b"0123456789+-.eE")
_SPECIAL = frozenset((b"nan", b"+nan", b"-nan", b"inf", b"+inf", b"-inf"))
_SEPARATORS = bytes.maketrans(b",;", b"  ")


def _is_number(tok: bytes) -> bool:
    """A decimal number (or nan/inf) as numpy's parser reads it; linear in ``len(tok)``."""
    if len(tok) > _MAX_TOKEN:
        return False
    if tok.lower() in _SPECIAL:
        return True
    if not _NUMBER_CHARS.issuperset(tok):
        return False
    try:
        float(tok)
    except ValueError:
        return False
    return True


def count_numbers(line: bytes, *, cut: bool = False) -> int | None:
    """How many numbers ``line`` holds (separated by blanks, commas or semicolons), or None
    when a token is not a number. ``cut``: the line was cut off, its last token is ignored."""
    toks = line.translate(_SEPARATORS).split()
    if cut and toks:
        toks = toks[:-1]
    if not all(_is_number(t) for t in toks):
        return None
    return len(toks)


def looks_like_xyz(head: bytes, *, whole: bool = True) -> bool:
    """True when the first lines are text and at least one holds three or more numbers.

    ``head`` is a bounded prefix of the file (``whole``: the entire file); the work is linear
    in its length. A line cut off by the prefix is judged by its complete tokens, so a file
    whose first line is too long still sniffs as text and the reader says how long it is.
    """
    if b"\x00" in head:
        return False
    try:
        head.decode("utf-8")
    except UnicodeDecodeError as exc:
        if whole or exc.reason != "unexpected end of data":  # only a character cut by the prefix is fine
            return False
    lines = head.split(b"\n")
    cut = not whole and not head.endswith(b"\n")
    if len(lines) > 20:
        lines, cut = lines[:20], False
    counts = [count_numbers(line, cut=cut and k == len(lines) - 1) for k, line in enumerate(lines)]
    rows = sum(1 for c in counts if c is not None and c >= MIN_COLUMNS)
    nonblank = sum(1 for line in lines if line.strip())
    return rows >= 1 and rows >= nonblank - 3


def _delimiter(line: bytes) -> str | None:
    if b"," in line:
        return ","
    if b";" in line:
        return ";"
    return None


def _line_cap(max_cols: int) -> int:
    return max(MAX_LINE_BYTES, _BYTES_PER_NUMBER * max_cols)


def _too_long(name: str, line_no: int, length: int, max_cols: int) -> CorruptFileError:
    return CorruptFileError(
        f"{name}: line {line_no} is {human_bytes(length)} long; a point row has {MIN_COLUMNS} to {max_cols} numbers "
        f"(lines are limited to {human_bytes(_line_cap(max_cols))})."
    )


def _rest_of_line(fh, seen: int) -> int:
    """The full length of a line of which ``seen`` bytes were read: read on to its end in
    bounded steps, keeping nothing (linear in the line, constant memory)."""
    length = seen
    while step := fh.read(_MEASURE_STEP):
        nl = step.find(b"\n")
        if nl >= 0:
            return length + nl
        length += len(step)
    return length


def read_line(fh, name: str, line_no: int, max_cols: int = MAX_COLUMNS) -> bytes:
    """One line of ``fh`` (with its newline; b"" at the end), refused when over-long."""
    cap = _line_cap(max_cols)
    raw = fh.readline(cap + 1)
    if len(raw) > cap and not raw.endswith(b"\n"):
        raise _too_long(name, line_no, _rest_of_line(fh, len(raw)), max_cols)
    return raw


def _blocks(fh, name: str, first_line: int, max_cols: int, block_bytes: int):
    """Yield (block of whole lines, number of its first line, the positions of its newlines),
    contiguous from the current position; every line is checked against the length cap before
    anything is decoded."""
    cap = _line_cap(max_cols)
    carry = b""
    line_no = first_line
    while True:
        data = fh.read(block_bytes)
        buf = carry + data if carry else data
        if not data:
            if buf:
                yield buf, line_no, np.flatnonzero(np.frombuffer(buf, dtype=np.uint8) == 10)
            return
        cut = buf.rfind(b"\n") + 1
        block, carry = buf[:cut], buf[cut:]
        ends = np.flatnonzero(np.frombuffer(block, dtype=np.uint8) == 10)
        if len(ends):
            lengths = np.diff(ends, prepend=-1) - 1
            worst = int(np.argmax(lengths))
            if lengths[worst] > cap:
                raise _too_long(name, line_no + worst, int(lengths[worst]), max_cols)
        if len(carry) > cap:
            raise _too_long(name, line_no + len(ends), _rest_of_line(fh, len(carry)), max_cols)
        if block:
            yield block, line_no, ends
        line_no += len(ends)


def skip_lines(fh, n: int, *, name: str, max_cols: int = MAX_COLUMNS) -> None:
    """Move ``fh`` past ``n`` lines (the elements a PLY file stores before its vertices)."""
    start, consumed = fh.tell(), 0
    if n <= 0:
        return
    for block, _, ends in _blocks(fh, name, 1, max_cols, BLOCK_BYTES):
        if n <= len(ends):
            fh.seek(start + consumed + int(ends[n - 1]) + 1)
            return
        n -= len(ends)
        consumed += len(block)
    raise CorruptFileError(f"{name} is truncated: {n} of the lines announced before the points are missing.")


def parse_numeric_lines(
    fh,
    count: int | None,
    cols,
    *,
    name: str,
    delimiter=None,
    max_cols: int = MAX_COLUMNS,
    max_points: int = DEFAULT_MAX_POINTS,
    first_line: int = 1,
    block_bytes: int = BLOCK_BYTES,
    sink,
) -> int:
    """Parse ``count`` (or all remaining) text rows of ``fh`` (binary file object), handing
    each block's columns ``cols`` to ``sink`` as float64 (M, 3); returns the number of rows.

    ``max_cols`` sets the line-length cap (a row of ``max_cols`` numbers); ``first_line`` is
    the file's line number at the current position, for messages. Raises CorruptFileError
    (an over-long line, a row that is not numeric, fewer rows than ``count``) and
    TooManyPointsError (more than ``max_points`` rows).
    """
    from analysis.io._rows import plain_rows  # numba: loaded with the first text cloud, not by the API's imports

    cols = list(cols)
    read = 0
    for block, line_no, ends in _blocks(fh, name, first_line, max_cols, block_bytes):
        want = None if count is None else count - read
        part = plain_rows(block, ends, cols, delimiter, want)
        if part is None:  # not plain rows: numpy parses them, or says what is wrong
            part = _numpy_rows(block, cols, delimiter, want, name, line_no)
        sink.add_xyz(part)
        read += len(part)
        if read > max_points:
            raise TooManyPointsError(
                f"{name} holds more than {max_points:,} points, the limit of one analysis; "
                "thin the cloud (a 1 cm voxel filter) or split it."
            )
        if count is not None and read >= count:
            break
    if count is not None and read < count:
        raise CorruptFileError(f"{name} is truncated: {read} of the {count} announced points are present.")
    return read


def _numpy_rows(block: bytes, cols: list, delimiter, want, name: str, line_no: int) -> np.ndarray:
    """The rows of ``block`` as numpy's parser reads them (any row the text readers accept)."""
    try:
        with warnings.catch_warnings():  # "no data" and "empty line not counted" are no news here
            warnings.simplefilter("ignore", UserWarning)
            return np.loadtxt(
                io.StringIO(block.decode("utf-8", errors="replace")),
                delimiter=delimiter,
                usecols=cols,
                dtype=np.float64,
                ndmin=2,
                comments="#",
                max_rows=want,
            )
    except ValueError as exc:
        raise CorruptFileError(
            f"{name}: in the rows from line {line_no}, a row is not numeric or has fewer than {max(cols) + 1} "
            f"columns ({exc})."
        ) from exc


def _skip_header(fh, name: str) -> tuple[int, int | None, bytes]:
    """Skip header and count lines: everything before the first numeric row. Returns the
    number of lines skipped, a declared point count (PTS) or None, and the first row."""
    count = None
    for header_lines in range(MAX_HEADER_LINES + 1):
        pos = fh.tell()
        line = read_line(fh, name, header_lines + 1)
        if not line:
            raise EmptyCloudError(f"{name} holds no numeric x y z rows.")
        n = count_numbers(line)
        if n is not None and n >= MIN_COLUMNS:
            if n > MAX_COLUMNS:
                raise CorruptFileError(
                    f"{name}: line {header_lines + 1} has {n} numbers; a point row has "
                    f"{MIN_COLUMNS} to {MAX_COLUMNS} numbers."
                )
            fh.seek(pos)
            return header_lines, count, line
        stripped = line.strip()
        if stripped.isdigit() and len(stripped) <= 19 and count is None:
            count = int(stripped)  # PTS / some XYZ writers put the point count first
    raise CorruptFileError(f"{name}: no numeric x y z rows in the first {MAX_HEADER_LINES} lines.")


def read_xyz(path: Path, sink, *, chunk_points: int, max_points: int = DEFAULT_MAX_POINTS) -> CloudMetadata:
    """Read a text cloud into ``sink``, block by block. ``chunk_points`` is unused (text is
    parsed in byte blocks)."""
    name = path.name
    with open(path, "rb") as fh:
        header_lines, count, first = _skip_header(fh, name)
        n = parse_numeric_lines(
            fh,
            None,
            (0, 1, 2),
            name=name,
            delimiter=_delimiter(first),
            max_points=max_points,
            first_line=header_lines + 1,
            sink=sink,
        )
    fmt = {".pts": "pts", ".csv": "csv", ".txt": "txt"}.get(path.suffix.lower(), "xyz")
    if n == 0:
        raise EmptyCloudError(f"{name} holds no numeric x y z rows.")
    extra = {"header_lines": header_lines}
    if count is not None and count != n:
        extra["declared_count"] = count
    return CloudMetadata(source_format=fmt, point_count=n, extra=extra)
