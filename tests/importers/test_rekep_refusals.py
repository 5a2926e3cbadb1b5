"""Constructs outside the supported subset are refused with a SpecError naming the file,
line and column of the construct; nothing is ever executed."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from gocmpc.errors import SpecError
from gocmpc.importers.rekep import import_rekep

HEAD = "def stage1_subgoal_constraint1(end_effector, keypoints):\n"

# (body or whole file, expected message fragment, line, column): the body lines are
# indented by four spaces and start on line 2 of the file
CASES = [
    ("import os\n" + HEAD + "    return 0.0\n", "an import at the top level", 1, 1),
    (HEAD + "    import os\n    return 0.0\n", "an import is not supported", 2, 5),
    (HEAD + "    return keypoints.shape[0]\n", "attribute access 'keypoints.shape'", 2, 12),
    (HEAD + "    return os.system('x')\n", "call to unknown function 'os.system'", 2, 12),
    (HEAD + "    c = 0.0\n    for i in range(3):\n        c = c + 1\n    return c\n",
     "a `for` loop", 3, 5),
    (HEAD + "    c = 0.0\n    while c < 1:\n        c = c + 1\n    return c\n",
     "a `while` loop", 3, 5),
    (HEAD + "    if keypoints[0][2] > 0:\n        return 1.0\n    return 0.0\n",
     "an `if` statement", 2, 5),
    (HEAD + "    return 1.0 if end_effector[2] > 0 else 0.0\n",
     "a conditional expression", 2, 12),
    (HEAD + "    f = lambda x: x\n    return 0.0\n", "a lambda", 2, 9),
    (HEAD + "    return np.mean([keypoints[i] for i in range(2)], axis=0)[2]\n",
     "a list comprehension", 2, 20),
    (HEAD + "    return sum(k[2] for k in keypoints)\n", "call to unknown function 'sum'", 2, 12),
    (HEAD + "    return eval('1')\n", "call to unknown function 'eval'", 2, 12),
    (HEAD + "    return np.linalg.svd(keypoints)[0]\n",
     "call to unknown function 'np.linalg.svd'", 2, 12),
    (HEAD + "    return undefined_name\n", "unknown name 'undefined_name'", 2, 12),
    (HEAD + "    return keypoints[9][0]\n", "keypoint index 9 is out of range", 2, 22),
    (HEAD + "    i = 1\n    return keypoints[i][0]\n", "a keypoint index must be a whole-number",
     3, 22),
    (HEAD + "    return end_effector\n", "a cost must be a number; this returns a 3-vector",
     2, 12),
    (HEAD + "    return np.mean(keypoints[0:2])\n", "np.mean over keypoints needs axis=0",
     2, 12),
    (HEAD + "    return get_grasping_cost_by_keypoint_idx(0)\n",
     "supported only as a whole path constraint", 2, 5),
    (HEAD + "    return end_effector[2] % 2\n", "operator '%' is not supported", 2, 12),
    (HEAD + "    return end_effector[2] ** 3\n", "exponent 3 is not supported", 2, 12),
    (HEAD + "    return end_effector[0] < 1\n", "a comparison", 2, 12),
    (HEAD + "    return np.linalg.norm(keypoints[0], axis=0)\n", "keyword 'axis'", 2, 41),
    (HEAD + "    p = keypoints[0]\n    p += 1.0\n    return p[2]\n",
     "would change the keypoints (or end_effector) array in place", 3, 5),
    (HEAD + "    a, b = 1.0, 2.0\n    return a\n", "only `name = expression`", 2, 5),
    (HEAD + "    return keypoints[0] - keypoints[[1, 2]]\n", "set of 2 points cannot be used",
     2, 27),
    (HEAD + "    return np.dot(keypoints[0], [1.0, 2.0])\n", "dot of a 3-vector and a 2-vector",
     2, 12),
    (HEAD + "    return 'cost'\n", "constant 'cost' is not supported", 2, 12),
    (HEAD + "    x = 1.0\n", "has no `return`", 1, 1),
    (HEAD + "    return 1.0\n    x = 2.0\n", "statements after `return`", 3, 5),
    ("def stage2_subgoal_constraint1(end_effector, keypoints):\n    return 0.0\n",
     "in a stage 1 subgoal file", 1, 1),
    ("def stage1_subgoal_constraint1(keypoints):\n    return 0.0\n",
     "must take exactly (end_effector, keypoints)", 1, 1),
    (HEAD + "    return (\n", "Python syntax error", 2, 12),
    # 200 unclosed brackets before an assignment: CPython's parser raises MemoryError there,
    # not SyntaxError (found by benchmarks/fuzz.py)
    (HEAD + "    c = x" + "[" * 200 + "d = k[1]\n    return c\n", "nested too deeply", 2, 215),
    # a 5,000-digit stage number: int() of it raised ValueError (found by benchmarks/fuzz.py)
    ("def stage" + "1" * 5000 + "_subgoal_constraint1(end_effector, keypoints):\n"
     "    return 0.0\n", "in a stage 1 subgoal file", 1, 1),
]


def _program(tmp_path: Path, text: str, kind: str = "subgoal") -> Path:
    d = tmp_path / "prog"
    d.mkdir()
    (d / "metadata.json").write_text(json.dumps({
        "init_keypoint_positions": [[0.4, 0.0, 0.02], [0.5, 0.1, 0.02], [0.5, -0.1, 0.02]],
        "num_keypoints": 3, "num_stages": 1, "grasp_keypoints": [-1],
        "release_keypoints": [-1]}))
    (d / f"stage1_{kind}_constraints.txt").write_text(text)
    return d


@pytest.mark.parametrize("text, message, line, column", CASES,
                         ids=[c[1][:40] for c in CASES])
def test_unsupported_construct_is_refused_at_its_location(tmp_path, text, message, line,
                                                          column):
    d = _program(tmp_path, text)
    with pytest.raises(SpecError) as e:
        import_rekep(d)
    diag = e.value.first
    assert message in diag.message
    assert diag.span.file == str(d / "stage1_subgoal_constraints.txt")
    assert (diag.span.line, diag.span.column) == (line, column), diag.render()
    rendered = e.value.render()
    assert f"stage1_subgoal_constraints.txt:{line}:{column}: error:" in rendered
    assert "^" in rendered  # the caret under the construct


def test_grasp_helper_inside_arithmetic_is_refused_in_a_path_constraint(tmp_path):
    text = ("def stage1_path_constraint1(end_effector, keypoints):\n"
            "    return 2 * get_grasping_cost_by_keypoint_idx(0)\n")
    with pytest.raises(SpecError) as e:
        import_rekep(_program(tmp_path, text, kind="path"))
    assert "supported only as a whole path constraint" in e.value.first.message
    assert (e.value.first.span.line, e.value.first.span.column) == (2, 16)


def test_nothing_in_a_refused_program_runs(tmp_path):
    marker = tmp_path / "ran"
    text = HEAD + f"    open({str(marker)!r}, 'w')\n    return 0.0\n"
    with pytest.raises(SpecError):
        import_rekep(_program(tmp_path, text))
    assert not marker.exists()


@pytest.mark.parametrize("body, message, line", [
    # 16 doublings of a local: 65,536 terms once substituted (16 s and 400 MB before)
    ("    x = end_effector[0]\n" + "    x = x + x\n" * 16 + "    return x\n",
     "expands to", 13),
    ("    x = end_effector[0]\n" + "    x = x * x\n" * 40 + "    return x\n", "expands to", 13),
    ("    x = end_effector[0]\n" + "    x = x + 1.0\n" * 150 + "    return x\n",
     "nested 101 levels deep", 101),
])
def test_substituted_locals_are_bounded(tmp_path, body, message, line):
    d = _program(tmp_path, HEAD + body)
    with pytest.raises(SpecError) as e:
        import_rekep(d)
    assert message in e.value.first.message
    assert e.value.first.span.line == line


def test_shared_locals_within_the_bound_still_import(tmp_path):
    body = "    x = end_effector[0]\n" + "    x = x + x\n" * 6 + "    return x - 1.0\n"
    import_rekep(_program(tmp_path, HEAD + body))  # 64 copies: a big but legal constraint
