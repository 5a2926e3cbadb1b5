"""The IR: ``compile_spec(TaskSpec) -> Goc``, the Graph of Constraints (pure, frozen data).

:class:`Goc` is the graph; constraints are :class:`Constraint` over the expression IR
(:class:`Expr`, :func:`evaluate`); :class:`NodeRef`/:class:`KeypointRef` parse the dotted ids;
:class:`Scene` and :func:`sample_scene` are the physical set-up one seed draws.
"""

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
}
__all__ = sorted(_EXPORTS)


def __getattr__(name: str):
    # lazy (PEP 562): importing the package loads no submodule, so no import cycle and no
    # heavy dependency comes with ``from gocmpc.ir import ...`` of one name
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module 'gocmpc.ir' has no attribute '{name}'")
    import importlib

    return getattr(importlib.import_module(f"gocmpc.ir.{module}"), name)
