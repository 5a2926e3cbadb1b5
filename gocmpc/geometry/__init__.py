"""Geometry of agents and scene: UR5e kinematics, capsule body models, signed distances.

Sits below the problem layer: NumPy and ``ur_analytic_ik`` only, vectorised over leading
dimensions. :mod:`.ur5e` holds the arm's kinematics (the one definition the backends re-export),
:mod:`.distance` the capsule/box/plane distances, :mod:`.bodies` the capsule model of each
agent and of what it holds, :mod:`.clearance` the scene-wide minima used by run reports and the
real robot's safety layer.
"""
