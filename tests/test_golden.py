"""Every seed-fixed output of the commands equals the recorded one (``tests/golden.py``).

The records are per machine kind, as the last bits of the numbers depend on the CPU. A fresh
output passes when it equals a record exactly. Where this machine's kind has no record, it passes
when it equals one to round-off instead: every text, count, flag and label the same, every other
number within ``RTOL`` (relative) or ``ATOL`` (absolute, for the round-off errors that some outputs
are), and a number printed in a text also within one unit of its last printed digit.
"""

import json
import math
import re

import pytest

from tests.golden import machine_kind, produce, read_records

RTOL, ATOL = 1e-4, 1e-9
NUMBER = re.compile(r"(-?(?:\d+\.\d*|\.\d+|\d+)(?:[eE][-+]?\d+)?)")  # a number inside a text


def _equal(new, old) -> bool:
    """Exactly equal, of the same type (a count is not a float), NaN equal to NaN."""
    if type(new) is not type(old):
        return False
    return new == old or (isinstance(new, float) and math.isnan(new) and math.isnan(old))


def _close(new, old, unit: float = 0.0) -> bool:
    """Equal to round-off: counts and flags exactly, other numbers within RTOL, ATOL or ``unit``."""
    if isinstance(new, (bool, int)) or isinstance(old, (bool, int)):
        return _equal(new, old)
    if math.isnan(new) or math.isnan(old):
        return math.isnan(new) and math.isnan(old)
    return math.isclose(new, old, rel_tol=RTOL, abs_tol=max(ATOL, unit))


def _same_text(new: str, old: str, tolerant: bool) -> bool:
    if new == old or not tolerant:
        return new == old
    a, b = NUMBER.split(new), NUMBER.split(old)  # odd places hold the numbers
    if len(a) != len(b):
        return False
    for k, (x, y) in enumerate(zip(a, b)):
        if x == y:
            continue
        if k % 2 == 0 or not any(c in x + y for c in ".eE"):
            return False  # the words between the numbers, or a count
        decimals = max(len(v.split(".")[1]) if "." in v and "e" not in v.lower() else 0 for v in (x, y))
        unit = 1.000001 * 10.0**-decimals if decimals else 0.0  # one unit of the last printed digit
        if not _close(float(x), float(y), unit=unit):
            return False
    return True


def _differences(new, old, tolerant: bool = False, path="") -> list[str]:
    """Where ``new`` differs from ``old``: exactly, or with ``tolerant`` beyond round-off."""
    if isinstance(old, dict) and isinstance(new, dict):
        out = [f"{path}.{k}: missing" for k in old.keys() - new.keys()]
        out += [f"{path}.{k}: new" for k in new.keys() - old.keys()]
        for k in old.keys() & new.keys():
            out += _differences(new[k], old[k], tolerant, f"{path}.{k}")
        return out
    if isinstance(old, list) and isinstance(new, list) and len(old) == len(new):
        return [
            d for k, (a, b) in enumerate(zip(new, old)) for d in _differences(a, b, tolerant, f"{path}[{k}]")
        ]
    if isinstance(old, str) and isinstance(new, str):
        same = _same_text(new, old, tolerant)
    elif tolerant and all(isinstance(v, (int, float)) for v in (new, old)):
        same = _close(new, old)
    else:
        same = _equal(new, old)
    return [] if same else [f"{path}: {old!r} -> {new!r}"]


def test_differences_exact_and_to_round_off():
    old = {"n": 3, "x": -1.0, "err": 1e-12, "nan": float("nan"), "ok": True, "label": "full",
           "csv": "update,x\n1,0.5,nan,-2.5e-07\n", "line": "return -0.580, 3190 J"}  # fmt: skip
    assert _differences(dict(old), old) == []
    moved = {**old, "x": -1.00000001, "err": 2e-12, "csv": "update,x\n1,0.50000002,nan,-2.5000001e-07\n",
             "line": "return -0.581, 3190 J"}  # fmt: skip
    assert sorted(d.split(":")[0] for d in _differences(moved, old)) == [".csv", ".err", ".line", ".x"]
    assert _differences(moved, old, tolerant=True) == []
    beyond = [({"n": 4}, ".n"), ({"n": 3.0}, ".n"), ({"ok": 1}, ".ok"), ({"x": -1.001}, ".x"),
              ({"nan": 0.0}, ".nan"), ({"label": "empty"}, ".label"),
              ({"csv": "update,x\n2,0.5,nan,-2.5e-07\n"}, ".csv"),
              ({"csv": "update,x\n1,0.5,0.5,-2.5e-07\n"}, ".csv"),
              ({"line": "return -0.582, 3190 J"}, ".line"),
              ({"line": "return -0.580, 3191 J"}, ".line")]  # fmt: skip
    for change, where in beyond:  # a count, a flag, a number, a label, a count or a number in a text
        assert [d.split(":")[0] for d in _differences({**old, **change}, old, tolerant=True)] == [where]


@pytest.mark.slow
def test_seed_fixed_outputs_are_unchanged(tmp_path):
    records, kind = read_records(), machine_kind()
    assert records, "no tests/data/golden.json: record it with python -m tests.golden --write"
    fresh = json.loads(json.dumps(produce(tmp_path)))  # the same JSON round trip as the record
    exact = {k: _differences(fresh, record) for k, record in records.items()}
    if not all(exact.values()):
        return  # equal to a record
    assert kind not in records, f"seed-fixed outputs moved on {kind}:\n" + "\n".join(sorted(exact[kind])[:40])
    rounded = {k: _differences(fresh, record, tolerant=True) for k, record in records.items()}
    nearest = min(rounded, key=lambda k: len(rounded[k]))
    assert not rounded[nearest], (
        f"seed-fixed outputs moved beyond round-off of the {nearest} record ({kind} has none):\n"
        + "\n".join(sorted(rounded[nearest])[:40])
    )
