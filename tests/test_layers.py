"""The layers import in one direction only (docs/architecture.md): spec -> ir -> problem ->
solvers -> mpc -> backends, presentation and sweeps on top, base modules under everything,
and the library never imports the CLI. Imports inside functions count too."""

from __future__ import annotations

import ast
from pathlib import Path

import gocmpc

ROOT = Path(gocmpc.__file__).parent
BASE = {"errors", "source", "operators", "rotation", "exports", "io"}
# a package may import packages of lower rank only (and base modules, and itself)
RANK = {"spec": 1, "ir": 2, "importers": 3, "geometry": 3, "problem": 4, "solvers": 5,
        "mpc": 6, "backends": 7, "viz": 7, "sweep": 8}


def _imports(path: Path) -> list[tuple[int, str]]:
    out = []
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            out.append((node.lineno, node.module))
        elif isinstance(node, ast.Import):
            out.extend((node.lineno, a.name) for a in node.names)
    return out


def _layer(module: str) -> str | None:
    parts = module.split(".")
    return parts[1] if parts[0] == "gocmpc" and len(parts) > 1 else None


def test_every_package_is_placed_in_a_layer():
    found = {p.name for p in ROOT.iterdir() if (p / "__init__.py").exists()}
    found |= {p.stem for p in ROOT.glob("*.py") if p.stem != "__init__"}
    assert found <= set(RANK) | BASE, sorted(found - set(RANK) - BASE)


def test_no_module_imports_a_later_layer_or_the_cli():
    wrong = []
    for path in sorted(ROOT.rglob("*.py")):
        rel = path.relative_to(ROOT)
        here = rel.parts[0] if len(rel.parts) > 1 else rel.stem
        for line, module in _imports(path):
            where = f"gocmpc/{rel}:{line} imports {module}"
            if module.split(".")[0] in {"gocmpc_cli", "cli"}:
                wrong.append(where)
                continue
            there = _layer(module)
            if there is None or there == here or here == "__init__":
                continue
            if here in BASE:
                if there not in BASE:
                    wrong.append(where)
            elif there not in BASE and RANK[there] >= RANK[here]:
                wrong.append(where)
    assert not wrong, "\n".join(wrong)
