"""The IR: ``compile_spec(TaskSpec) -> Goc``, the Graph of Constraints (pure, frozen data).

:class:`Goc` is the graph; constraints are :class:`Constraint` over the expression IR
(:class:`Expr`, :func:`evaluate`); :class:`NodeRef`/:class:`KeypointRef` parse the dotted ids;
:class:`Scene` and :func:`sample_scene` are the physical set-up one seed draws;
:class:`ControllerSettings` is the tree of every tuning value (``Goc.settings``);
:func:`agent_sequences` is each agent's path through the remaining graph under an assignment.
"""

from gocmpc.exports import lazy_exports

_EXPORTS = {
    "compile_spec": "compile",
    "Goc": "goc",
    "Constraint": "expr",
    "Expr": "expr",
    "evaluate": "expr",
    "NodeRef": "refs",
    "KeypointRef": "refs",
    "Scene": "scene",
    "AgentInfo": "scene",
    "ObjectInfo": "scene",
    "sample_scene": "scene",
    "ControllerSettings": "settings",
    "agent_sequences": "traversal",
    "ordering_graph": "traversal",
    "compile_settings": "settings",
}
__all__, __getattr__ = lazy_exports(__name__, _EXPORTS)
