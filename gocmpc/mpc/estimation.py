"""Keypoint estimation: what the controller believes instead of the last value it saw.

A tracker's keypoints are noisy, drop out, get occluded (a block in the gripper) and now and
then jump (a mis-detection). :class:`KeypointEstimator` keeps one estimate per keypoint:

* **held keypoints** (grasped by an agent) are predicted from the tool: the grasp-time offset
  in the tool frame moved with the agent's measured pose, plus the smoothed difference
  between what was seen and that prediction (gain ``held_gain``), so noise averages out
  (1 cm of noise is about 3 mm of estimate at gain 0.2) and noise alone does not look like
  the block slipping out of the hand (which re-opens the grasp), while a real slip shows in
  full within about ``1 / held_gain`` cycles; while occluded a held keypoint rides the tool;
* **free keypoints** (a block on the table) are averaged while they stay put: the n-th
  observation since the keypoint last moved gets weight ``max(1 / n, free_gain)``, so 10 mm
  of tracker noise shrinks to a few mm within a second, and the grasp is placed on the block,
  not on the noise. A keypoint that really moves (pushed, settling after a release, a cloth
  corner dragged along) shows as a smoothed innovation larger than the noise can explain
  (``move_sigmas`` times what the noise level, learnt from the same innovations, gives a
  smoothed innovation at rest, and never less than ``move_floor``): the averaging restarts
  from the latest observation. On clean input a keypoint at rest keeps its value exactly and
  a moving one restarts every cycle (taken as seen); ``free_gain`` 1 takes every observation
  as it is. Unobserved, a free keypoint keeps its estimate;
* **outliers**: an observation farther than ``gate`` from the prediction is ignored, unless
  ``confirm`` observations in a row agree with each other within ``gate``: then the keypoint
  really moved (knocked out of a hand, pushed) and the estimate jumps to it. A lone bad
  detection is never acted on, a real jump is followed ``confirm - 1`` cycles late.

Non-finite observations are ignored. Positions are world-frame (3,) arrays, m.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np

from gocmpc.ir.settings import EstimatorSettings


@dataclass
class _Track:
    estimate: np.ndarray  # (3,)
    offset: np.ndarray  # (3,) held: smoothed observation minus the tool's prediction
    candidate: np.ndarray | None = None  # (3,) mean of the outliers in a row
    count: int = 0  # outliers in a row that agree with ``candidate``
    n: int = 1  # free: observations averaged since the keypoint last moved
    drift: np.ndarray = field(default_factory=lambda: np.zeros(3))  # (3,) smoothed innovation
    noise: float = 0.0  # free: learnt variance of one observation per axis, m^2
    held: bool = False  # predicted from a tool last cycle
    last: np.ndarray | None = None  # (3,) free: the previous observation
    step: np.ndarray = field(default_factory=lambda: np.zeros(3))  # (3,) smoothed change


class KeypointEstimator:
    """One estimate per keypoint (module docstring). :attr:`rejected` counts the outliers
    ignored and :attr:`jumps` the jumps accepted, for logs and tests."""

    def __init__(self, settings: EstimatorSettings | None = None):
        self.settings = settings or EstimatorSettings()
        self._tracks: dict[str, _Track] = {}
        self.rejected = 0
        self.jumps = 0

    def update(self, observed: Mapping[str, np.ndarray],
               held: Mapping[str, np.ndarray] | None = None,
               bodies: Mapping[str, str] | None = None) -> dict[str, np.ndarray]:
        """Fold one cycle's observations in; ``held`` maps held keypoints to where the tool
        puts them (3,). ``bodies`` names, per held keypoint, the rigid body it moves with
        (held keypoints of one body share their offset; none given: each keypoint alone).
        Returns every estimate (keypoints seen at least once).

        A held keypoint's estimate is the tool's prediction plus a smoothed offset: noise
        averages out of the offset, a real slip inside the gate shows in full after about
        ``1 / held_gain`` cycles (so a slipping block still re-opens its grasp)."""
        s = self.settings
        held = held or {}
        for key in sorted(set(observed) | set(held)):  # sorted: no set order in the results
            z = observed.get(key)
            if z is not None:
                z = np.asarray(z, float)
                if z.shape != (3,) or not np.all(np.isfinite(z)):
                    z = None
            track = self._tracks.get(key)
            tool = held.get(key)
            if tool is not None:
                tool = np.asarray(tool, float)
                if not np.all(np.isfinite(tool)):
                    tool = None
            if track is None:
                first = z if z is not None else tool
                if first is not None:
                    self._tracks[key] = _Track(first.copy(), np.zeros(3))
                continue
            if tool is None:
                if track.held:  # just released: the tool's estimate counts as one sample
                    track.held, track.n, track.drift, track.last = False, 1, np.zeros(3), None
                track.offset = np.zeros(3)
                pred = track.estimate
            else:
                track.held = True
                pred = tool + track.offset
            if z is None:
                track.estimate = pred.copy()  # unobserved: a held keypoint rides the tool
                continue
            if np.linalg.norm(z - pred) <= s.gate:
                if tool is not None:
                    track.offset = track.offset + s.held_gain * (z - pred)
                    track.estimate = tool + track.offset
                else:
                    self._free(track, z)
                track.candidate, track.count = None, 0
                continue
            # an outlier: a real move only once `confirm` observations agree on it
            if track.candidate is not None and np.linalg.norm(z - track.candidate) <= s.gate:
                track.count += 1
                track.candidate = track.candidate + (z - track.candidate) / track.count
            else:
                track.candidate, track.count = z.copy(), 1
            if track.count >= s.confirm:
                track.estimate = z.copy()
                track.n, track.drift, track.last = 1, np.zeros(3), None
                if tool is not None:
                    track.offset = z - tool
                track.candidate, track.count = None, 0
                self.jumps += 1
            else:
                track.estimate = pred.copy()
                self.rejected += 1
        self._share_offsets(held, bodies or {})
        return {k: t.estimate.copy() for k, t in self._tracks.items()}

    def doubted(self) -> set[str]:
        """Keypoints whose latest observations disagree with their estimate (beyond the
        gate) but are not yet a confirmed jump: the estimate may be wrong for up to
        ``confirm - 1`` more cycles (a block knocked out of a hand still looks held)."""
        return {k for k, t in self._tracks.items() if t.count > 0}

    def _share_offsets(self, held: Mapping[str, np.ndarray], bodies: Mapping[str, str]
                       ) -> None:
        """The held keypoints of one rigid body (``cup.rim``, ``cup.base`` in one gripper)
        move as one with the tool: they share one offset, the mean of theirs. Their relative
        geometry is then the grasp-time one, not each keypoint's noise (10 mm of noise on two
        keypoints 10 cm apart tilted ``rim - base`` by about 0.05 rad). Not the corners of a
        cloth held by two grippers: they are not one body."""
        groups: dict[str, list[str]] = {}
        for key in sorted(held):
            track = self._tracks.get(key)
            if track is not None and track.held and key in bodies:
                groups.setdefault(bodies[key], []).append(key)
        for keys in groups.values():
            if len(keys) < 2:
                continue
            shared = np.mean([self._tracks[k].offset for k in keys], axis=0)
            for k in keys:
                tool = np.asarray(held[k], float)
                if np.all(np.isfinite(tool)):
                    self._tracks[k].offset = shared.copy()
                    self._tracks[k].estimate = tool + shared

    def _free(self, track: _Track, z: np.ndarray) -> None:
        """Fold an observation ``z`` (3,) inside the gate into a free keypoint's average
        (module docstring): restart it if the smoothed innovation says the keypoint moved."""
        s = self.settings
        innovation = z - track.estimate
        if not np.any(innovation):
            track.last = z
            return  # the same value again (clean input, a keypoint at rest): exactly kept
        track.drift = track.drift + s.move_gain * (innovation - track.drift)
        # the tracker's noise, from the change between successive observations about its
        # smoothed mean: a steady motion is not taken for noise (which would raise the bar
        # for telling a move), a keypoint at rest gives twice the variance of one observation
        if track.last is not None:
            step = z - track.last
            track.step = track.step + s.move_gain * (step - track.step)
            spread = float(np.mean((step - track.step) ** 2)) / 2.0
            track.noise += s.noise_gain * (spread - track.noise)
        track.last = z
        # what the smoothed innovation of a keypoint at rest spreads to (norm, m)
        at_rest = np.sqrt(track.noise * s.move_gain / (2.0 - s.move_gain) * 3.0)
        if np.linalg.norm(track.drift) > max(s.move_sigmas * at_rest, s.move_floor):
            track.n, track.drift = 0, np.zeros(3)  # it moved: start again from here
        track.n += 1
        track.estimate = track.estimate + max(1.0 / track.n, s.free_gain) * innovation

    def forget(self, key: str) -> None:
        """Drop a keypoint's estimate (the next observation starts it afresh)."""
        self._tracks.pop(key, None)
