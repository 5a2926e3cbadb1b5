"""The control cycle: :class:`Controller` (progression, backtracking, assignment search) and
:func:`run_episode` (an episode against a backend). The :class:`Backend` protocol and its
capabilities (:class:`SimulatedBackend`), what flows across it (:class:`Observation`,
:class:`AgentCommand`) and the :class:`Event`/:class:`EventKind` of each cycle live here too.
"""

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
__all__ = sorted(_EXPORTS)


def __getattr__(name: str):
    # lazy (PEP 562): importing the package loads no submodule, so no import cycle and no
    # heavy dependency comes with ``from gocmpc.mpc import ...`` of one name
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module 'gocmpc.mpc' has no attribute '{name}'")
    import importlib

    return getattr(importlib.import_module(f"gocmpc.mpc.{module}"), name)
