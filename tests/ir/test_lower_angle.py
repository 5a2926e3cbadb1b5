"""Angle bounds in cosines: ``arccos(u) <= theta`` (``angle()``, ReKep's
``np.arccos(np.clip(...))``) is lowered to ``(cos theta - u) / sin theta <= 0``, the same
set, radians to first order at its boundary, and smooth where the angle is zero (where
arccos's unbounded slope kept IPOPT at its iteration cap)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from gocmpc.ir.compile import compile_spec
from gocmpc.ir.expr import KeypointPos, Op, evaluate
from gocmpc.spec.loader import parse_spec_text

SPECS = Path(__file__).resolve().parents[2] / "specs"
AXIS = "cloth.c3 - cloth.c1"
RELATIONS = {  # relation text -> (angle of AXIS from +z that holds it with equality, side)
    f"angle({AXIS}, [0, 0, 1]) <= 0.3": (0.3, "below"),
    f"0.3 >= angle({AXIS}, [0, 0, 1])": (0.3, "below"),
    f"angle({AXIS}, [0, 0, 1]) >= 1.2": (1.2, "above"),
    f"arccos(clip(dot({AXIS}, [0, 0, 1]) / norm({AXIS}), -1, 1)) - 0.05 <= 0.01":
        (0.06, "below"),
    f"0.5 - angle({AXIS}, [0, 0, 1]) <= 0.1": (0.4, "above"),
}


def _success(relation: str):
    text = (SPECS / "cloth_folding.yaml").read_text()
    text = text.replace("- distance(cloth.c2, cloth.c3) <= 0.03", f"- {relation}")
    goc = compile_spec(parse_spec_text(text, "angle.yaml", "yaml"))
    return goc.success[-1]


def _residual(c, phi: float) -> float:
    c1 = np.array([0.4, 0.0, 0.1])
    pos = {"cloth.c1": c1, "cloth.c3": c1 + 0.2 * np.array([np.sin(phi), 0.0, np.cos(phi)])}

    def lookup(sym):
        assert isinstance(sym, KeypointPos)
        return pos[sym.key]

    return float(np.max(evaluate(c.residual, lookup)))


@pytest.mark.parametrize("relation", list(RELATIONS))
def test_an_angle_bound_is_lowered_in_cosines(relation: str) -> None:
    theta, side = RELATIONS[relation]
    c = _success(relation)
    assert not [e for e in c.residual.walk() if isinstance(e, Op) and e.name == "arccos"]
    for phi in np.linspace(0.0, np.pi, 181):
        r = _residual(c, phi)
        holds = phi <= theta if side == "below" else phi >= theta
        if abs(phi - theta) > 1e-9:
            assert (r <= 0.0) == holds, (phi, r)
        # radians to first order at the boundary
        if abs(phi - theta) < 0.02:
            expected = phi - theta if side == "below" else theta - phi
            assert r == pytest.approx(expected, abs=0.02 * abs(phi - theta) / np.sin(theta)
                                      + 1e-9)


def test_bounds_that_are_always_or_never_met_keep_their_arccos() -> None:
    # theta >= pi holds everywhere and theta <= 0 only at one angle: nothing to smooth
    for relation in (f"angle({AXIS}, [0, 0, 1]) <= 3.5", f"angle({AXIS}, [0, 0, 1]) <= 0"):
        c = _success(relation)
        assert [e for e in c.residual.walk() if isinstance(e, Op) and e.name == "arccos"]


def test_the_rekep_pen_program_standing_upright_has_no_arccos() -> None:
    from gocmpc.importers.rekep import import_rekep

    result = import_rekep(Path(__file__).resolve().parents[1] / "importers" / "programs"
                          / "pen_upright", robot="ur5e")
    goc = compile_spec(result.spec)
    residuals = [c.residual for n in goc.nodes for c in goc.node(n).waypoint
                 if c.residual is not None]
    assert residuals
    assert not [e for r in residuals for e in r.walk()
                if isinstance(e, Op) and e.name == "arccos"]


def test_the_pen_program_waypoint_solves_converge(monkeypatch) -> None:
    # With arccos kept, the first cold solves of this episode stopped at IPOPT's iteration
    # cap (reported solved-inaccurate), and in PyBullet with plans 1e-5 m apart every
    # second solve did, until the arm stalled at the holder.
    from gocmpc.backends.kinematic import KinematicWorld
    from gocmpc.importers.rekep import import_rekep
    from gocmpc.mpc.runner import run_episode
    from gocmpc.solvers import waypoints

    goc = compile_spec(import_rekep(Path(__file__).resolve().parents[1] / "importers"
                                    / "programs" / "pen_upright", robot="ur5e").spec)
    statuses = []
    solve = waypoints.WaypointSolver.solve

    def recorded(self, *args, **kwargs):
        result = solve(self, *args, **kwargs)
        statuses.append(result.status.name)
        return result

    monkeypatch.setattr(waypoints.WaypointSolver, "solve", recorded)
    episode = run_episode(goc, KinematicWorld(), seed=0, time_limit=12.0)
    assert episode.success, episode.reason
    # the cold solves at the start (where arccos stopped at the cap) all converge, and so
    # do nearly all later ones (arccos capped every second one in PyBullet); since grasps
    # are made at rest (the pen held 1.5 cm from where a grasp on the move held it), a few
    # warm solves of the put after the hover reach the cap (3 of 95 at ba3f4af + rest)
    assert len(statuses) > 5 and set(statuses[:5]) == {"SOLVED"}
    assert statuses.count("SOLVED") >= 0.95 * len(statuses), statuses


@pytest.mark.parametrize(("angle", "rows"), [(0.0, 1), (0.05, 1), (0.5, 2), (3.1, 1)])
def test_a_tilt_band_at_the_vertical_has_no_row_that_always_holds(angle: float, rows: int):
    # tilt(v, 0, tol): cos <= 1 always holds and is active with a zero gradient at the
    # vertical (the band's middle), where it kept IPOPT at its cap; it is left out
    c = _success(f"tilt({AXIS}, {angle}, 0.1)")
    assert c.residual.shape == (() if rows == 1 else (2,))
    for phi in np.linspace(0.0, np.pi, 91):
        assert (_residual(c, phi) <= 1e-12) == (abs(phi - angle) <= 0.1 + 1e-9), phi


def test_a_tilt_band_that_allows_every_direction_is_an_error() -> None:
    from gocmpc.errors import SpecError

    with pytest.raises(SpecError, match="allows every direction"):
        _success(f"tilt({AXIS}, 1.5, 2.0)")
