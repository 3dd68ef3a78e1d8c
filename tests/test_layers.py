"""The layers of busuq: the base layer and the three domain packages never import the
application modules (the CLI, the studies, design, controllers, evaluation, training).

Allowed imports of busuq modules, by package (DEVELOPERS.md's layout table):

- ``busuq.utils``: only itself;
- ``busuq.uq``: itself, ``busuq.utils``, ``busuq.assets`` (nothing bus-specific);
- ``busuq.estimation``: itself, ``busuq.utils``, ``busuq.assets``;
- ``busuq.envs``: itself, ``busuq.uq``, ``busuq.utils``, ``busuq.assets``.

Checked twice: statically on every import statement of every source file (function-level
imports included), and by importing the packages in a fresh interpreter.
"""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest

import busuq

ROOT = Path(busuq.__file__).resolve().parents[1]
#: installed package -> (folder in the checkout, the busuq packages it may import)
LAYERS: dict[str, tuple[str, tuple[str, ...]]] = {
    "busuq.utils": ("busuq/utils", ("busuq.utils",)),
    "busuq.uq": ("uq", ("busuq.uq", "busuq.utils", "busuq.assets")),
    "busuq.estimation": ("estimation", ("busuq.estimation", "busuq.utils", "busuq.assets")),
    "busuq.envs": ("envs", ("busuq.envs", "busuq.uq", "busuq.utils", "busuq.assets")),
}
APPLICATION = ("busuq.cli", "busuq.commands", "busuq.studies", "busuq.design",
               "busuq.controllers", "busuq.evaluation", "busuq.training", "busuq.intervals")


def _busuq_imports(path: Path) -> list[tuple[int, str]]:
    """``(line, module)`` of every import of a busuq module in a source file."""
    out = []
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            out += [(node.lineno, a.name) for a in node.names if a.name.startswith("busuq")]
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            if node.module == "busuq":  # ``from busuq import x``: the module busuq.x
                out += [(node.lineno, f"busuq.{a.name}") for a in node.names]
            elif node.module.startswith("busuq."):
                out.append((node.lineno, node.module))
    return out


def _allowed(module: str, allowed: tuple[str, ...]) -> bool:
    return module == "busuq" or any(module == a or module.startswith(a + ".") for a in allowed)


@pytest.mark.parametrize("package", list(LAYERS))
def test_a_layer_imports_only_the_layers_below_it(package: str) -> None:
    folder, allowed = LAYERS[package]
    sources = sorted((ROOT / folder).rglob("*.py"))
    assert sources, f"no sources under {folder}"
    bad = [f"{p.relative_to(ROOT)}:{line} imports {mod}" for p in sources
           for line, mod in _busuq_imports(p) if not _allowed(mod, allowed)]
    assert not bad, "\n".join(bad)


def test_the_static_check_sees_a_forbidden_import(tmp_path) -> None:
    src = tmp_path / "m.py"
    src.write_text("def f():\n    from busuq.design import evaluate\n    import busuq.cli\n"
                   "from busuq import studies\n", encoding="utf-8")
    found = [m for _, m in sorted(_busuq_imports(src))]
    assert found == ["busuq.design", "busuq.cli", "busuq.studies"]
    assert not any(_allowed(m, LAYERS["busuq.uq"][1]) for m in found)


def test_importing_the_domain_packages_loads_no_application_module() -> None:
    code = ("import sys, busuq.utils.validation, busuq.utils.textio, busuq.utils.atomic, "
            "busuq.uq, busuq.estimation, busuq.envs, busuq.envs.bus_env, "
            "busuq.envs.vector_env, busuq.envs.recording\n"
            f"print(sorted(m for m in sys.modules if m.startswith({APPLICATION!r})))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True).stdout.strip()
    assert out == "[]", out
