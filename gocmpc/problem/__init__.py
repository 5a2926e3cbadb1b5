"""Problem construction: what a solver solves, built from a :class:`~gocmpc.ir.goc.Goc`
(CasADi for the waypoint NLP, whole-body collision rows, the feasibility check before a run).
"""

from gocmpc.exports import lazy_exports

_EXPORTS = {
    "WaypointProblem": "waypoints",
    "build_waypoint_problem": "waypoints",
    "check_feasibility": "feasibility",
    "Finding": "feasibility",
}
__all__, __getattr__ = lazy_exports(__name__, _EXPORTS)
