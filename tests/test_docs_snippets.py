"""The Python snippets the docs give users run as written."""

from __future__ import annotations

import contextlib
import io
import re
from pathlib import Path

DOCS = Path(__file__).parents[1] / "docs"


def _python_block(page: Path, heading: str) -> str:
    """The first ```python block after ``heading`` in ``page``."""
    text = page.read_text(encoding="utf-8")
    start = text.index(heading)
    match = re.search(r"```python\n(.*?)```", text[start:], flags=re.S)
    assert match, f"no python block after {heading!r}"
    return match.group(1)


def test_loading_and_running_a_learned_policy_snippet_runs():
    code = _python_block(DOCS / "env.md",
                         "### Loading a learned policy and running it (Python)")
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        exec(compile(code, "docs/env.md", "exec"), {})
    line = out.getvalue().strip()
    m = re.fullmatch(r"(\d+) kg, 200 steps: W_k RMS (\d\.\d{3}) m/s\^2", line)
    assert m, line
    assert 12_200 <= int(m.group(1)) <= 20_000 and 0.0 < float(m.group(2)) < 1.0
