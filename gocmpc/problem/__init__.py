"""Problem construction: what a solver solves, built from a :class:`~gocmpc.ir.goc.Goc`
(CasADi for the waypoint NLP, the timing problem's rows and reduced cost, the horizon QP's data
and block matrices, whole-body collision rows, the feasibility check before a run).
"""

from gocmpc.exports import lazy_exports

_EXPORTS = {
    "WaypointProblem": "waypoints",
    "build_waypoint_problem": "waypoints",
    "check_feasibility": "feasibility",
    "Finding": "feasibility",
    "HorizonQp": "horizon",
    "HorizonLimits": "horizon",
    "HorizonWeights": "horizon",
    "SeparationRows": "horizon",
    "AgentPath": "timing",
    "TimingConstraint": "timing",
    "arrival_constraints": "timing",
}
__all__, __getattr__ = lazy_exports(__name__, _EXPORTS)
