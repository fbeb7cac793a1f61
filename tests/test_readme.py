"""The README's Python examples run as they are written, and its shape stays what a newcomer reads."""

import re
from pathlib import Path

README = Path(__file__).resolve().parents[1] / "README.md"


def python_blocks() -> list[str]:
    return re.findall(r"```python\n(.*?)```", README.read_text(), flags=re.S)


def test_every_python_example_runs():
    blocks = python_blocks()
    assert len(blocks) >= 3
    for block in blocks:
        exec(compile(block, "README.md", "exec"), {})


def test_the_readme_is_short_with_short_paragraphs():
    """About 200 lines, and no paragraph of prose over about 80 words."""
    text = README.read_text()
    assert len(text.splitlines()) <= 210
    prose = re.sub(r"```.*?```", "", text, flags=re.S)
    for paragraph in prose.split("\n\n"):
        if paragraph.lstrip().startswith(("|", "#")):
            continue
        assert len(paragraph.split()) <= 90, paragraph[:80]
