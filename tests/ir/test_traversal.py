"""Each agent's order of its remaining nodes (:func:`gocmpc.ir.traversal.agent_sequences`):
ties follow the plan, but the stage after a release (a retreat) comes first, so an arm
leaves what it let go of before it goes on to an earlier subtask of the plan."""

from __future__ import annotations

from pathlib import Path

from gocmpc.ir.compile import compile_spec
from gocmpc.ir.traversal import agent_sequences
from gocmpc.spec.loader import load_spec

SORT = Path(__file__).resolve().parents[2] / "specs" / "examples" / "sort4_bins.yaml"
#: the assignment of its runs: left puts both red blocks and blue1, right blue2
ASSIGNMENT = {"?r": "left", "?b1": "left", "?b2": "right"}


def _stages(step: str, *names: str) -> set[str]:
    return {f"{step}.{n}" for n in names}


def test_a_retreat_comes_right_after_its_release_even_before_earlier_subtasks():
    goc = compile_spec(load_spec(SORT))
    every = _stages("", "approach", "grasp", "carry", "put", "retreat")
    steps = ("red1_in", "red2_in", "blue1_in", "blue2_in")
    assert set(goc.nodes) == {s + n for s in steps for n in every}
    # left has approached red1 and red2, then taken blue1 and put it (the order of the
    # PyBullet runs): its retreat from blue1 is next, not red1's plan-earlier stages
    done = _stages("blue2_in", "approach", "grasp", "carry", "put", "retreat") | \
        _stages("blue1_in", "approach", "grasp", "carry", "put") | {"red2_in.approach"}
    left = agent_sequences(goc, set(goc.nodes) - done, ASSIGNMENT)["left"]
    assert left[0] == "blue1_in.retreat"
    assert left[1:] == ["red1_in.approach", "red1_in.grasp", "red1_in.carry", "red1_in.put",
                        "red1_in.retreat", "red2_in.grasp", "red2_in.carry", "red2_in.put",
                        "red2_in.retreat"]
    # with the put still to do, the retreat follows it directly
    done -= {"blue1_in.put"}
    left = agent_sequences(goc, set(goc.nodes) - done, ASSIGNMENT)["left"]
    assert left[left.index("blue1_in.put") + 1] == "blue1_in.retreat"


def test_an_arm_holding_an_object_puts_it_before_an_earlier_subtask_of_the_plan():
    goc = compile_spec(load_spec(SORT))
    # left holds blue1 (grasped) and is also to do red1, which the plan lists first: red1's
    # approach must wait until blue1 is put and left has backed off (it once went to a newly
    # given subtask's approach with the object still in its hand)
    done = _stages("blue2_in", "approach", "grasp", "carry", "put", "retreat") | \
        _stages("blue1_in", "approach", "grasp") | _stages("red2_in", "approach", "grasp",
                                                            "carry", "put", "retreat")
    left = agent_sequences(goc, set(goc.nodes) - done, ASSIGNMENT)["left"]
    assert left == ["blue1_in.carry", "blue1_in.put", "blue1_in.retreat", "red1_in.approach",
                    "red1_in.grasp", "red1_in.carry", "red1_in.put", "red1_in.retreat"]
