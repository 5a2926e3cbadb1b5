"""Problem construction: what a solver solves, built from a :class:`~gocmpc.ir.goc.Goc`
(CasADi for the waypoint NLP, whole-body collision rows, the feasibility check before a run).
"""

_EXPORTS = {
    "WaypointProblem": "waypoints",
    "build_waypoint_problem": "waypoints",
    "check_feasibility": "feasibility",
    "Finding": "feasibility",
}
__all__ = sorted(_EXPORTS)


def __getattr__(name: str):
    # lazy (PEP 562): importing the package loads no submodule, so no import cycle and no
    # heavy dependency comes with ``from gocmpc.problem import ...`` of one name
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module 'gocmpc.problem' has no attribute '{name}'")
    import importlib

    return getattr(importlib.import_module(f"gocmpc.problem.{module}"), name)
