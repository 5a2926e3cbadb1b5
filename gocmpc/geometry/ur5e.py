"""UR5e kinematics and tool-orientation conventions, shared by every backend and the body model.

Forward and inverse kinematics are UR's closed form (the ``ur_analytic_ik`` package, standard
DH frames). The shipped URDF (``gocmpc/data/ur5e/ur5e.urdf``) uses the same DH frames, so the
URDF's ``flange`` link equals :func:`ur_analytic_ik.ur5e.forward_kinematics`.
:func:`joint_frames` and :func:`tcp_jacobian` are the same chain in NumPy, vectorised over many
configurations (``ur_analytic_ik`` takes one configuration per call).

DH convention (UR's): ``T_i = Rz(q_i) Tz(d_i) Tx(a_i) Rx(alpha_i)``, frame 0 the base, frame 6
the flange. The URDF link ``i`` (shoulder = 1 ... wrist_3 = 6) is ``F_{i-1} Rz(q_i)``: its
origin is DH frame ``i-1``'s origin.

Tool orientation convention (every agent kind): the *neutral* tool frame points the tool z
axis straight down with the tool x axis along world x, ``NEUTRAL = diag(1, -1, -1)``. A
commanded or measured ``angles`` triple (roll, pitch, yaw) is a rotation *in the world frame*
applied to the neutral frame: ``R_tool = rotation_matrix(angles) @ NEUTRAL``. So yaw turns the
gripper about the vertical, roll tilts it about world x (pouring), whatever the arm's base yaw.
The gripper's fingers close along the tool y axis (world -y at neutral).
"""

from __future__ import annotations

import math

import numpy as np
import ur_analytic_ik

from gocmpc.rotation import matrix_to_rpy, rotation_matrices, rotation_matrix

#: neutral tool rotation in the world: tool z down, tool x along world x
NEUTRAL = np.diag([1.0, -1.0, -1.0])
#: flange -> tool centre point (between the finger tips), m along the flange z axis
TCP_OFFSET = 0.09
#: joint position limits, rad (the elbow is kept within +-pi, as in UR's own descriptions)
JOINT_LOWER = np.array([-2 * math.pi, -2 * math.pi, -math.pi, -2 * math.pi, -2 * math.pi,
                        -2 * math.pi])
JOINT_UPPER = -JOINT_LOWER
#: joint speed limit, rad/s (UR5e: 180 deg/s on every joint)
JOINT_SPEED = math.pi
#: a home posture: elbow up, wrist down, used to seed the first IK solution
HOME = np.array([0.0, -math.pi / 2, math.pi / 2, -math.pi / 2, -math.pi / 2, 0.0])
#: UR5e DH parameters (m, rad), UR's published values; ur_analytic_ik uses the same
DH_D = np.array([0.1625, 0.0, 0.0, 0.1333, 0.0997, 0.0996])
DH_A = np.array([0.0, -0.425, -0.3922, 0.0, 0.0, 0.0])
DH_ALPHA = np.array([math.pi / 2, 0.0, 0.0, math.pi / 2, -math.pi / 2, 0.0])


def tool_rotation(angles: np.ndarray) -> np.ndarray:
    """World rotation (3, 3) of the tool for ``angles`` rpy (3,) relative to neutral."""
    return rotation_matrix(np.asarray(angles, dtype=float)) @ NEUTRAL


def relative_angles(r_tool: np.ndarray) -> np.ndarray:
    """The ``angles`` rpy (3,) of a world tool rotation (3, 3), relative to neutral."""
    return matrix_to_rpy(r_tool @ NEUTRAL.T)


def tool_rotations(angles: np.ndarray) -> np.ndarray:
    """Vectorised :func:`tool_rotation`: angles rpy (..., 3) -> world tool rotations (..., 3, 3)."""
    return rotation_matrices(angles) @ NEUTRAL


def pose_matrices(positions: np.ndarray, rotations: np.ndarray) -> np.ndarray:
    """Vectorised :func:`pose_matrix`: positions (..., 3), rotations (..., 3, 3) -> (..., 4, 4)."""
    positions = np.asarray(positions, dtype=float)
    rotations = np.asarray(rotations, dtype=float)
    shape = np.broadcast_shapes(positions.shape[:-1], rotations.shape[:-2])
    t = np.zeros(shape + (4, 4))
    t[..., :3, :3] = rotations
    t[..., :3, 3] = positions
    t[..., 3, 3] = 1.0
    return t


def joint_frames(q: np.ndarray, base: np.ndarray | None = None) -> np.ndarray:
    """World transforms of DH frames 0..6 for joints q (N, 6): returns (N, 7, 4, 4).

    Frame 0 is ``base`` (4, 4) (identity if None), frame k the frame after joint k, frame 6 the
    flange. The loop runs over the 6 joints, each step vectorised over the N configurations.
    """
    q = np.asarray(q, dtype=float)
    n = q.shape[0]
    out = np.empty((n, 7, 4, 4))
    out[:, 0] = np.eye(4) if base is None else np.asarray(base, dtype=float)
    ct, st = np.cos(q), np.sin(q)
    ca, sa = np.cos(DH_ALPHA), np.sin(DH_ALPHA)
    local = np.zeros((n, 6, 4, 4))
    local[..., 0, 0] = ct
    local[..., 0, 1] = -st * ca
    local[..., 0, 2] = st * sa
    local[..., 0, 3] = DH_A * ct
    local[..., 1, 0] = st
    local[..., 1, 1] = ct * ca
    local[..., 1, 2] = -ct * sa
    local[..., 1, 3] = DH_A * st
    local[..., 2, 1] = sa
    local[..., 2, 2] = ca
    local[..., 2, 3] = DH_D
    local[..., 3, 3] = 1.0
    for k in range(6):
        out[:, k + 1] = out[:, k] @ local[:, k]
    return out


def frames_jacobian(frames: np.ndarray, points: np.ndarray, links: np.ndarray) -> np.ndarray:
    """Linear Jacobians (N, K, 3, 6) of world points (N, K, 3) wrt the joints.

    ``frames`` (N, 7, 4, 4) from :func:`joint_frames`; point k is rigidly attached to DH frame
    ``links[k]`` (K,) (0 = base ... 6 = flange), so joint i (1-based) moves it iff
    ``i <= links[k]``, with column ``z_{i-1} x (p - o_{i-1})``.
    """
    z = frames[:, None, :6, :3, 2]  # (N, 1, 6, 3): joint i turns about z of frame i-1
    lever = points[:, :, None, :] - frames[:, None, :6, :3, 3]  # (N, K, 6, 3)
    # the cross product written out: np.cross costs several times more on small arrays
    z0, z1, z2 = z[..., 0], z[..., 1], z[..., 2]
    l0, l1, l2 = lever[..., 0], lever[..., 1], lever[..., 2]
    moves = np.arange(1, 7)[None, :] <= np.asarray(links)[:, None]  # (K, 6)
    out = np.empty(lever.shape[:2] + (3, 6))
    out[:, :, 0] = (z1 * l2 - z2 * l1) * moves
    out[:, :, 1] = (z2 * l0 - z0 * l2) * moves
    out[:, :, 2] = (z0 * l1 - z1 * l0) * moves
    return out


def frames_tcp_jacobian(frames: np.ndarray, tcp_offset: float = TCP_OFFSET) -> np.ndarray:
    """:func:`tcp_jacobian` (N, 6, 6) from already computed frames (N, 7, 4, 4)."""
    flange = frames[:, 6]
    tcp = flange[:, :3, 3] + tcp_offset * flange[:, :3, 2]
    jac = np.empty((frames.shape[0], 6, 6))
    jac[:, :3] = frames_jacobian(frames, tcp[:, None, :], np.array([6]))[:, 0]
    jac[:, 3:] = np.swapaxes(frames[:, :6, :3, 2], -1, -2)
    return jac


def tcp_jacobian(q: np.ndarray, base: np.ndarray | None = None,
                 tcp_offset: float = TCP_OFFSET) -> np.ndarray:
    """Geometric Jacobian (N, 6, 6) of the TCP for joints q (N, 6).

    Rows: [linear velocity of the TCP; angular velocity], both in the world frame (the base's
    frame if ``base`` is None); columns: joint rates.
    """
    return frames_tcp_jacobian(joint_frames(q, base), tcp_offset)


_TWO_PI = 2 * math.pi


def nearest_solution(solutions: np.ndarray, near: np.ndarray) -> np.ndarray | None:
    """Of joint solutions (S, 6) for one pose, the one nearest ``near`` (6,), or None.

    Each joint is unwrapped by 2*pi towards ``near`` (the same pose is reached with any joint
    shifted by 2*pi), then folded back into the joint limits; solutions with a NaN or outside
    the limits are dropped; the cost is the largest single-joint change. (Written with few
    NumPy calls: the body model runs it for every horizon step of every arm, every cycle.)
    """
    s = np.asarray(solutions, dtype=float).reshape(-1, 6)
    s = s + _TWO_PI * np.round((near - s) / _TWO_PI)
    s = s + _TWO_PI * ((s < JOINT_LOWER).astype(float) - (s > JOINT_UPPER))
    # NaN compares False everywhere, so a NaN solution fails `inside` too
    inside = ((s >= JOINT_LOWER) & (s <= JOINT_UPPER)).all(axis=1)
    if not inside.any():
        return None
    cost = np.where(inside, np.abs(s - near).max(axis=1), np.inf)
    return s[int(cost.argmin())]


def nearest_chain(solutions: list, seed: np.ndarray) -> np.ndarray:
    """Joints (N, 6) along a path: of each pose's IK solutions (a list of N (S_i, 6) arrays,
    S_i = 0 where unreachable), the one :func:`nearest_solution` picks from the previous
    pose's choice, the first nearest ``seed`` (6,); NaN rows where there is none.

    The same result as calling :func:`nearest_solution` row after row, computed with a few
    array operations: the cost of a candidate relative to the previous choice depends only on
    the two raw solutions (the 2*pi unwrapping cancels), so every transition cost is computed
    at once (the seed as a row of its own), the chain is followed through an index table, and
    the 2*pi turns are summed. If a chosen joint would leave its limits (the row-by-row rule
    then folds it back, or drops the candidate), the rows are done one by one instead.
    """
    n = len(solutions)
    out = np.full((n, 6), np.nan)
    seed = np.asarray(seed, dtype=float).reshape(6)
    rows = [i for i, sol in enumerate(solutions) if len(sol)]
    if not rows:
        return out
    counts = {len(solutions[i]) for i in rows}
    width = max(counts)
    raw = np.full((len(rows) + 1, width, 6), np.nan)  # row 0: the seed
    raw[0, 0] = seed
    if len(counts) == 1:
        raw[1:] = np.array([solutions[i] for i in rows], dtype=float)
    else:
        for r, i in enumerate(rows):
            raw[r + 1, :len(solutions[i])] = solutions[i]
    diff = raw[1:, None, :, :] - raw[:-1, :, None, :]  # (R, prev S, next S, 6)
    cost = np.abs(diff - _TWO_PI * np.round(diff / _TWO_PI)).max(axis=-1)
    cost[np.isnan(cost)] = np.inf
    table = cost.argmin(axis=-1).tolist()  # (R, S): best next candidate after each previous
    pick = [0]
    for step in table:
        pick.append(step[pick[-1]])
    chosen = raw[np.arange(len(rows) + 1), pick]  # (R + 1, 6), chosen[0] = seed
    turns = np.zeros((len(rows) + 1, 6))
    turns[1:] = np.round((chosen[:-1] - chosen[1:]) / _TWO_PI)
    values = (chosen + _TWO_PI * np.cumsum(turns, axis=0))[1:]
    if not (np.isfinite(values).all() and (values >= JOINT_LOWER).all()
            and (values <= JOINT_UPPER).all()):
        return _chain_rows(solutions, seed)
    out[rows] = values
    return out


def _chain_rows(solutions: list, seed: np.ndarray) -> np.ndarray:
    """:func:`nearest_chain` row by row (the reference rule, and the fallback)."""
    out = np.full((len(solutions), 6), np.nan)
    near = np.asarray(seed, dtype=float).reshape(6)
    for i, sol in enumerate(solutions):
        if len(sol) == 0:
            continue
        best = nearest_solution(np.asarray(sol, dtype=float), near)
        if best is not None:
            out[i] = best
            near = best
    return out


def pose_matrix(position: np.ndarray, rotation: np.ndarray) -> np.ndarray:
    """Homogeneous (4, 4) transform from a position (3,) and a rotation (3, 3)."""
    t = np.eye(4)
    t[:3, :3] = rotation
    t[:3, 3] = position
    return t


class UR5eKinematics:
    """Closed-form FK/IK of one UR5e whose DH base frame sits at ``base`` [x,y,z,r,p,y] (6,)."""

    def __init__(self, base: tuple[float, ...] | np.ndarray, tcp_offset: float = TCP_OFFSET):
        b = np.zeros(6)
        b[: len(base)] = np.asarray(base, dtype=float)
        self.base = pose_matrix(b[:3], rotation_matrix(b[3:]))
        self.base_inv = np.linalg.inv(self.base)
        self.flange_to_tcp = np.eye(4)
        self.flange_to_tcp[2, 3] = tcp_offset
        self.tcp_to_flange = np.linalg.inv(self.flange_to_tcp)

    def flange(self, q: np.ndarray) -> np.ndarray:
        """World pose (4, 4) of the flange for joints ``q`` (6,)."""
        return self.base @ ur_analytic_ik.ur5e.forward_kinematics(*(float(v) for v in q))

    def tcp(self, q: np.ndarray) -> np.ndarray:
        """World pose (4, 4) of the tool centre point for joints ``q`` (6,)."""
        return self.flange(q) @ self.flange_to_tcp

    def solutions(self, position: np.ndarray, rotation: np.ndarray) -> list[np.ndarray]:
        """Every closed-form joint solution (6,) placing the TCP at a world pose (<= 8)."""
        target = self.base_inv @ pose_matrix(position, rotation) @ self.tcp_to_flange
        return [np.asarray(s, dtype=float)
                for s in ur_analytic_ik.ur5e.inverse_kinematics(np.ascontiguousarray(target))]

    def inverse(self, position: np.ndarray, rotation: np.ndarray,
                near: np.ndarray) -> np.ndarray | None:
        """The solution closest to ``near`` (6,), each joint unwrapped by 2*pi towards it.

        Returns None if the pose is out of reach or no solution respects the joint limits.
        """
        return nearest_solution(np.array(self.solutions(position, rotation)).reshape(-1, 6),
                                np.asarray(near, dtype=float))

    def joint_frames(self, q: np.ndarray) -> np.ndarray:
        """World transforms (N, 7, 4, 4) of DH frames 0..6 for joints q (N, 6)."""
        return joint_frames(q, self.base)

    def tcp_jacobian(self, q: np.ndarray) -> np.ndarray:
        """World geometric Jacobian (N, 6, 6) of this arm's TCP, see :func:`tcp_jacobian`."""
        return tcp_jacobian(q, self.base, self.flange_to_tcp[2, 3])

    def frames_tcp_jacobian(self, frames: np.ndarray) -> np.ndarray:
        """:meth:`tcp_jacobian` (N, 6, 6) from this arm's frames (N, 7, 4, 4)."""
        return frames_tcp_jacobian(frames, self.flange_to_tcp[2, 3])

    def home_seed(self, position: np.ndarray) -> np.ndarray:
        """Joints (6,) to start from at a world ``position`` (3,): of the closed-form
        solutions with the tool pointing down, the one nearest the home posture (shoulder
        turned towards the position, elbow up, wrist down) in the first five joints; the
        posture itself where no solution exists.

        The last joint only turns the flange about the tool axis, which the tool orientation
        fixes anyway. Counted like the others, it chose an arm whose base is turned (the
        stacking family's) elbow down with its upper arm along the table: its wrist 3 was
        2.75 rad from home in the elbow-up solution too."""
        local = self.base_inv @ np.append(np.asarray(position, dtype=float), 1.0)
        seed = HOME.copy()
        # at q1 = 0 the DH arm stretches along the base's -x axis
        seed[0] = math.atan2(-local[1], -local[0])
        best, best_cost = seed, math.inf
        for s in self.solutions(np.asarray(position, dtype=float), NEUTRAL):
            if not np.all(np.isfinite(s)):
                continue
            s = s + 2 * math.pi * np.round((seed - s) / (2 * math.pi))
            if np.any(s < JOINT_LOWER) or np.any(s > JOINT_UPPER):
                continue
            cost = float(np.abs(s - seed)[:5].max())
            if cost < best_cost:
                best, best_cost = s, cost
        return best
