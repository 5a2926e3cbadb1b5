"""Differential test of the ReKep translation: for every constraint function of the test
programs, the original Python (run with NumPy, on our own files only) and the compiled IR
constraint (evaluated with gocmpc.ir.expr.evaluate) give the same number on random
keypoints and end-effectors, within 1e-9: imported literally (``squared_norms=False``),
the translated cost is the Python's number and the compiled relation holds exactly when
cost <= tolerance (the compiler may hold it in smooth rows: ``gocmpc.ir.lower._rows``); in the default squared form of a ball cost ``c = r + k``,
max(residual) == (c - k)^2 / 2R - R/2 with R = tolerance - k (and the same sign as
c - tolerance, i.e. the same feasible set).

Also checks that the programs together use every construct the translator supports."""

from __future__ import annotations

import ast
from pathlib import Path

import numpy as np
import pytest

from gocmpc.importers import rekep_python
from gocmpc.importers.rekep import import_rekep
from gocmpc.ir.compile import compile_spec
from gocmpc.ir.expr import AgentPos, AgentRef, KeypointPos, evaluate
from gocmpc.ir.lower import Binding, Scope, lower_value
from gocmpc.source import Span
from gocmpc.spec.expr import parse_expression

PROGRAMS = Path(__file__).resolve().parent / "programs"
SCENES = {"stacking": None, "sorting": None, "wiping": None,
          "pen_in_holder": "scene.yaml", "pouring": "scene.yaml", "pen_upright": None,
          "screwdriver_in_box": None, "two_on_one": None, "bin_small_arm": None}
TOLERANCE = 0.0125
DRAWS = 25


def _python_functions(directory: Path) -> dict[str, object]:
    """The test program's own functions, executed with NumPy (never done by the importer)."""
    namespace: dict[str, object] = {"np": np,
                                    "get_grasping_cost_by_keypoint_idx": lambda i: 0.0}
    for path in sorted(directory.glob("stage*_constraints.txt")):
        exec(compile(path.read_text(), str(path), "exec"), namespace)  # noqa: S102 - own file
    return namespace


def _lowered(text: str, scope: Scope):
    return lower_value(parse_expression(text, Span("<cost>", 1, 1, 1, 1)), scope)


def _constraint(goc, result, f):
    """The compiled constraint of translated function ``f``."""
    node = f"{result.step_of_stage(f.stage)}.stage{f.stage}"
    if f.kind == "subgoal":
        pool = goc.node(node).waypoint
    else:
        pool = [c for u in goc.graph.predecessors(node) for c in goc.edge(u, node).path]
    found = [c for c in pool if c.label == f.relation]
    assert found, f"{f.name}: no constraint labelled {f.relation!r} at {node}"
    return found[0]


@pytest.mark.parametrize("squared", [False, True], ids=["literal", "squared"])
@pytest.mark.parametrize("name", sorted(SCENES))
def test_translated_constraints_compute_the_python_cost(name, squared):
    directory = PROGRAMS / name
    scene = directory / SCENES[name] if SCENES[name] else None
    result = import_rekep(directory, scene=scene, tolerance=TOLERANCE, squared_norms=squared)
    goc = compile_spec(result.spec)
    python = _python_functions(directory)
    key_of = {i: f"{o.name}.{kp}" for o in result.objects for i, kp in o.keypoints.items()}
    rng = np.random.default_rng(abs(hash(name)) % 2**32)
    scope = Scope({"?a": Binding("agent", agent=AgentRef("?a", slot=True))},
                  {a.name: a for a in goc.agents},
                  {o.name: tuple(o.keypoints.values()) for o in result.objects})
    checked = balls = 0
    for f in result.functions:
        c = _constraint(goc, result, f)
        if f.holding is not None:
            assert c.kind == "holding"
            assert set(c.keypoints) >= {key_of[f.holding]}
            continue
        assert c.kind == "le"
        fn = python[f.name]
        for _ in range(DRAWS):
            keypoints = rng.uniform(-0.5, 0.5, (result.metadata.num_keypoints, 3))
            ee = rng.uniform(-0.5, 0.5, 3)
            cost = float(fn(ee.copy(), keypoints.copy()))
            index = {key: i for i, key in key_of.items()}

            def lookup(sym, keypoints=keypoints, ee=ee, index=index):
                if isinstance(sym, KeypointPos):
                    return keypoints[index[sym.key]]
                assert isinstance(sym, AgentPos)
                return ee

            residual = np.atleast_1d(np.asarray(evaluate(c.residual, lookup), float))
            # the translated cost itself computes the Python's number; the compiled
            # relation may hold it in smooth rows (gocmpc.ir.lower._rows: max split, abs
            # split, norms squared, angles in cosines) that hold exactly when it does
            translated = float(evaluate(_lowered(f.cost, scope), lookup))
            assert translated == pytest.approx(cost, abs=1e-9), f.name
            if f.ball is None:
                if abs(cost - TOLERANCE) > 1e-9:
                    assert (residual.max() <= 0) == (cost <= TOLERANCE), f.name
            else:
                k, two_r, half_r = f.ball
                assert two_r == pytest.approx(2 * (TOLERANCE - k), abs=1e-12)
                expected = (cost - k) ** 2 / two_r - half_r
                assert residual.max() == pytest.approx(expected, abs=1e-9), f.name
                if abs(cost - TOLERANCE) > 1e-9:
                    assert (residual.max() <= 0) == (cost <= TOLERANCE), f.name
        checked += 1
        balls += f.ball is not None
    assert checked >= 3
    # the literal import has no squared forms; every program has some
    assert (balls > 0) == squared


def _constructs(directory: Path) -> tuple[set[str], set[str]]:
    calls, ops = set(), set()
    for path in directory.glob("*/stage*_constraints.txt"):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Call):
                calls.add(ast.unparse(node.func))
            if isinstance(node, (ast.BinOp, ast.UnaryOp, ast.AugAssign)):
                ops.add(type(node.op).__name__)
            if isinstance(node, ast.Subscript):
                s = node.slice
                if isinstance(s, ast.Slice):
                    ops.add("slice" + ("+step" if s.step else ""))
                elif isinstance(s, ast.Tuple):
                    ops.add("tuple index")
                elif isinstance(s, ast.List):
                    ops.add("list index")
                elif isinstance(s, ast.UnaryOp):
                    ops.add("negative index")
            if isinstance(node, ast.AugAssign):
                ops.add("augmented assignment")
            if isinstance(node, ast.Attribute) and node.attr == "pi":
                ops.add("np.pi")
            if isinstance(node, ast.Tuple) and not isinstance(getattr(node, "ctx", None),
                                                              ast.Store):
                ops.add("tuple literal")
    return calls, ops


def test_the_programs_cover_every_supported_construct():
    calls, ops = _constructs(PROGRAMS)
    assert set(rekep_python._CALLS) <= calls, set(rekep_python._CALLS) - calls
    assert {"Add", "Sub", "Mult", "Div", "Pow", "MatMult", "USub", "UAdd", "slice",
            "slice+step", "tuple index", "list index", "negative index",
            "augmented assignment", "np.pi", "tuple literal"} <= ops
