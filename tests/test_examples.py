"""Every spec shipped under specs/ (the paper's tasks, std's, the tutorial's and the
examples written from the docs alone) compiles, in both syntaxes' readers, with no error."""

from __future__ import annotations

from pathlib import Path

import pytest

from gocmpc.ir.compile import compile_spec
from gocmpc.spec.loader import load_spec

SPECS = Path(__file__).resolve().parents[1] / "specs"
ALL = sorted(p for p in SPECS.rglob("*") if p.suffix in {".yaml", ".goc"})


def test_the_tree_ships_specs_of_every_kind():
    folders = {p.parent.name for p in ALL}
    assert {"specs", "std", "tutorial", "examples"} <= folders
    assert len([p for p in ALL if p.parent.name == "examples"]) >= 5


@pytest.mark.parametrize("path", ALL, ids=lambda p: str(p.relative_to(SPECS)))
def test_every_shipped_spec_compiles(path: Path):
    goc = compile_spec(load_spec(path))
    assert goc.graph.number_of_nodes() > 0
