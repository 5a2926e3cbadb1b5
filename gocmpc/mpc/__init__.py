"""The control cycle: :class:`Controller` (progression, backtracking, assignment search) and
:func:`run_episode` (an episode against a backend). The :class:`Backend` protocol and its
capabilities (:class:`SimulatedBackend`), what flows across it (:class:`Observation`,
:class:`AgentCommand`) and the :class:`Event`/:class:`EventKind` of each cycle live here too.
"""

from gocmpc.exports import lazy_exports

_EXPORTS = {
    "Controller": "controller",
    "CycleResult": "controller",
    "run_episode": "runner",
    "EpisodeResult": "runner",
    "Event": "events",
    "EventKind": "events",
    "Backend": "interface",
    "SimulatedBackend": "interface",
    "Observation": "interface",
    "AgentCommand": "interface",
    "AgentState": "interface",
    "StopRequest": "stop",
}
__all__, __getattr__ = lazy_exports(__name__, _EXPORTS)
