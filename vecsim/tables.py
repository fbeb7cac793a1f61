"""The check every TOML table of a manifest or a scenario goes through first."""

from __future__ import annotations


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
