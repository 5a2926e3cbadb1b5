"""gocmpc: Graph-of-Constraints MPC for reactive multi-agent task and motion planning.

The package is laid out as its pipeline; every layer imports only the layers above it in
this list, never below::

    spec      YAML / .goc text  ->  TaskSpec (pydantic AST with source spans)
    ir        TaskSpec          ->  Goc (networkx DAG of constraints, pure data)
    problem   Goc + assignment  ->  CasADi / QP problem structures, built once per structure
    solvers   problem + params  ->  results with a status enum (IPOPT, proxsuite)
    mpc       the control cycle: progression, backtracking, assignment search
    backends  a registry of worlds behind the Backend protocol: kinematic, PyBullet, UR5e
    viz       presentation: graph drawings, run plots, rerun and MCAP exports

Base modules every layer may use: :mod:`gocmpc.errors` (one exception root),
:mod:`gocmpc.source` (spans and diagnostics), :mod:`gocmpc.operators` (the expression
operations), :mod:`gocmpc.rotation` (roll/pitch/yaw), :mod:`gocmpc.exports` (lazy public
names of each subpackage). docs/architecture.md says where each
kind of change goes. Units are SI everywhere: metres, seconds, radians.
"""

from gocmpc.errors import GocmpcError

__all__ = ["GocmpcError", "__version__"]
__version__ = "0.1.0"
