"""Dotted references as small value types: a graph node ``step.stage`` and a keypoint
``object.keypoint``.

The IR keys its graph and its keypoints by the dotted text (it is what the spec writes, what
the log records and what the golden files hold); code that needs a part of such a key parses
it here instead of splitting the text where it stands.
"""

from __future__ import annotations

from dataclasses import dataclass

SEPARATOR = "."


@dataclass(frozen=True, order=True)
class NodeRef:
    """A node of the graph: ``stage`` of plan step ``step`` (``stage`` empty for a step)."""

    step: str
    stage: str = ""

    @classmethod
    def parse(cls, text: str) -> NodeRef:
        """``"grasp_a.carry"`` -> ``NodeRef("grasp_a", "carry")``; ``"grasp_a"`` -> a step."""
        step, _, stage = text.partition(SEPARATOR)
        return cls(step, stage)

    def __str__(self) -> str:
        return f"{self.step}{SEPARATOR}{self.stage}" if self.stage else self.step


@dataclass(frozen=True, order=True)
class KeypointRef:
    """A keypoint ``keypoint`` of object ``object`` (``keypoint`` empty for the whole object)."""

    object: str
    keypoint: str = ""

    @classmethod
    def parse(cls, text: str) -> KeypointRef:
        """``"cup.rim"`` -> ``KeypointRef("cup", "rim")``; ``"cup"`` -> the whole object."""
        obj, _, keypoint = text.partition(SEPARATOR)
        return cls(obj, keypoint)

    def __str__(self) -> str:
        return f"{self.object}{SEPARATOR}{self.keypoint}" if self.keypoint else self.object


def step_of(node: str) -> str:
    """The plan step of a node id ``step.stage`` (the id itself for a step)."""
    return NodeRef.parse(node).step


def object_of(key: str) -> str:
    """The object of a keypoint key ``object.keypoint`` (the key itself for an object)."""
    return KeypointRef.parse(key).object
