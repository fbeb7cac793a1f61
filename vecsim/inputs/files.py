"""Reading the project's input files (manifests, scenarios, sequences, telemetry), and writing
output files whole.

Whatever is wrong with a file, the error names the file and what was expected of it, and is of
the caller's error class (``ManifestError``, ``ScenarioError``, ...): a directory where a file
belongs, a binary or non-UTF-8 file, TOML or JSON that does not parse (nested too deep, an
integer of thousands of digits included), a table with a key it does not know. A UTF-8 byte-order
mark, as spreadsheets write it, is accepted.
"""

from __future__ import annotations

import contextlib
import csv
import hashlib
import io
import json
import math
import os
import re
import sys
import tomllib
from pathlib import Path

from vecsim.inputs.limits import MAX_MAGNITUDE


@contextlib.contextmanager
def replacing(path: str | Path):
    """A temporary path beside ``path`` (same suffix) for the block to write; renamed over
    ``path`` when the block succeeds, removed when it fails. A reader never sees half a file, a
    failed write leaves the old file as it was, and a symbolic link at ``path`` is replaced, never
    written through (into another run's folder)."""
    path = Path(path)
    tmp = path.with_name(f".{path.stem}.partial{path.suffix}")
    if len(os.fsencode(tmp.name)) > 255:  # a legal long name: the temporary one by its digest
        digest = hashlib.sha256(os.fsencode(path.name)).hexdigest()[:16]
        tmp = path.with_name(f".{digest}.partial{path.suffix}")
    try:
        yield tmp
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)


def write_figure(fig, path: str | Path) -> None:
    """A matplotlib figure laid out tight, written whole to ``path`` (``replacing``; 100 dpi, the
    format by the suffix, which the temporary name keeps), then closed."""
    import matplotlib.pyplot as plt

    fig.tight_layout()
    with replacing(path) as tmp:
        fig.savefig(tmp, dpi=100)
    plt.close(fig)


def write_text(path: str | Path, text: str) -> None:
    """Write ``text`` to ``path`` whole (``replacing``)."""
    with replacing(path) as tmp:
        tmp.write_text(text)


def read_text(path: str | Path, kind: str, error: type[Exception]) -> str:
    """The text of a UTF-8 file; ``kind`` says what it should be ("manifest", "sequence", ...)."""
    path = Path(path)
    if path.is_dir():
        raise error(f"{path}: is a directory, not a {kind} file")
    try:
        data = path.read_bytes()
    except FileNotFoundError:
        raise error(f"{path}: no such {kind} file") from None
    except OSError as err:
        raise error(f"{path}: cannot read the {kind} file ({err.strerror})") from None
    try:
        return data.decode("utf-8-sig")
    except UnicodeDecodeError as err:
        raise error(
            f"{path}: not a text file in UTF-8 (byte {err.start} is {data[err.start]:#04x}); a {kind} is text"
        ) from None


def read_toml(path: str | Path, kind: str, error: type[Exception]) -> dict:
    """A TOML file's tables."""
    text = read_text(path, kind, error)
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as err:
        raise error(f"{path}: not valid TOML: {err}") from None
    except (ValueError, RecursionError) as err:  # an integer too long to convert, nesting too deep
        raise error(f"{path}: not valid TOML: {type(err).__name__}: {str(err)[:120]}") from None


def content_digest(data) -> str:
    """16 hex digits of the SHA-256 of ``data`` (a file's parsed tables) as canonical JSON: the same
    for the same content, whatever its comments, spacing or key order."""
    text = json.dumps(data, sort_keys=True, default=str, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def _no_constant(name: str):
    raise ValueError(f"{name} is not a number in strict JSON")


def _no_repeats(pairs: list) -> dict:
    keys = [key for key, _ in pairs]
    repeated = sorted({key for key in keys if keys.count(key) > 1})
    if repeated:
        raise ValueError(f"the key {repeated[0]!r} is given twice in one object")
    return dict(pairs)


def read_json(path: str | Path, kind: str, error: type[Exception]):
    """A JSON file's value, read strictly: NaN and Infinity, which Python's json accepts but JSON
    does not, and a key given twice in one object (JSON keeps the last silently) are refused."""
    text = read_text(path, kind, error)
    try:
        return json.loads(text, parse_constant=_no_constant, object_pairs_hook=_no_repeats)
    except json.JSONDecodeError as err:
        raise error(f"{path}: not valid JSON: {err}") from None
    except RecursionError:
        raise error(f"{path}: not valid JSON: nested too deep") from None
    except ValueError as err:  # an integer too long to convert
        raise error(f"{path}: not valid JSON: {str(err)[:120]}") from None


DECIMAL = re.compile(r"\s*[+-]?(\d+\.?\d*|\.\d+)([eE][+-]?\d+)?\s*", re.ASCII)  # what a CSV number may be


def read_csv_columns(path: str | Path, kind: str, error: type[Exception]) -> dict:
    """The columns (name -> list of floats) of a CSV file of numbers with a header, read strictly:
    every column name once, every row as many fields as the header, every field a decimal number
    (not NaN or infinity, not ``1_000``, which Python's float() accepts; a decimal comma splits a
    field, so its row is too long). Empty lines are skipped."""
    text = read_text(path, kind, error)
    try:
        rows = list(csv.reader(io.StringIO(text, newline="")))
    except csv.Error as err:
        raise error(f"{path}: not a readable {kind} ({err})") from None
    lines = [(n, row) for n, row in enumerate(rows, start=1) if any(field.strip() for field in row)]
    if not lines:
        raise error(f"{path}: empty; a {kind} starts with a header line")
    header = [name.strip() for name in lines[0][1]]
    twice = sorted({name for name in header if header.count(name) > 1})
    if twice:
        raise error(f"{path}: the header names the column {twice[0]!r} twice")
    columns = {name: [] for name in header}
    for n, row in lines[1:]:
        if len(row) != len(header):
            raise error(f"{path}: line {n} has {len(row)} fields, the header {len(header)}")
        for name, field in zip(header, row):
            if not DECIMAL.fullmatch(field):
                raise error(f"{path}: line {n}: {name} is {field[:40]!r}, not a decimal number")
            columns[name].append(float(field))
    return columns


def as_number(value, limit: float = MAX_MAGNITUDE) -> float | None:
    """``value`` as a float when it is a real number (not a bool) of magnitude at most ``limit``;
    else None (NaN, infinity, an integer too large for a float, a subnormal number, a string)."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return None
    try:
        number = float(value)
    except OverflowError:
        return None
    subnormal = 0 < abs(number) < sys.float_info.min  # it divides to infinity
    return number if math.isfinite(number) and abs(number) <= limit and not subnormal else None


def typed_value(value, kind: type, where: str, error: type[Exception]):
    """``value`` checked against ``kind`` (float: a finite number of magnitude at most
    MAX_MAGNITUDE, returned as a float; int, str: that type, never a bool); else ``error`` naming
    ``where`` and the value."""
    if kind is float and isinstance(value, (int, float)) and not isinstance(value, bool):
        number = as_number(value)
        if number is None:
            raise error(
                f"{where} must be finite and at most {MAX_MAGNITUDE:g} in magnitude, not subnormal, "
                f"got {value!r}"
            )
        return number
    if isinstance(value, bool) or not isinstance(value, kind):
        raise error(f"{where} must be {kind.__name__}, got {value!r}")
    return value


def check_table(source: str, name: str, table, known, error: type[Exception]) -> dict:
    """``table`` when it is a table whose keys are all in ``known``; else ``error`` naming the file,
    the table (``name``, dotted; "" for the top level) and the first unknown key."""
    where = f"[{name}]" if name else "the top level"
    if not isinstance(table, dict):
        raise error(f"{source}: {where} must be a table, got {table!r}")
    unknown = sorted(set(table) - set(known))
    if unknown:
        key = f"{name}.{unknown[0]}" if name else unknown[0]
        raise error(f"{source}: unknown key {key} (known keys of {where}: {sorted(known)})")
    return table
