"""The three solvers of a cycle: waypoints (IPOPT), spline timing and the short horizon
(proxsuite). Importing the package loads proxsuite's portable build first
(:mod:`gocmpc.solvers.portable`): same data, same bits, in every process."""

from gocmpc.solvers import portable as _portable

_portable.load()

from gocmpc.solvers.horizon import HorizonProblem, HorizonResult  # noqa: E402
from gocmpc.solvers.status import SolveStatus  # noqa: E402
from gocmpc.solvers.timing import TimingResult, TimingSettings, TimingSolver  # noqa: E402
from gocmpc.solvers.waypoints import WaypointResult, WaypointSolver  # noqa: E402

__all__ = ["HorizonProblem", "HorizonResult", "SolveStatus", "TimingResult", "TimingSettings",
           "TimingSolver", "WaypointResult", "WaypointSolver"]
