"""The kinematic world: point end-effectors and rigid keypoint groups, no physics.

:class:`KinematicWorld` (:mod:`.world`) is the backend; :mod:`.contacts` measures what its
bodies would have touched, on the capsule body model.
"""

from gocmpc.backends.kinematic.world import KinematicWorld

__all__ = ["KinematicWorld"]
