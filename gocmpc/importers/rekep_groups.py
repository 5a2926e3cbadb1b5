"""Which ReKep keypoints are one rigid object, and which rotations the arm needs.

ReKep's metadata lists keypoint positions and which keypoint each stage grasps, not which
keypoints share an object; its programs constantly relate two keypoints of one object ("the
vector from keypoint 0 to keypoint 1, both on the pen, points up"). This module infers the
groups from the program (docs/rekep.md, "Rigid groups"):

* **release**: a stage releases keypoint j while the arm holds keypoint g: one object (ReKep
  may only release what it grasped);
* **direction**: while g's object is held, a constraint uses the vector between one of its
  keypoints and a keypoint r that no stage grasps as a *direction* (inside ``cross``,
  ``arccos``, or divided by its own norm), and r lies within ``NEAR`` of g at the start: r
  is on the held object (a target keypoint is related by an offset, not a direction);
* **must move**: while g's object is held, a constraint reads only keypoints nothing moves
  (never grasped, not on the held object, no end-effector) and is violated at the start
  scene: one of them must move, and the one nearest g within ``NEAR`` is on the held object
  (the screwdriver's tip above the box while its handle is grasped);
* **docstrings**: the program's docstrings and comments name keypoints ("the pen's tip
  (keypoint 0)"); a keypoint read while g's object is held, within ``NEAR``, that they name
  with g's object joins it, and among "must move" candidates one they name with g's object
  goes first, one they name as something else last (a part's name, "its tip", is not
  evidence against).

``--object name=i,j`` groups (:func:`parse_objects`) always win: their keypoints are exactly
that object and take part in no inference.
"""

from __future__ import annotations

import math
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np
from networkx.utils import UnionFind

from gocmpc.errors import UsageError
from gocmpc.importers.rekep_python import TranslatedFunction
from gocmpc.ir import expr as ir
from gocmpc.ir.expr import AgentRef, KeypointPos
from gocmpc.ir.lower import Binding, LoweringError, Scope, lower_value
from gocmpc.ir.refs import object_of
from gocmpc.source import Span
from gocmpc.spec import expr as sx

#: a keypoint this close (m) to the grasped keypoint at the start may be on the same object
NEAR = 0.3
#: a constraint whose residual at the start is above this is violated there
VIOLATED = 1e-6
_SPAN = Span("<rekep>", 1, 1)
_NAME = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*$")


@dataclass(frozen=True)
class Group:
    """Keypoint indices that move together; ``name`` from ``--object`` or the docstrings;
    ``reasons`` say why (printed by ``gocmpc import rekep``)."""

    keypoints: tuple[int, ...]
    name: str | None = None
    reasons: tuple[str, ...] = ()
    given: bool = False  # from --object


@dataclass(frozen=True)
class Rotation:
    """The rotational freedom an imported arm needs: ``dof`` and why (empty: none)."""

    dof: str
    reasons: tuple[str, ...] = field(default_factory=tuple)


def parse_objects(specs: Sequence[str], num_keypoints: int) -> dict[str, tuple[int, ...]]:
    """``--object name=i,j,...`` options as name -> keypoint indices; a malformed one, an
    unknown index or a keypoint in two objects is a :class:`UsageError` (one line)."""
    out: dict[str, tuple[int, ...]] = {}
    owner: dict[int, str] = {}
    for spec in specs:
        name, eq, rest = spec.partition("=")
        name = name.strip()
        if not eq or not _NAME.match(name):
            raise UsageError(f"--object '{spec}': expected NAME=I,J,... (e.g. pen=0,1,2)")
        if name in out:
            raise UsageError(f"--object '{name}' is given twice")
        indices = []
        for part in rest.split(","):
            part = part.strip()
            if not re.fullmatch(r"\d+", part):
                raise UsageError(f"--object '{spec}': '{part}' is not a keypoint index")
            i = int(part)
            if i >= num_keypoints:
                raise UsageError(f"--object '{spec}': keypoint {i} does not exist (the "
                                 f"program has {num_keypoints}: 0..{num_keypoints - 1})")
            if i in owner:
                raise UsageError(f"--object: keypoint {i} is in both '{owner[i]}' and "
                                 f"'{name}'")
            if i in indices:
                raise UsageError(f"--object '{spec}': keypoint {i} is listed twice")
            owner[i] = name
            indices.append(i)
        out[name] = tuple(indices)
    return out


# ----------------------------------------------------------------------------- evaluation

def _scope(num_keypoints: int) -> Scope:
    return Scope(params={"?a": Binding("agent", agent=AgentRef("?a"))}, agents={},
                 objects={f"kp{i}": {"center": None} for i in range(num_keypoints)})


def start_value(f: TranslatedFunction, positions: np.ndarray) -> float | None:
    """The cost of a provisionally translated function (keypoint i is ``kp<i>``) at the
    keypoints ``positions`` (K, 3); None if it reads the end-effector or does not lower."""
    if f.uses_end_effector or f.holding is not None or not f.cost:
        return None
    try:
        e = lower_value(sx.parse_expression(f.cost, _SPAN), _scope(len(positions)))
    except LoweringError:
        return None
    if not isinstance(e, ir.Expr):
        return None

    def lookup(sym):
        assert isinstance(sym, KeypointPos)
        return positions[int(object_of(sym.key)[2:])]

    with np.errstate(all="ignore"):
        v = np.asarray(ir.evaluate(e, lookup), float)
    return float(v) if v.shape == () and math.isfinite(float(v)) else None


def _violated(f: TranslatedFunction, positions: np.ndarray, tolerance: float) -> bool:
    v = start_value(f, positions)
    return v is not None and v - tolerance > VIOLATED


def _kp(node: sx.ExprNode) -> int | None:
    if isinstance(node, sx.Ref) and len(node.parts) == 1 and node.parts[0].startswith("kp"):
        return int(node.parts[0][2:])
    return None


def _difference(node: sx.ExprNode) -> tuple[int, int] | None:
    if isinstance(node, sx.BinOp) and node.op == "-":
        a, b = _kp(node.left), _kp(node.right)
        if a is not None and b is not None and a != b:
            return a, b
    return None


def directions(cost: str) -> list[tuple[tuple[int, int], tuple[float, float, float] | None]]:
    """Keypoint pairs (a, b) whose difference ``kp<a> - kp<b>`` a provisional cost uses as a
    direction (inside ``cross``/``arccos``, or divided by its own norm), each with the
    constant axis it is compared with (None: not a constant axis)."""
    if not cost:
        return []
    tree = sx.parse_expression(cost, _SPAN)
    found: dict[tuple[int, int], tuple[float, float, float] | None] = {}
    for node in sx.walk(tree):
        if isinstance(node, sx.Call) and node.name in ("cross", "dot", "arccos"):
            # the axis it is compared with: a constant 3-vector anywhere inside
            # (arccos(clip(dot(v, [0, 0, 1]) / norm(v), -1, 1)))
            axis = next((_const_vec(n) for n in sx.walk(node) if _const_vec(n) is not None),
                        None)
            for a in node.args:
                for sub in sx.walk(a):
                    pair = _difference(sub)
                    if pair is not None and (node.name != "dot" or _normalised(tree, pair)):
                        if found.get(pair) is None:
                            found[pair] = axis
        if isinstance(node, sx.BinOp) and node.op == "/":
            for sub in sx.walk(node.right):
                if isinstance(sub, sx.Call) and sub.name == "norm":
                    pair = _difference(sub.args[0])
                    if pair is not None:
                        found.setdefault(pair, None)
    return list(found.items())


def _normalised(tree: sx.ExprNode, pair: tuple[int, int]) -> bool:
    return any(isinstance(n, sx.BinOp) and n.op == "/" and any(
        isinstance(s, sx.Call) and s.name == "norm" and _difference(s.args[0]) == pair
        for s in sx.walk(n.right)) for n in sx.walk(tree))


def _const_vec(node: sx.ExprNode) -> tuple[float, float, float] | None:
    if isinstance(node, sx.Vec) and len(node.items) == 3 and all(
            isinstance(i, sx.Num) for i in node.items):
        return tuple(float(i.value) for i in node.items)
    return None


# ----------------------------------------------------------------------------- docstrings

_ARTICLES = {"the", "a", "an", "its", "their", "this", "that"}
# Lists of numbers: one digit run, then (separator or whitespace, digit run)*. Each run is
# whole (a separator or a space must come between two), so a failed match backtracks
# linearly; "(\d+\s*sep?\s*)+" could split a run of n digits 2^n ways (30 digits hung).
_LIST = r"\d+(?:(?:\s*(?:,|and|&|-|to)\s*|\s+)\d+)*"
_NAMED = re.compile(r"([A-Za-z][A-Za-z' -]*?)\s*\(\s*(?:the\s+)?(?:mean\s+of\s+)?keypoints?\s+"
                    r"(" + _LIST + r")\s*(?:,|and|&|-|to)?\s*\)", re.IGNORECASE)
_ON = re.compile(r"keypoints?\s+(" + _LIST + r")\s*(?:\(|:|,|is|are)?\s*"
                 r"(?:on|of)\s+(?:the\s+)?([A-Za-z][A-Za-z -]*)", re.IGNORECASE)


def _phrase(text: str) -> str | None:
    """The object a noun phrase names: ``the white pen's tip`` -> ``white pen``."""
    words = text.strip().lower().replace("'s ", "'s|").split("|")[0].replace("'s", "").split()
    words = [w for w in words[-4:] if w not in _ARTICLES and w.isalpha()]
    # the words after a verb or preposition are the phrase: "align the end-effector with
    # the pen" -> "pen"
    for stop in ("with", "of", "from", "to", "on", "above", "into", "in", "at", "by", "is",
                 "and", "over", "near", "under", "below", "toward", "towards"):
        if stop in words:
            words = words[len(words) - words[::-1].index(stop):]
    return " ".join(words) or None


#: digits a keypoint index a comment names may have (up to 9999): a longer number names no
#: keypoint, and is never given to int() (4,400 digits stop it; a range up to such a number
#: would fill memory)
MAX_NAMED_DIGITS = 4


def _numbers(text: str) -> list[int]:
    """The keypoint indices written in ``text`` (numbers of more than ``MAX_NAMED_DIGITS``
    digits, leading zeros aside, left out)."""
    digits = (n.lstrip("0") or "0" for n in re.findall(r"\d+", text))
    return [int(n) for n in digits if len(n) <= MAX_NAMED_DIGITS]


def _indices(text: str) -> list[int]:
    return _numbers(text) if "-" not in text else _ranges(text)


def _ranges(text: str) -> list[int]:
    out = []
    for part in re.split(r",|and|&", text):
        nums = _numbers(part)
        if "-" in part and len(nums) == 2 and nums[0] <= nums[1]:
            out.extend(range(nums[0], nums[1] + 1))
        else:
            out.extend(nums)
    return out


def named_keypoints(texts: Sequence[str]) -> dict[int, set[str]]:
    """Object phrases the docstrings/comments attach to keypoint indices."""
    out: dict[int, set[str]] = {}
    for text in texts:
        for m in _NAMED.finditer(text):
            name = _phrase(m.group(1))
            if name and name not in ("end-effector", "end effector", "effector"):
                for i in _indices(m.group(2)):
                    out.setdefault(i, set()).add(name)
        for m in _ON.finditer(text):
            name = _phrase(m.group(2))
            if name:
                for i in _indices(m.group(1)):
                    out.setdefault(i, set()).add(name)
    return out


def same_object(a: str, b: str) -> bool:
    """Two phrases name one object: the same head noun, one's words within the other's
    (``pen`` and ``white pen``; not ``pen`` and ``pen holder``, nor ``white pen`` and
    ``black pen``)."""
    wa, wb = a.split(), b.split()
    return wa[-1] == wb[-1] and (set(wa) <= set(wb) or set(wb) <= set(wa))


def _names_agree(names: Mapping[int, set[str]], a: int, b: int) -> bool | None:
    """True if the docstrings name a and b with one object, False if only differently,
    None if they do not name both."""
    if a not in names or b not in names:
        return None
    if any(same_object(x, y) for x in names[a] for y in names[b]):
        return True
    return False


# ----------------------------------------------------------------------------- inference

def infer_groups(positions: np.ndarray, grasp: Sequence[int], release: Sequence[int],
                 functions: Sequence[TranslatedFunction], texts: Mapping[str, str],
                 tolerance: float, placed: Mapping[int, str],
                 given: Mapping[str, Sequence[int]]) -> list[Group]:
    """Rigid groups of the keypoints that neither the scene file (``placed``) nor
    ``--object`` (``given``) assign (module docstring). ``functions`` are translated with
    keypoint i as ``kp<i>``; ``texts`` are the program's files (for comments)."""
    k = len(positions)
    sets = UnionFind(range(k))
    find = sets.__getitem__
    reasons: dict[int, list[str]] = {}  # by the root of a group: why its keypoints are one

    def join(r: int, g: int, why: str) -> None:
        a, b = find(r), find(g)
        if a != b:
            merged = reasons.pop(a, []) + reasons.pop(b, [])
            sets.union(a, b)
            reasons[find(a)] = merged + [why]

    fixed = set(placed) | {i for ids in given.values() for i in ids}
    grasped = {g for g in grasp if g != -1}
    # release of another keypoint than the one held
    held = -1
    intervals: list[tuple[int, list[int]]] = []  # (grasped keypoint, stages held), 1-based
    for s in range(len(grasp)):
        g, r = grasp[s], release[s]
        if g != -1:
            held = g
            intervals.append((g, []))
        elif held != -1:
            intervals[-1][1].append(s + 1)
        if r != -1 and held != -1:
            if r != held and r not in fixed and held not in fixed:
                join(r, held, f"stage {s + 1} releases keypoint {r} while holding {held}")
            held = -1
    names = named_keypoints(_comments(functions, texts))

    def near(r: int, g: int) -> float:
        return float(np.linalg.norm(positions[r] - positions[g]))

    def free(i: int) -> bool:
        # could be on the held object: nobody grasps it, nothing else decides it
        return i not in fixed and not any(find(i) == find(g) for g in grasped)

    changed = True
    while changed:
        changed = False
        for g, stages in intervals:
            if g in fixed:
                continue
            for f in functions:
                if f.stage not in stages or f.holding is not None:
                    continue
                members = {i for i in range(k) if find(i) == find(g)}
                cand = sorted(i for i in f.keypoints if free(i))
                if not cand:
                    continue
                joined = []
                pairs = directions(f.cost)
                for (a, b), _ in pairs:
                    for r, other in ((a, b), (b, a)):
                        if r in cand and (other in members or other in cand) \
                                and near(r, g) <= NEAR:
                            joined.append((r, f"{f.name} uses keypoint {other} -> {r} as a "
                                              f"direction while keypoint {g} is held"))
                moving = (f.keypoints & members) or f.uses_end_effector
                if not moving and _violated(f, positions, tolerance):
                    # nothing the program moves is in it, yet it does not hold at the start
                    # nearest first, but one the docstrings name with the held object before
                    # an unnamed one, and that before one they name as something else
                    rank = {True: 0, None: 1, False: 2}
                    close = sorted((rank[_names_agree(names, r, g)], near(r, g), r)
                                   for r in cand if near(r, g) <= NEAR)
                    if close:
                        r = close[0][2]
                        joined.append((r, f"{f.name} needs keypoint {r} moved while keypoint "
                                          f"{g} is held, and nothing else moves it"))
                for r in cand:
                    if _names_agree(names, r, g) and near(r, g) <= NEAR:
                        joined.append((r, f"the program names keypoints {r} and {g} as one "
                                          f"object ('{sorted(names[g])[0]}')"))
                for r, why in joined:
                    if find(r) != find(g):
                        join(r, g, why)
                        changed = True
    groups: dict[int, list[int]] = {}
    for i in range(k):
        if i not in fixed:
            groups.setdefault(find(i), []).append(i)
    out = []
    for root, ids in groups.items():
        out.append(Group(tuple(sorted(ids)), _group_name(names, ids) if len(ids) > 1 else None,
                         tuple(reasons.get(root, ()))))
    out.extend(Group(tuple(ids), name, ("--object",), True) for name, ids in given.items())
    return sorted(out, key=lambda grp: min(grp.keypoints))


def _comments(functions: Sequence[TranslatedFunction], texts: Mapping[str, str]) -> list[str]:
    out = [f.doc for f in functions if f.doc]
    for text in texts.values():
        out.extend(line.split("#", 1)[1] for line in text.splitlines() if "#" in line)
    return out


def _group_name(names: Mapping[int, set[str]], ids: Sequence[int]) -> str | None:
    """An identifier for a group the docstrings name consistently (``white_pen``)."""
    said = [n for i in ids for n in names.get(i, ())]
    if not said:
        return None
    best = max(set(said), key=lambda n: (said.count(n), -len(n)))
    if not all(same_object(best, n) for n in said):
        return None  # the docstrings call its keypoints different things
    ident = re.sub(r"[^a-z0-9]+", "_", best.lower()).strip("_")
    return ident if ident and _NAME.match(ident) else None


# ----------------------------------------------------------------------------- rotation

def needed_rotation(positions: np.ndarray, groups: Sequence[Group], grasp: Sequence[int],
                    release: Sequence[int], functions: Sequence[TranslatedFunction],
                    tolerance: float) -> Rotation:
    """The rotational freedom the held objects need: ``xyz`` when no constraint of a held
    stage relates two keypoints of the held object or they already hold at the start;
    ``xyz_tilt`` (roll) when each such constraint aligns a direction with a constant axis
    that a rotation about x reaches; else ``pose``."""
    of = {i: grp for grp in groups for i in grp.keypoints}
    held: dict[int, set[int]] = {}  # stage -> keypoints of the held object
    current: set[int] = set()
    for s in range(len(grasp)):
        if grasp[s] != -1:
            current = set(of[grasp[s]].keypoints) if grasp[s] in of else {grasp[s]}
        elif current:
            held[s + 1] = current
        if release[s] != -1:
            current = set()
    reasons, tilt_only = [], True
    for f in functions:
        members = held.get(f.stage, set())
        if f.holding is not None or len(f.keypoints & members) < 2:
            continue
        if not _violated(f, positions, tolerance) and not f.uses_end_effector:
            continue  # already true at the start: the held object keeps its orientation
        reasons.append(f"{f.name} relates keypoints {sorted(f.keypoints & members)} of the "
                       "held object")
        pairs = [(p, axis) for p, axis in directions(f.cost) if set(p) <= members]
        if not pairs or any(axis is None for _, axis in pairs):
            tilt_only = False
            continue
        for (a, b), axis in pairs:
            d = positions[a] - positions[b]
            turn = np.cross(d, np.asarray(axis))
            n = float(np.linalg.norm(turn))
            if n > 1e-9 and abs(turn[0]) / n < 0.99:
                tilt_only = False
    if not reasons:
        return Rotation("xyz")
    return Rotation("xyz_tilt" if tilt_only else "pose", tuple(reasons))
