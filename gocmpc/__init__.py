"""gocmpc: Graph-of-Constraints MPC for reactive multi-agent task and motion planning.

The package is laid out as its pipeline; every layer imports only the layers above it in
this list, never below::

    spec      YAML / .goc text  ->  TaskSpec (pydantic AST with source spans)
    ir        TaskSpec          ->  Goc (networkx DAG of constraints, pure data)
    problem   Goc + assignment  ->  CasADi / QP problem structures, built once per structure
    solvers   problem + params  ->  results with a status enum (IPOPT, proxsuite)
    mpc       the control cycle: progression, backtracking, assignment search
    world     a simulator-free kinematic world for tests and benchmarks
    backends  PyBullet and UR5e (ur_rtde), each behind the Backend protocol

Units are SI everywhere: metres, seconds, radians.
"""

from gocmpc.errors import GocmpcError

__all__ = ["GocmpcError", "__version__"]
__version__ = "0.1.0"
