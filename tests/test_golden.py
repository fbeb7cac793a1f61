"""Every seed-fixed output of the commands equals the recorded one (``tests/golden.py``)."""

import json

import pytest

from tests.golden import GOLDEN, produce


def _differences(new, old, path="") -> list[str]:
    if isinstance(old, dict) and isinstance(new, dict):
        out = [f"{path}.{k}: missing" for k in old.keys() - new.keys()]
        out += [f"{path}.{k}: new" for k in new.keys() - old.keys()]
        for k in old.keys() & new.keys():
            out += _differences(new[k], old[k], f"{path}.{k}")
        return out
    if isinstance(old, list) and isinstance(new, list) and len(old) == len(new):
        return [d for k, (a, b) in enumerate(zip(new, old)) for d in _differences(a, b, f"{path}[{k}]")]
    return [] if new == old else [f"{path}: {old!r} -> {new!r}"]


@pytest.mark.slow
def test_seed_fixed_outputs_are_unchanged(tmp_path):
    recorded = json.loads(GOLDEN.read_text())
    fresh = json.loads(json.dumps(produce(tmp_path)))  # the same JSON round trip as the record
    changed = _differences(fresh, recorded)
    assert not changed, "seed-fixed outputs moved:\n" + "\n".join(sorted(changed)[:40])
