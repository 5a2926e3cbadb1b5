"""The three solvers of a cycle: waypoints (IPOPT), spline timing and the short horizon
(proxsuite). Importing the package loads proxsuite's portable build first
(:mod:`gocmpc.solvers.portable`): same data, same bits, in every process."""

from gocmpc.solvers import portable as _portable

_portable.load()
