"""What the commands share about their arguments: typed flags that refuse nonsense by name.

Each function here is an argparse ``type=``: a bad value ends the command before any work with
``error: argument --flag: ...`` and exit status 2, never a traceback. ``output_file`` and
``output_dir`` refuse a path that cannot become what is asked (an existing directory where a file
is meant, a file where a folder is meant, a parent that is a file) before anything is computed;
``writable_dir`` creates a folder at write time and names the flag when the system refuses.
"""

from __future__ import annotations

import argparse
import math
import os
import re
import sys
from pathlib import Path

from vecsim.inputs.files import DECIMAL
from vecsim.inputs.limits import MAX_MAGNITUDE, MAX_SEED

INTEGER = re.compile(r"\s*[+-]?\d+\s*", re.ASCII)  # 0-9 only: int() also reads other scripts' digits
NON_FINITE = ("nan", "inf", "infinity")  # read, so that the range checks can name them


class UsageError(ValueError):
    """An argument that cannot be used, found after parsing; the message names the flag."""


def decimal(text: str) -> float:
    """``text`` as a float when it is a decimal number, or nan or inf (for the caller's range
    check to refuse by name); else ValueError. Python's float() also reads ``1_000``, which a
    flag should not mean."""
    if DECIMAL.fullmatch(text) or text.strip().lower().lstrip("+-") in NON_FINITE:
        return float(text)
    raise ValueError(f"not a decimal number: {text!r}")


def integer(text: str) -> int:
    """``text`` as an int when it is decimal digits with an optional sign; else ValueError."""
    if INTEGER.fullmatch(text):
        return int(text)
    raise ValueError(f"not an integer: {text!r}")


def number_flag(text: str) -> float:
    """A float flag's value: a decimal number (nan and inf too, for the range checks to name),
    not subnormal."""
    try:
        value = decimal(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a number, got {text!r}") from None
    if value != 0 and abs(value) < sys.float_info.min:
        raise argparse.ArgumentTypeError(
            f"must be 0 or at least {sys.float_info.min:.3g} in size, got {text!r}"
        )
    return value


def integer_flag(text: str) -> int:
    """An int flag's value: decimal digits (not ``1_000``)."""
    try:
        return integer(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be an integer, got {text!r}") from None


def positive_int(text: str) -> int:
    """An integer >= 1."""
    try:
        value = integer(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be an integer >= 1, got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be an integer >= 1, got {text!r}")
    return value


def _finite_positive(text: str) -> float:
    try:
        value = decimal(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a number > 0, got {text!r}") from None
    if not (math.isfinite(value) and value > 0):
        raise argparse.ArgumentTypeError(f"must be a finite number > 0, got {text!r}")
    return value


def positive_float(text: str) -> float:
    """A finite number > 0, of normal size (not subnormal, at most MAX_MAGNITUDE)."""
    value = _finite_positive(text)
    if value < sys.float_info.min:  # subnormal: it divides to infinity and multiplies to nothing
        raise argparse.ArgumentTypeError(f"must be at least {sys.float_info.min:.3g}, got {text!r}")
    if value > MAX_MAGNITUDE:
        raise argparse.ArgumentTypeError(f"must be at most {MAX_MAGNITUDE:g}, got {text!r}")
    return value


def multiplier(text: str) -> float:
    """A multiplier that may be 0: 0, or a number that ``positive_float`` takes."""
    try:
        if decimal(text) == 0.0:
            return 0.0
    except ValueError:
        pass  # positive_float names what is wrong with it
    try:
        return positive_float(text)
    except argparse.ArgumentTypeError:
        raise argparse.ArgumentTypeError(f"must be 0 or a finite number > 0, got {text!r}") from None


def seed_int(text: str) -> int:
    """A seed: an integer in 0..2**31 - 1."""
    try:
        value = integer(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be an integer, got {text!r}") from None
    if not 0 <= value <= MAX_SEED:
        raise argparse.ArgumentTypeError(f"must be in 0..{MAX_SEED}, got {text!r}")
    return value


def bounded_float(high: float, low: float = 0.0):
    """A finite number > 0, at least ``low`` and at most ``high`` (gamma: beyond 1e6 every soft-DTW
    is one number; a subnormal one divides to infinity)."""

    def parse(text: str) -> float:
        value = _finite_positive(text)
        if value > high:
            raise argparse.ArgumentTypeError(f"must be at most {high:g}, got {text!r}")
        if value < low:
            raise argparse.ArgumentTypeError(f"must be at least {low:g}, got {text!r}")
        return positive_float(text)  # and of normal size

    return parse


def bounded_int(high: int, low: int = 1):
    """An integer in ``low``..``high`` (low >= 1)."""

    def parse(text: str) -> int:
        value = positive_int(text)
        if not low <= value <= high:
            raise argparse.ArgumentTypeError(
                f"must be at most {high}, got {text!r}"
                if value > high
                else f"must be at least {low}, got {text!r}"
            )
        return value

    return parse


def number_list(kind=float, bounds: tuple | None = None, zero: bool = False):
    """Comma-separated finite numbers > 0 (``kind`` float or int; >= 0 with ``zero``), at least
    one, none twice (a value given twice would be counted twice); with ``bounds`` (low, high),
    each within them."""

    def parse(text: str) -> list:
        try:
            values = [(decimal if kind is float else integer)(v) for v in text.split(",")]
        except ValueError:
            raise argparse.ArgumentTypeError(f"must be comma-separated numbers, got {text!r}") from None
        if not values or not all(math.isfinite(v) and (v > 0 or zero and v == 0) for v in values):
            least = ">= 0" if zero else "> 0"
            raise argparse.ArgumentTypeError(f"must be finite numbers {least}, got {text!r}")
        if bounds is not None and not all(bounds[0] <= v <= bounds[1] for v in values):
            raise argparse.ArgumentTypeError(f"must each be in [{bounds[0]:g}, {bounds[1]:g}], got {text!r}")
        if not all(v == 0 or sys.float_info.min <= v <= MAX_MAGNITUDE for v in values):
            low = "0" if zero else f"{sys.float_info.min:.3g}"
            raise argparse.ArgumentTypeError(f"must each be in [{low}, {MAX_MAGNITUDE:g}], got {text!r}")
        if len(set(values)) < len(values):
            raise argparse.ArgumentTypeError(f"must not repeat a value, got {text!r}")
        return values

    return parse


def device(text: str) -> str:
    """A torch device that exists on this machine: ``cpu``, ``cuda`` or ``cuda:N``."""
    import torch

    try:
        parsed = torch.device(text)
    except (RuntimeError, ValueError):
        raise argparse.ArgumentTypeError(f"{text!r} is not a torch device (cpu, cuda, cuda:0, ...)") from None
    if parsed.type == "cuda" and not torch.cuda.is_available():
        raise argparse.ArgumentTypeError(f"{text}: CUDA is not available on this machine")
    if parsed.type not in ("cpu", "cuda"):
        raise argparse.ArgumentTypeError(f"{text}: only cpu and cuda devices are supported")
    return text


def printable_path(text: str) -> str:
    """A path to write, with no control character (a newline or an escape sequence in a file
    name breaks every listing of it, and is printed to the terminal as it is)."""
    if not text.isprintable():
        raise argparse.ArgumentTypeError(f"{text!r} holds a control character; give a printable path")
    return text


def _parent_problem(path: Path) -> str | None:
    for parent in path.parents:
        if parent.exists():
            return None if parent.is_dir() else f"{parent} is a file, not a folder"
    return None


NAME_MAX = 255  # bytes of one file name on Linux, macOS and Windows file systems


def _path_type(parse):
    """An argparse type over paths whose checks may meet a refusal of the system (a name too
    long, a folder that cannot be searched): that is an argument error naming the path."""

    def checked(text: str) -> Path:
        too_long = [part for part in Path(text).parts if len(os.fsencode(part)) > NAME_MAX]
        if too_long:
            raise argparse.ArgumentTypeError(
                f"{text}: a file name of {len(os.fsencode(too_long[0]))} bytes; at most {NAME_MAX}"
            )
        try:
            return parse(text)
        except OSError as err:
            raise argparse.ArgumentTypeError(f"{text}: {err.strerror}") from None

    checked.__doc__ = parse.__doc__
    return checked


@_path_type
def input_file(text: str) -> Path:
    """An existing file (not a folder)."""
    path = Path(text)
    if path.is_dir():
        raise argparse.ArgumentTypeError(f"{text} is a directory, not a file")
    if not path.exists():
        raise argparse.ArgumentTypeError(f"{text}: no such file")
    return path


@_path_type
def input_dir(text: str) -> Path:
    """An existing folder (a training run's)."""
    path = Path(text)
    if not path.is_dir():
        raise argparse.ArgumentTypeError(
            f"{text}: no such folder" if not path.exists() else f"{text} is a file, not a folder"
        )
    return path


def output_file(*suffixes: str):
    """A file to write, ending in one of ``suffixes``: not a folder, with no file among its parents."""

    @_path_type
    def parse(text: str) -> Path:
        path = Path(printable_path(text))
        if suffixes and path.suffix.lower() not in suffixes:
            raise argparse.ArgumentTypeError(f"{text} must end in {' or '.join(suffixes)}")
        if path.is_dir():
            raise argparse.ArgumentTypeError(f"{text} is a directory, not a file")
        problem = _parent_problem(path)
        if problem:
            raise argparse.ArgumentTypeError(f"{text}: {problem}")
        return path

    return parse


@_path_type
def output_dir(text: str) -> Path:
    """A folder to write into: absent (it is created) or a folder, with no file among its parents."""
    path = Path(printable_path(text))
    if path.exists() and not path.is_dir():
        raise argparse.ArgumentTypeError(f"{text} is a file, not a folder")
    problem = _parent_problem(path)
    if problem:
        raise argparse.ArgumentTypeError(f"{text}: {problem}")
    return path


def interrupted(out: Path | None = None) -> int:
    """What a command says on Ctrl-C, instead of a traceback: that ``out`` (what it writes) is
    as it was; the exit status a shell gives a command ended by SIGINT."""
    where = f"{out} is as it was" if out is not None else "nothing was written"
    print(f"interrupted: {where}", file=sys.stderr)
    return 130


def replaceable(path: Path, overwrite: bool, flag: str) -> None:
    """Refuse (UsageError) an existing ``path`` unless ``overwrite`` (the command's --overwrite)."""
    if os.path.lexists(path) and not overwrite:
        raise UsageError(f"{flag} {path} exists: give --overwrite to replace it, or another {flag}")


def writable_dir(path: Path, flag: str) -> Path:
    """Create ``path`` (and its parents); a refusal of the system is a UsageError naming ``flag``."""
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise UsageError(f"{flag} {path}: cannot create the folder ({err.strerror})") from None
    return path
