"""The compiler: a validated :class:`TaskSpec` AST -> a :class:`Goc`.

One pass does every name, arity, type, shape and consistency check and collects *all* the
problems it finds (with spans) into one :class:`SpecError`; the solvers downstream assume a
valid graph. Steps:

1. collect action schemas (the spec's own, then the libraries it ``uses``);
2. bind each plan step's arguments; agent parameters become assignable subtasks (one per plan
   variable ``?x``; an unbound agent parameter gets a fresh variable);
3. one node per stage, edges along each step's stages, from ``after`` and from ``order``;
4. lower every waypoint/path/success relation to the expression IR;
5. pair grasps with releases into grasp intervals and derive, for every node, where each
   keypoint is (the transition model), rejecting races and impossible hand-offs.
"""

from __future__ import annotations

import difflib
import re
from collections import defaultdict
from dataclasses import dataclass
from typing import Any

import networkx as nx

from gocmpc.errors import Diagnostic, SpecError
from gocmpc.ir.expr import AgentAngle, AgentPos, AgentRef, Const, Constraint, Expr
from gocmpc.ir.goc import (
    Disturbance,
    EdgeInfo,
    Effect,
    Goc,
    KeypointState,
    Manipulation,
    NodeInfo,
    Subtask,
)
from gocmpc.ir.lower import (
    Binding,
    LoweringError,
    Scope,
    lower_relation,
    lower_value,
    target_keypoints,
)
from gocmpc.ir.refs import KeypointRef, NodeRef, object_of, step_of
from gocmpc.ir.scene import AgentInfo, LiquidInfo, ObjectInfo
from gocmpc.ir.separation import crowded
from gocmpc.ir.settings import compile_settings
from gocmpc.source import Span
from gocmpc.spec import expr as sx
from gocmpc.spec.ast import ActionSchema, PlanStep, StageDecl, TaskSpec

#: the operators of an ``order`` entry (only ``<`` and ``=`` are orderings; the others are
#: split out so that they are refused by name)
#: assignments tried when checking that a plan's different-agent demands can be met
DISTINCT_SEARCH_BUDGET = 100_000
_ORDER_SPLIT = re.compile(r"\s*(<=|>=|==|!=|<|>|=)\s*")


@dataclass
class _Step:
    step: PlanStep
    schema: ActionSchema
    bindings: dict[str, Binding]
    nodes: list[str]


def _bound_text(bindings: dict[str, Binding]) -> tuple[tuple[str, str], ...]:
    """(parameter, what the step binds it to) as a user would write it, for pictures."""
    out = []
    for name, b in bindings.items():
        if b.kind == "agent" and b.agent is not None:
            text = b.agent.name
        elif b.kind == "object" and b.object is not None:
            text = b.object
        elif b.kind == "keypoint" and b.keypoint is not None:
            text = b.keypoint
        elif b.value is not None:
            vals = [f"{v:g}" for v in b.value]
            text = vals[0] if b.kind == "number" and len(vals) == 1 else f"[{', '.join(vals)}]"
        else:
            continue
        out.append((name, text))
    return tuple(out)


class _Compiler:
    def __init__(self, spec: TaskSpec, library: list[ActionSchema], sources: dict[str, str]):
        self.spec = spec
        self.library = library
        self.sources = sources
        self.diags: list[Diagnostic] = []
        own = spec.span.file if spec.span is not None else None
        self.library_files = {s.span.file for s in library if s.span is not None} - {own}
        #: the plan step being compiled, so problems found inside a library action are
        #: reported where the spec uses it
        self.current: PlanStep | None = None
        self.step_of: dict[str, PlanStep] = {}
        self.sync_groups: tuple[tuple[str, ...], ...] = ()
        self.sync_agents: list[tuple[AgentRef, AgentRef, Span | None]] = []

    # ------------------------------------------------------------------ helpers
    def error(self, message: str, span: Span | None, hint: str | None = None) -> None:
        d = self._local(Diagnostic(message, span, hint))
        if d not in self.diags:  # an own action's mistake, once, not once per step using it
            self.diags.append(d)

    def _local(self, d: Diagnostic, step: PlanStep | None = None) -> Diagnostic:
        """Move a diagnostic that points into a library (``<std>``) to the plan step using
        the library action: the spec's author cannot edit the library, and its line means
        nothing next to their file."""
        step = step or self.current
        if step is None or d.span is None or d.span.file not in self.library_files:
            return d
        span = step.field_span("args") if "args" in step.model_fields_set else step.span
        return Diagnostic(f"{d.message} (in {step.action}() at {d.span.location()})", span, d.hint)

    def _effect_error(self, message: str, effect: Effect, node: str,
                      hint: str | None = None) -> None:
        """An error about one grasp/release: at the effect, or at the step if in a library."""
        d = self._local(Diagnostic(message, effect.span, hint), self.step_of.get(step_of(node)))
        if d not in self.diags:  # one per object, not one per keypoint the effect names
            self.diags.append(d)

    def _step_error(self, message: str, node: str, hint: str | None = None) -> None:
        """An error about the plan (ordering, who holds what) at a node: shown at its step."""
        step = self.step_of.get(step_of(node))
        span = step.field_span("id") if step is not None else None
        self.diags.append(Diagnostic(message, span, hint))

    def parse(self, text: str, span: Span | None) -> sx.ExprNode | None:
        try:
            return sx.parse_expression(text, span or Span("<spec>", 1, 1))
        except SpecError as e:
            self.diags.extend(self._local(d) for d in e.diagnostics)
            return None

    def relation(self, text: str, span: Span | None, scope: Scope) -> Constraint | None:
        node = self.parse(text, span)
        if node is None:
            return None
        try:
            return lower_relation(node, scope, sx.to_text(node))
        except LoweringError as e:
            self.diags.append(self._local(e.diagnostic))
            return None

    # ------------------------------------------------------------------ run
    def run(self) -> Goc:
        spec = self.spec
        self.settings = compile_settings(spec.settings)
        self.agents = self._agents()
        self.objects = self._objects()
        self.object_kps = {o.name: dict(o.keypoints) for o in self.objects}
        self.schemas = self._schemas()
        self._unbound: set[str] = set()  # steps whose arguments did not bind
        self._unbound_vars: set[str] = set()  # the plan variables those steps name
        steps = self._bind_steps()
        graph, node_path = self._graph(steps)
        subtasks, distinct = self._subtasks(steps)
        if self.diags:
            raise SpecError(self.diags, self.sources)
        manipulations, states = self._motion(graph, steps, node_path)
        if not self.diags:
            self._check_separation(graph, manipulations, states)
        start_path = {n: tuple(node_path[n]) for n in graph.nodes if graph.in_degree(n) == 0}
        success = self._success()
        disturbances = self._disturbances(graph)
        if self.diags:
            raise SpecError(self.diags, self.sources)
        nx.freeze(graph)
        return Goc(
            name=spec.task, agents=self.agents, objects=self.objects, graph=graph,
            subtasks=subtasks, distinct=distinct, manipulations=manipulations,
            keypoint_states=states, start_path=start_path, success=success,
            disturbances=disturbances, settings=self.settings,
            files=tuple(sorted(self.sources)), synchronise=self.sync_groups,
        )

    # ------------------------------------------------------------------ declarations
    def _agents(self) -> tuple[AgentInfo, ...]:
        out = []
        default = self.settings.agents
        for name, a in self.spec.agents.items():
            base = list(a.base) + [0.0] * (6 - len(a.base))
            start = a.start or [base[0], base[1], base[2] + default.start_height]
            out.append(AgentInfo(
                name, a.kind, tuple(base), a.dof, tuple(start), a.max_speed, a.max_accel,
                a.reach, a.gripper,
                default.max_angular_speed if a.max_angular_speed is None
                else a.max_angular_speed,
                default.max_angular_accel if a.max_angular_accel is None
                else a.max_angular_accel))
            if name.startswith("?"):
                self.error(f"agent name '{name}' may not start with '?'",
                           self.spec.key_span(("agents", name)))
        return tuple(out)

    def _objects(self) -> tuple[ObjectInfo, ...]:
        out = []
        for name, o in self.spec.objects.items():
            if name in self.spec.agents:
                self.error(f"'{name}' names both an agent and an object",
                           self.spec.key_span(("objects", name)))
            pos = tuple(tuple(c) if isinstance(c, list) else float(c) for c in o.position)
            out.append(ObjectInfo(name, o.shape, tuple(o.size), pos, tuple(o.orientation),
                                  {k: tuple(v) for k, v in o.keypoints.items()}, o.mass,
                                  o.color, o.fixed, o.friction, self._liquid(name, o)))
        sources = [name for name, o in self.spec.objects.items()
                   if o.liquid is not None and o.liquid.particles > 0]
        for name in sources[1:]:
            self.error(f"'{name}' and '{sources[0]}' both start with liquid; the simulation "
                       "pours from one cup", self.spec.objects[name].field_span("liquid"))
        return tuple(out)

    def _liquid(self, name: str, o) -> LiquidInfo | None:
        """The liquid of a cup, checked: only cups hold it, and it goes into another cup."""
        if o.liquid is None:
            return None
        span = o.field_span("liquid")
        if o.shape != "cup":
            self.error(f"'{name}' is a {o.shape}; only a cup can hold liquid", span)
            return None
        into = o.liquid.into
        if into is not None:
            target = self.spec.objects.get(into)
            where = o.liquid.field_span("into")
            if target is None:
                self.error(f"liquid of '{name}' goes into '{into}', which is not an object",
                           where, hint="cups: " + ", ".join(
                               n for n, x in self.spec.objects.items() if x.shape == "cup"))
                return None
            if into == name or target.shape != "cup":
                self.error(f"liquid of '{name}' must go into another cup, not '{into}'", where)
                return None
        else:
            others = [n for n, x in self.spec.objects.items() if x.shape == "cup" and n != name]
            if len(others) != 1 and o.liquid.particles > 0:
                self.error(f"the liquid of '{name}' needs `into:` (the cup it is poured "
                           f"into): the scene has {len(others)} other cups", span,
                           hint="liquid: {particles: 30, into: CUP}")
                return None
        return LiquidInfo(o.liquid.particles, o.liquid.radius, into, o.liquid.fraction)

    def _schemas(self) -> dict[str, ActionSchema]:
        out: dict[str, ActionSchema] = {s.name: s for s in self.library}
        seen: dict[str, ActionSchema] = {}
        for s in self.spec.actions:
            if s.name in seen:
                self.error(f"action '{s.name}' is defined twice", s.span)
            seen[s.name] = s
            out[s.name] = s  # a spec's own schema overrides the library's
            self._check_schema(s)
        return out

    def _check_schema(self, s: ActionSchema) -> None:
        names = set()
        for p in s.params:
            if p.name in names:
                self.error(f"parameter '{p.name}' appears twice in {s.name}()", p.span)
            names.add(p.name)
            if (p.type == "agent") != p.name.startswith("?"):
                self.error(f"parameter '{p.name}': agent parameters, and only they, are "
                           "written with '?'", p.span,
                           hint=f"?{p.name}: agent" if p.type == "agent" else None)
        stage_names = set()
        for st in s.stages:
            if st.name in stage_names:
                self.error(f"stage '{st.name}' appears twice in {s.name}()", st.span)
            stage_names.add(st.name)
            if not st.agents:
                self.error(f"stage '{st.name}' of {s.name}() names no agent", st.span,
                           hint="add `agents ?a` (YAML: agents: ['?a'])")

    # ------------------------------------------------------------------ plan
    def _bind_steps(self) -> list[_Step]:
        steps = []
        ids: set[str] = set()
        for ps in self.spec.plan:
            if ps.id in ids:
                self.error(f"duplicate step id '{ps.id}'", ps.field_span("id"))
                continue
            if "." in ps.id:
                self.error(f"step id '{ps.id}' may not contain '.'", ps.field_span("id"))
            ids.add(ps.id)
            schema = self.schemas.get(ps.action)
            if schema is None:
                self.error(f"unknown action '{ps.action}'", ps.field_span("action"),
                           hint="actions: " + ", ".join(sorted(self.schemas)))
                continue
            bindings = self._bind(ps, schema)
            if bindings is not None:
                steps.append(_Step(ps, schema, bindings, []))
            else:
                self._unbound.add(ps.id)  # its error is out: orderings naming it stay quiet
                args = ps.args.values() if isinstance(ps.args, dict) else ps.args
                # ... and so do distinct groups naming a variable only it binds
                self._unbound_vars |= {a for a in args if isinstance(a, str)
                                       and a.startswith("?")}
        return steps

    def _bind(self, ps: PlanStep, schema: ActionSchema) -> dict[str, Binding] | None:
        params = schema.params
        given: dict[str, tuple[Any, Span | None]] = {}
        ok = True
        if isinstance(ps.args, list):
            if len(ps.args) > len(params):
                self.error(f"{schema.name}() takes {len(params)} arguments, got {len(ps.args)}",
                           ps.field_span("args"), hint=_signature(schema))
                return None
            for p, (i, v) in zip(params, enumerate(ps.args), strict=False):
                given[p.name] = (v, ps.field_span(("args", i)))
        else:
            names = {p.name for p in params}
            for k, v in ps.args.items():
                key = k if k in names else (f"?{k}" if f"?{k}" in names else k)
                if key not in names:
                    self.error(f"{schema.name}() has no parameter '{k}'",
                               ps.key_span(("args", k)), hint=_signature(schema))
                    ok = False
                    continue
                given[key] = (v, ps.field_span(("args", k)))
        out: dict[str, Binding] = {}
        for p in params:
            if p.name in given:
                value, span = given[p.name]
            elif p.type == "agent":
                value, span = None, ps.span  # fresh variable
            elif p.default is not None:
                value, span = p.default, p.span
            else:
                self.error(f"{schema.name}() is missing argument '{p.name}' ({p.type})",
                           ps.field_span("args"), hint=_signature(schema))
                ok = False
                continue
            b = self._binding(ps, p.name, p.type, value, span)
            if b is None:
                ok = False
            else:
                out[p.name] = b
        return out if ok else None

    def _binding(self, ps: PlanStep, pname: str, ptype: str, value: Any,
                 span: Span | None) -> Binding | None:
        if ptype == "agent":
            if value is None:
                return Binding("agent", agent=AgentRef(f"{ps.id}.{pname}", slot=True))
            if isinstance(value, str) and value.startswith("?"):
                return Binding("agent", agent=AgentRef(value, slot=True))
            if isinstance(value, str) and value in self.spec.agents:
                return Binding("agent", agent=AgentRef(value))
            if isinstance(value, dict) and len(value) == 1 and None in value.values():
                # YAML reads an unquoted ?a inside [...] as a "complex key" mapping
                var = next(iter(value))
                self.error(f"'?{var}' was read by YAML as a mapping (parameter {pname})", span,
                           hint=f"quote it: '?{var}'")
                return None
            self.error(f"'{value}' is not an agent (parameter {pname})", span,
                       hint="agents: " + ", ".join(self.spec.agents) + ", or a variable ?x")
            return None
        if ptype == "object":
            if isinstance(value, str) and value in self.object_kps:
                return Binding("object", object=value)
            self.error(f"'{value}' is not an object (parameter {pname})", span,
                       hint="objects: " + ", ".join(self.object_kps) if self.object_kps else None)
            return None
        if ptype == "keypoint":
            if isinstance(value, str) and "." in value:
                ref = KeypointRef.parse(value)
                kps = self.object_kps.get(ref.object)
                if kps is not None and ref.keypoint in kps:
                    return Binding("keypoint", keypoint=value)
                if kps is not None:
                    close = difflib.get_close_matches(ref.keypoint, list(kps), n=1)
                    self.error(f"object '{ref.object}' has no keypoint '{ref.keypoint}' "
                               f"(parameter {pname})", span,
                               hint=(f"did you mean '{ref.object}.{close[0]}'? " if close
                                     else "") + f"{ref.object}'s keypoints: " + ", ".join(kps))
                    return None
            self.error(f"'{value}' is not a keypoint like object.name (parameter {pname})", span,
                       hint="objects: " + ", ".join(self.object_kps) if self.object_kps else None)
            return None
        if ptype == "vector":
            if isinstance(value, list) and len(value) == 3 and all(
                    isinstance(x, (int, float)) and not isinstance(x, bool) for x in value):
                return Binding("vector", value=tuple(float(x) for x in value))
            if isinstance(value, str):
                return self._vector_expression(pname, value, span)
            self.error(f"parameter {pname} takes a vector [x, y, z] or an expression over "
                       f"keypoints, got {value!r}", span,
                       hint="e.g. 'bin.center + [0, 0, 0.03]'")
            return None
        if isinstance(value, (int, float)) and not isinstance(value, bool):
            return Binding("number", value=(float(value),))
        self.error(f"parameter {pname} takes a number, got {value!r}", span)
        return None

    def _vector_expression(self, pname: str, text: str, span: Span | None) -> Binding | None:
        """A vector argument written as an expression (``bin_a.center + [0, 0, 0.03]``):
        lowered in the plan's scope (objects and their keypoints; no agents, no plan
        variables), and it must be a 3-vector."""
        node = self.parse(text, span)
        if node is None:
            return None
        try:
            value = lower_value(node, self._scope({}))
        except LoweringError as e:
            self.diags.append(e.diagnostic)
            return None
        if not isinstance(value, Expr) or value.shape != (3,):
            what = "an agent" if isinstance(value, AgentRef) else (
                f"a value of shape {value.shape}" if isinstance(value, Expr) else repr(text))
            self.error(f"parameter {pname} takes a 3-vector; '{text}' is {what}", span,
                       hint="e.g. 'bin.center + [0, 0, 0.03]'")
            return None
        if any(isinstance(e, (AgentPos, AgentAngle)) for e in value.walk()):
            # the waypoint problem knows an agent's pose only at the nodes it visits
            self.error(f"parameter {pname}: a vector argument may name keypoints, not "
                       f"agents ('{text}')", span)
            return None
        if isinstance(value, Const):
            return Binding("vector", value=tuple(float(x) for x in value.value))
        return Binding("vector", expr=value)

    def _scope(self, bindings: dict[str, Binding]) -> Scope:
        return Scope(bindings, self.spec.agents, self.object_kps)

    # ------------------------------------------------------------------ graph
    def _graph(self, steps: list[_Step]) -> tuple[nx.DiGraph, dict[str, list[Constraint]]]:
        g = nx.DiGraph()
        node_path: dict[str, list[Constraint]] = {}
        by_id = {s.step.id: s for s in steps}
        for s in steps:
            self.step_of[s.step.id] = s.step
        for s in steps:
            self.current = s.step
            scope = self._scope(s.bindings)
            prev = None
            for st in s.schema.stages:
                nid = f"{s.step.id}.{st.name}"
                if nid in g:  # a stage name used twice: reported, located, by the schema check
                    continue
                info = self._node(s, st, nid, scope)
                g.add_node(nid, info=info)
                node_path[nid] = [c for c in (self.relation(t, st.field_span(("path", i)), scope)
                                              for i, t in enumerate(st.path)) if c is not None]
                if prev is not None:
                    g.add_edge(prev, nid, kind="stage")
                prev = nid
                s.nodes.append(nid)
        self.current = None
        for s in steps:
            for i, ref in enumerate(s.step.after):
                src = self._stage_ref(ref, by_id, s.step.field_span(("after", i)), last=True)
                if src is not None:
                    if src in s.nodes:
                        self.error(f"step '{s.step.id}' cannot come after itself",
                                   s.step.field_span(("after", i)))
                        continue
                    g.add_edge(src, s.nodes[0], kind="after", span=s.step.field_span(("after", i)))
        sync: list[tuple[str, str, Span | None]] = []
        for i, text in enumerate(self.spec.order):
            span = self.spec.field_span(("order", i))
            tokens = _ORDER_SPLIT.split(text)
            parts, ops = [p.strip() for p in tokens[0::2]], tokens[1::2]
            if len(parts) < 2 or not all(parts):
                self.error("an ordering is written 'step.stage < step.stage' (before) or "
                           "'step.stage = step.stage' (together)", span)
                continue
            bad = [o for o in ops if o not in ("<", "=")]
            if bad:
                self.error(f"'{bad[0]}' is not an ordering of stages", span,
                           hint="write '<' (the left stage is done first) or '=' (both "
                                "stages are reached together)")
                continue
            refs = [self._stage_ref(p, by_id, span, last=False) for p in parts]
            if None in refs:
                continue
            for a, op, b in zip(refs, ops, refs[1:], strict=False):
                if op == "<":
                    g.add_edge(a, b, kind="order", span=span)
                else:
                    sync.append((a, b, span))
        self.sync_groups = self._synchronise(g, sync)
        try:
            cycle = nx.find_cycle(g)
        except nx.NetworkXNoCycle:
            cycle = None
        if cycle:
            names = " -> ".join([a for a, _ in cycle] + [cycle[0][0]])
            span = next((g.edges[a, b].get("span") for a, b in cycle if g.edges[a, b].get("span")),
                        None)
            if span is None:  # a cycle of stage edges only: point at the step it is in
                step = self.step_of.get(step_of(cycle[0][0]))
                span = step.span if step is not None else None
            self.error(f"the plan has a cycle: {names}", span,
                       hint="remove one of the 'after' or 'order' entries on this cycle")
        for a, b in list(g.edges):
            data = dict(g.edges[a, b])
            g.edges[a, b].clear()
            # an `order` edge only sequences two stages of different steps: the target's path
            # constraints belong to the way from its own step's previous stage
            path = () if data["kind"] == "order" else tuple(node_path[b])
            g.edges[a, b]["info"] = EdgeInfo(a, b, data["kind"], path)
        return g, node_path

    def _synchronise(self, g: nx.DiGraph, pairs: list[tuple[str, str, Span | None]]
                     ) -> tuple[tuple[str, ...], ...]:
        """Groups of stages of different steps that ``order: a.x = b.y`` makes be reached
        together: every group member gets the predecessors of all of them (no member can be
        reached before the others could), and their agents must be different agents (kept
        in :attr:`sync_agents` for the subtask table)."""
        uf = nx.utils.UnionFind()
        spans: dict[str, Span | None] = {}
        for a, b, span in pairs:
            if a == b:
                self.error(f"'{a} = {a}': a stage is synchronised with itself", span)
                continue
            if g.nodes[a]["info"].step == g.nodes[b]["info"].step:
                self.error(f"{a} and {b} are stages of one step, which follow each other",
                           span, hint="'=' synchronises stages of different steps")
                continue
            if nx.has_path(g, a, b) or nx.has_path(g, b, a):
                first, second = (a, b) if nx.has_path(g, a, b) else (b, a)
                self.error(f"{first} comes before {second} (through the plan's steps and "
                           "orderings), so they cannot be reached together", span,
                           hint="remove the ordering, or the '='")
                continue
            for ra in g.nodes[a]["info"].agents:
                for rb in g.nodes[b]["info"].agents:
                    if ra == rb:
                        self.error(f"{a} and {b} are both done by {ra}, which cannot be at "
                                   "two stages at once", span,
                                   hint="bind them to different agents (or variables)")
                    else:
                        self.sync_agents.append((ra, rb, span))
            uf.union(a, b)
            spans.setdefault(a, span)
            spans.setdefault(b, span)
        groups = []
        for members in uf.to_sets():
            group = tuple(sorted(members, key=list(g.nodes).index))
            if len(group) < 2:
                continue
            preds = {p for m in group for p in g.predecessors(m)} - set(group)
            for m in group:
                for p in sorted(preds):
                    if not g.has_edge(p, m):
                        g.add_edge(p, m, kind="order", span=spans.get(m))
            groups.append(group)
        return tuple(sorted(groups))

    def _stage_ref(self, ref: str, by_id: dict[str, _Step], span: Span | None,
                   last: bool) -> str | None:
        parsed = NodeRef.parse(ref)
        step_id, stage = parsed.step, parsed.stage
        s = by_id.get(step_id)
        if s is None and step_id in self._unbound:
            return None
        if s is None:
            self.error(f"unknown step '{step_id}'", span,
                       hint="steps: " + ", ".join(by_id) if by_id else None)
            return None
        if not stage:
            return s.nodes[-1] if last else s.nodes[0]
        nid = f"{step_id}.{stage}"
        if nid not in s.nodes:
            self.error(f"step '{step_id}' ({s.schema.name}) has no stage '{stage}'", span,
                       hint="stages: " + ", ".join(st.name for st in s.schema.stages))
            return None
        return nid

    def _node(self, s: _Step, st: StageDecl, nid: str, scope: Scope) -> NodeInfo:
        agents: list[AgentRef] = []
        for i, a in enumerate(st.agents):
            b = s.bindings.get(a)
            span = st.field_span(("agents", i))
            if b is not None and b.kind == "agent":
                ref = b.agent
            elif a in self.spec.agents:
                ref = AgentRef(a)
            else:
                self.error(f"'{a}' in stage {st.name} of {s.schema.name}() is not an agent "
                           "parameter or agent", span)
                continue
            if ref in agents:
                self.error(f"agent {a} listed twice in stage {st.name}", span)
                continue
            agents.append(ref)
        waypoint = [c for c in (self.relation(t, st.field_span(("waypoint", i)), scope)
                                for i, t in enumerate(st.waypoint)) if c is not None]
        effects: list[Effect] = []
        for kind, items in (("grasp", st.grasp), ("release", st.release)):
            for i, item in enumerate(items):
                span = st.field_span((kind, i))
                eff = self._effect(kind, item, agents, st, scope, span, i, len(items))
                if eff is not None:
                    effects.append(eff)
        return NodeInfo(nid, s.step.id, st.name, s.schema.name, tuple(agents), tuple(waypoint),
                        tuple(effects), st.span, self._dwell(s, st),
                        bound=_bound_text(s.bindings),
                        step_span=s.step.field_span("args") if "args" in s.step.model_fields_set
                        else s.step.span)

    def _dwell(self, s: _Step, st: StageDecl) -> float:
        """The stage's dwell in seconds: a number, or what the step binds the action's number
        parameter of that name to (0 after an error, reported at the stage's ``dwell``)."""
        if not isinstance(st.dwell, str):
            return float(st.dwell)
        span = st.field_span("dwell")
        b = s.bindings.get(st.dwell)
        if b is None or b.kind != "number" or b.value is None:
            numbers = [p.name for p in s.schema.params if p.type == "number"]
            self.error(f"dwell {st.dwell}: {s.schema.name}() has no number parameter "
                       f"'{st.dwell}'", span,
                       hint=(f"its number parameters: {', '.join(numbers)}; " if numbers
                             else "") + f"declare one ({st.dwell}: number = 0.5) or write "
                            "the seconds (dwell 0.5)")
            return 0.0
        value = b.value[0]
        if not 0.0 <= value <= 600.0:
            self.error(f"dwell {st.dwell} = {value:g} s in step {s.step.id}: a dwell is a "
                       "time within 0..600 s", span)
            return 0.0
        return value

    def _effect(self, kind: str, item: str, agents: list[AgentRef], st: StageDecl, scope: Scope,
                span: Span | None, index: int, count: int) -> Effect | None:
        who, sep, target = item.partition(":")
        if sep:
            who, target = who.strip(), target.strip()
            b = scope.params.get(who)
            ref = b.agent if b is not None and b.kind == "agent" else (
                AgentRef(who) if who in self.spec.agents else None)
            if ref is None or ref not in agents:
                self.error(f"{kind} by '{who}': not an agent of stage {st.name}", span)
                return None
        else:
            target = item.strip()
            if len(agents) == 1:
                ref = agents[0]
            elif len(agents) == count:
                ref = agents[index]  # several agents: the i-th grasps the i-th item
            else:
                if agents:
                    self.error(f"stage {st.name} has {len(agents)} agents; say who does the "
                               f"{kind}", span, hint=f"{kind}: ['?a: {target}']")
                return None
        node = self.parse(target, span)
        if node is None:
            return None
        try:
            keys = target_keypoints(node, scope)
        except LoweringError as e:
            self.diags.append(self._local(e.diagnostic))
            return None
        for k in keys:
            obj = object_of(k)
            info = next(o for o in self.objects if o.name == obj)
            if info.fixed and kind == "grasp":
                self.error(f"'{obj}' is a fixture and cannot be grasped", span)
                return None
            if info.deformable and len(keys) > 1:
                self.error(f"'{obj}' is a cloth: grasp one of its keypoints", span,
                           hint="e.g. " + keys[0])
                return None
        whole = len(keys) > 1 or not (isinstance(node, sx.Ref) and (len(node.parts) > 1 or (
            node.parts[0] in scope.params and scope.params[node.parts[0]].kind == "keypoint")))
        return Effect(kind, ref, keys, object_of(keys[0]) if whole else keys[0], span)

    # ------------------------------------------------------------------ subtasks
    def _subtasks(self, steps: list[_Step]) -> tuple[tuple[Subtask, ...], tuple[tuple[str, str], ...]]:
        users: dict[str, list[_Step]] = defaultdict(list)
        spans: dict[str, Span | None] = {}
        distinct: set[tuple[str, str]] = set()
        for s in steps:
            slots = []
            for p in s.schema.params:
                b = s.bindings.get(p.name)
                if b is not None and b.kind == "agent" and b.agent.slot:
                    users[b.agent.name].append(s)
                    spans.setdefault(b.agent.name, s.step.span)
                    slots.append(b.agent.name)
            for i, a in enumerate(slots):
                for b in slots[i + 1:]:
                    if a != b:
                        distinct.add(tuple(sorted((a, b))))
            fixed = [b.agent.name for b in s.bindings.values()
                     if b.kind == "agent" and not b.agent.slot]
            if len(fixed) != len(set(fixed)):
                self.error(f"step '{s.step.id}' binds one agent to two agent parameters",
                           s.step.field_span("args"))
        all_agents = tuple(self.spec.agents)
        # what `distinct:` and `order: a = b` demand: pairs of variables, and agents a
        # variable may not be (with where each demand was written)
        pairs, excluded = self._distinct_demands(set(users))
        out = []
        for sid, ss in users.items():
            eligible = set(all_agents)
            for s in ss:
                if s.step.agents is not None:
                    for i, a in enumerate(s.step.agents):
                        if a not in self.spec.agents:
                            self.error(f"unknown agent '{a}'", s.step.field_span(("agents", i)),
                                       hint="agents: " + ", ".join(all_agents))
                    eligible &= set(s.step.agents)
            elig = tuple(a for a in all_agents if a in eligible)
            if not elig:
                self.error(f"no agent is eligible for {sid}", spans[sid])
            kept = tuple(a for a in elig if a not in excluded.get(sid, {}))
            if elig and not kept:
                span = next(iter(excluded[sid].values()))
                self.error(f"{sid} must be a different agent from "
                           f"{', '.join(sorted(excluded[sid]))}, and no other agent is "
                           "eligible for it", span)
            elig = kept or elig
            out.append(Subtask(sid, tuple(dict.fromkeys(s.step.id for s in ss)), elig, spans[sid]))
        demanded = {p: span for p, span in pairs.items() if p not in distinct}
        distinct |= set(pairs)
        if not self.diags:
            self._check_distinct(out, distinct, demanded)
        return tuple(out), tuple(sorted(distinct))

    def _distinct_demands(self, variables: set[str]
                          ) -> tuple[dict[tuple[str, str], Span | None],
                                     dict[str, dict[str, Span | None]]]:
        """The different-agent demands of ``distinct:`` groups and of ``order: a = b``:
        variable pairs (sorted) and, per variable, agent names it may not be."""
        pairs: dict[tuple[str, str], Span | None] = {}
        excluded: dict[str, dict[str, Span | None]] = defaultdict(dict)

        def demand(a: str, b: str, span: Span | None) -> None:
            if a.startswith("?") or a in variables:
                if b.startswith("?") or b in variables:
                    pairs.setdefault(tuple(sorted((a, b))), span)
                else:
                    excluded[a].setdefault(b, span)
            elif b.startswith("?") or b in variables:
                excluded[b].setdefault(a, span)

        for gi, group in enumerate(self.spec.distinct):
            seen: list[str] = []
            for name in group:
                span = self.spec.field_span(("distinct", gi))
                if name.startswith("?"):
                    if name not in variables and name in self._unbound_vars:
                        continue  # its step did not bind: that error is out already
                    if name not in variables:
                        self.error(f"distinct: '{name}' is not a plan variable", span,
                                   hint="plan variables: " + ", ".join(
                                       sorted(v for v in variables if v.startswith("?")))
                                   if any(v.startswith("?") for v in variables) else
                                   "a plan variable is an agent argument '?x' of a step")
                        continue
                elif name not in self.spec.agents:
                    self.error(f"distinct: '{name}' is neither a plan variable nor an agent",
                               span, hint="agents: " + ", ".join(self.spec.agents))
                    continue
                if name in seen:
                    self.error(f"distinct: '{name}' is listed twice; it cannot differ from "
                               "itself", span)
                    continue
                for other in seen:
                    demand(other, name, span)
                seen.append(name)
        for ra, rb, span in self.sync_agents:
            demand(ra.name, rb.name, span)
        return pairs, excluded

    def _check_distinct(self, subtasks: list[Subtask], distinct: set[tuple[str, str]],
                        demanded: dict[tuple[str, str], Span | None]) -> None:
        """Refuse a plan whose different-agent demands no assignment meets (e.g. three
        variables that must all differ with two eligible agents): a bounded backtracking
        search for one assignment; a search that runs out of budget accepts."""
        if not demanded:
            return
        elig = {s.id: s.eligible for s in subtasks}
        neighbours: dict[str, set[str]] = defaultdict(set)
        for a, b in distinct:
            if a in elig and b in elig:
                neighbours[a].add(b)
                neighbours[b].add(a)
        order = sorted(elig, key=lambda v: (len(elig[v]), v))
        budget = [DISTINCT_SEARCH_BUDGET]

        def extend(i: int, chosen: dict[str, str]) -> bool | None:
            if i == len(order):
                return True
            v = order[i]
            for agent in elig[v]:
                budget[0] -= 1
                if budget[0] < 0:
                    return None
                if any(chosen.get(u) == agent for u in neighbours[v]):
                    continue
                chosen[v] = agent
                found = extend(i + 1, chosen)
                if found is not False:
                    return found
                del chosen[v]
            return False

        if extend(0, {}) is False:
            (a, b), span = next(iter(demanded.items()))
            involved = sorted({v for p in demanded for v in p})
            self.error(f"no assignment makes {', '.join(involved)} different agents: "
                       f"eligible are {', '.join(sorted({x for v in involved for x in elig.get(v, ())}))}"
                       , span, hint="declare more agents, relax `agents:` of a step, or drop "
                                    "a distinct entry")

    # ------------------------------------------------------------------ transition model
    def _motion(self, g: nx.DiGraph, steps: list[_Step], node_path: dict[str, list[Constraint]]):
        """Who holds what along the graph: each keypoint's grasp/release events in topological
        order, checked (a grasp of what is held, a release of what is not, holds that overlap
        unordered) and turned into the nodes' manipulations and holding constraints.

        Long (~110 lines) on purpose: the checks and the construction walk the same event
        lists with the same ``before``/``ordered`` closures over the graph's ancestors."""
        order = list(nx.lexicographical_topological_sort(g))
        anc = {n: nx.ancestors(g, n) for n in g.nodes}

        def before(a: str, b: str) -> bool:  # a strictly precedes b
            return a in anc[b]

        def ordered(a: str, b: str) -> bool:
            return a == b or before(a, b) or before(b, a)

        # events per keypoint, in topological order of their nodes
        events: dict[str, list[tuple[str, Effect]]] = defaultdict(list)
        for n in order:
            # a stage's releases take effect before its grasps: one synchronised stage can
            # then hand an object over (the giver lets go as the taker closes)
            effs = g.nodes[n]["info"].effects
            for e in sorted(effs, key=lambda e: e.kind != "release"):
                for k in e.keypoints:
                    events[k].append((n, e))
        by_key: dict[str, list[Manipulation]] = defaultdict(list)
        rigid = {o.name for o in self.objects if not o.deformable}
        # (keypoint, agent) of a second hold refused on a rigid object: its release is no
        # error of its own (it would say "nobody holds it", pointing at the wrong line)
        refused: set[tuple[str, AgentRef]] = set()
        for k, evs in events.items():
            for (n1, e1), (n2, e2) in zip(evs, evs[1:], strict=False):
                if not ordered(n1, n2):
                    self._step_error(f"{e1.kind} of {k} at {n1} and {e2.kind} at {n2} are not "
                                     "ordered: two agents could act on it at once", n2,
                                     hint=f"add `after: [{n1}]` to step {step_of(n2)}")
            open_grasp: tuple[str, list[Effect]] | None = None
            for n, e in evs:
                if e.kind == "grasp":
                    if open_grasp is not None and open_grasp[0] != n:
                        self._effect_error(f"{e.target} is grasped at {n} while still held "
                                           f"since {open_grasp[0]}", e, n)
                        continue
                    if open_grasp is None:
                        open_grasp = (n, [e])
                    elif object_of(k) in rigid and \
                            e.agent not in [x.agent for x in open_grasp[1]]:
                        self._effect_error(
                            f"'{object_of(k)}' would be held by "
                            f"{', '.join(str(x.agent) for x in open_grasp[1])} and {e.agent} "
                            f"at once (both grasp it at {n}): two agents cannot carry one "
                            "rigid object together", e, n,
                            hint="a hand-over passes it in one synchronised stage: the giver "
                                 "releases, the taker grasps; to carry a long part with two "
                                 "arms, make it `shape: cloth` (its keypoints move apart) or "
                                 "let one arm carry it")
                        refused.add((k, e.agent))
                    else:
                        open_grasp[1].append(e)
                else:
                    if (k, e.agent) in refused:
                        continue
                    if open_grasp is None:
                        self._effect_error(f"release of {e.target} at {n}, but nobody holds "
                                           "it then", e, n)
                        continue
                    holders = [x.agent for x in open_grasp[1]]
                    if e.agent not in holders:
                        self._effect_error(f"{e.target} is released by {e.agent} at {n} but "
                                           f"held by {', '.join(map(str, holders))}", e, n,
                                           hint="the same agent variable must grasp and release")
                    by_key[k].append(self._manip(k, open_grasp, n))
                    open_grasp = None
            if open_grasp is not None:
                by_key[k].append(self._manip(k, open_grasp, None))
        # merge keypoints of one object grasped together into one manipulation
        merged: dict[tuple, Manipulation] = {}
        for k, ms in by_key.items():
            for m in ms:
                key = (m.agents, m.grasp, m.release)
                if key in merged:
                    old = merged[key]
                    merged[key] = Manipulation(old.id, old.agents, old.keypoints + (k,),
                                               old.grasp, old.release)
                else:
                    merged[key] = Manipulation("", m.agents, (k,), m.grasp, m.release)
        manipulations = []
        for i, m in enumerate(sorted(merged.values(), key=lambda m: (order.index(m.grasp),
                                                                      m.keypoints))):
            mid = f"m{i}"
            manipulations.append(Manipulation(mid, m.agents, m.keypoints, m.grasp, m.release))
        for m in manipulations:
            info = g.nodes[m.grasp]["info"]
            if len(m.agents) > 1 and not info.synchronised:  # pragma: no cover - one node
                self.error(f"{m.keypoints[0]} is held by several agents", info.span)
        key_manips: dict[str, list[Manipulation]] = defaultdict(list)
        for m in manipulations:
            for k in m.keypoints:
                key_manips[k].append(m)
        # two different grasps of the same rigid object overlapping in time
        self._check_joint_holds(manipulations, before, ordered)
        states: dict[str, dict[str, KeypointState]] = {}
        for n in order:
            info: NodeInfo = g.nodes[n]["info"]
            referenced = self._referenced(info, node_path[n])
            for succ in g.successors(n):  # a path constraint also holds where its edge starts
                for c in g.edges[n, succ]["info"].path:
                    if c.residual is not None:
                        referenced |= c.keypoint_keys()
            for e in info.effects:
                referenced |= set(e.keypoints)
            st: dict[str, KeypointState] = {}
            for k in sorted(set(self._all_keys()) ):
                s = self._state(n, k, key_manips[k], before)
                if s is None:
                    if k in referenced:
                        ms = key_manips[k]
                        culprit = next((m for m in ms if not (ordered(m.grasp, n))), ms[0])
                        self._step_error(f"{n} uses {k}, which {culprit.agent} may be moving at "
                                         f"that time (grasped at {culprit.grasp})", n,
                                   hint=f"order the steps: add `after: [{step_of(culprit.grasp)}]`"
                                        f" to step {info.step}, or the reverse")
                    continue
                st[k] = s
            states[n] = st
        for n in order:
            info = g.nodes[n]["info"]
            for k, s in states[n].items():
                if s.kind == "held":
                    m = next(x for x in manipulations if x.id == s.manipulation)
                    if m.grasp != n and not set(m.agents) & set(info.agents) and \
                            k in self._referenced(info, node_path[n]):
                        self._step_error(f"{n} constrains {k}, which {m.agent} is carrying, but "
                                         f"{m.agent} is not an agent of this stage", n)
        return tuple(manipulations), states

    def _check_separation(self, g: nx.DiGraph, manipulations, states) -> None:
        """A stage that needs two agents closer than ``min_agent_distance``
        (:mod:`gocmpc.ir.separation`), reported at the stage (or the step using a library
        action)."""
        settings = self.spec.settings
        nodes = {n: g.nodes[n]["info"] for n in g.nodes}
        groups = [(n,) for n, info in nodes.items() if info.synchronised]
        groups += list(self.sync_groups)
        found = crowded(groups, nodes, states, manipulations,
                        {a.name: a for a in self.agents}, {o.name: o for o in self.objects},
                        settings.min_agent_distance, settings.epsilon, settings.hold_tolerance)
        for c in found:
            info = nodes[c.node]
            self.current = self.step_of.get(info.step)
            self.error(f"{c.node} needs {c.a} and {c.b} within {c.distance:.3f} m of each "
                       f"other, but settings.min_agent_distance keeps end-effectors "
                       f"{settings.min_agent_distance:g} m apart: the stage can never be "
                       "reached", info.span,
                       hint="grasp at points further apart (or offset the taker), or set a "
                            "smaller settings.min_agent_distance")
        self.current = None

    def _referenced(self, info: NodeInfo, path: list[Constraint]) -> set[str]:
        """Keypoints whose position the waypoint problem needs at this node (holding and
        gripper relations are checked from observations instead)."""
        out: set[str] = set()
        for c in list(info.waypoint) + list(path):
            if c.residual is not None:
                out |= c.keypoint_keys()
        return out

    def _check_joint_holds(self, manipulations, before, ordered) -> None:
        objs: dict[str, list[Manipulation]] = defaultdict(list)
        for m in manipulations:
            for k in m.keypoints:
                obj = object_of(k)
                info = next(o for o in self.objects if o.name == obj)
                if not info.deformable and m not in objs[obj]:
                    objs[obj].append(m)
        for obj, ms in objs.items():
            for i, a in enumerate(ms):
                for b in ms[i + 1:]:
                    if a.agents == b.agents:
                        continue
                    a_end = a.release
                    b_end = b.release
                    a_before_b = a_end is not None and (a_end == b.grasp or before(a_end, b.grasp))
                    b_before_a = b_end is not None and (b_end == a.grasp or before(b_end, a.grasp))
                    if not (a_before_b or b_before_a):
                        self._step_error(f"'{obj}' would be held by {a.agent} (from {a.grasp}) and "
                                         f"{b.agent} (from {b.grasp}) at once; two agents cannot "
                                         "carry one rigid object together (a hand-over passes it "
                                         "in one synchronised stage: the giver releases, the "
                                         "taker grasps)", b.grasp)

    def _all_keys(self) -> list[str]:
        return [k for o in self.objects for k in o.keypoint_keys()]

    @staticmethod
    def _manip(k: str, grasp: tuple[str, list[Effect]], release: str | None) -> Manipulation:
        return Manipulation("", tuple(e.agent for e in grasp[1]), (k,), grasp[0], release)

    @staticmethod
    def _state(n: str, k: str, ms: list[Manipulation], before) -> KeypointState | None:
        """Where keypoint k is when node n is reached; None if that depends on timing."""
        state = KeypointState("initial")
        for m in ms:  # manipulations of one keypoint are totally ordered (checked above)
            if m.grasp == n:
                return state  # grasped on completion of n: still where it was
            if before(n, m.grasp):
                return state
            if not before(m.grasp, n):
                return None  # concurrent with the grasp
            if m.release is None:
                return KeypointState("held", m.id)
            if m.release == n or before(n, m.release):
                return KeypointState("held", m.id)
            if not before(m.release, n):
                return None  # concurrent with the release
            state = KeypointState("placed", m.id)
        return state

    # ------------------------------------------------------------------ success, disturbances
    def _success(self) -> tuple[Constraint, ...]:
        scope = self._scope({})
        out = []
        for i, text in enumerate(self.spec.success):
            c = self.relation(text, self.spec.field_span(("success", i)), scope)
            if c is not None:
                out.append(c)
        return tuple(out)

    def _disturbances(self, g: nx.DiGraph) -> tuple[Disturbance, ...]:
        out = []
        for d in self.spec.disturbances:
            span = d.span
            if d.kind == "disable":
                if d.target not in self.spec.agents:
                    self.error(f"disable: '{d.target}' is not an agent", d.field_span("target"))
                    continue
            elif d.target not in self.object_kps:
                self.error(f"{d.kind}: '{d.target}' is not an object", d.field_span("target"))
                continue
            if (d.at is None) == (d.on is None):
                self.error("a disturbance happens either 'at' a time or 'on' an event", span)
                continue
            if d.kind == "push" and d.delta is None:
                self.error("push needs 'delta' [dx, dy, dz]", span)
                continue
            if d.kind == "move" and d.to is None:
                self.error("move needs 'to' [x, y, z]", span)
                continue
            for field_name in ("delta", "to"):
                v = getattr(d, field_name)
                if v is not None and len(v) != 3:
                    self.error(f"'{field_name}' is [x, y, z]", d.field_span(field_name))
            on = None
            if d.on is not None:
                kind, _, name = d.on.partition(" ")
                name = name.strip()
                if kind in ("grasp", "release"):
                    if name not in self.object_kps and name not in set(self._all_keys()):
                        self.error(f"event '{d.on}': '{name}' is not an object", d.field_span("on"))
                        continue
                elif kind == "complete":
                    if name not in g.nodes:
                        # a whole step: its last stage (the one no other stage of it follows)
                        stages = [n for n in g.nodes if n.startswith(f"{name}.")]
                        last = [n for n in stages
                                if not any(m.startswith(f"{name}.") for m in g.successors(n))]
                        if len(last) != 1:
                            self.error(f"event '{d.on}': no node or step '{name}'"
                                       if not stages else
                                       f"event '{d.on}': step '{name}' ends in several "
                                       f"stages ({', '.join(sorted(last))}); name one",
                                       d.field_span("on"), hint="nodes are step.stage")
                            continue
                        name = last[0]
                else:
                    self.error(f"unknown event '{d.on}'", d.field_span("on"),
                               hint="events: 'grasp OBJ', 'release OBJ', 'complete STEP.STAGE'")
                    continue
                on = (kind, name)
            out.append(Disturbance(d.kind, d.target, d.at, on, d.delay,
                                   tuple(d.delta) if d.delta else None,
                                   tuple(d.to) if d.to else None))
        return tuple(out)


def _signature(schema: ActionSchema) -> str:
    return f"{schema.name}(" + ", ".join(f"{p.name}: {p.type}" for p in schema.params) + ")"


def compile_spec(spec: TaskSpec, library: list[ActionSchema] | None = None,
                 sources: dict[str, str] | None = None) -> Goc:
    """Compile a validated spec into a GoC; raises :class:`SpecError` listing every problem.

    ``library`` defaults to the schemas of the libraries named in ``spec.uses``.
    """
    if library is None:
        from gocmpc.spec.library import load_libraries

        try:
            library = load_libraries(spec)
        except SpecError as e:  # keep the sources so the error shows the `uses` line
            raise SpecError(e.diagnostics, {**(sources or {}), **e.sources}) from None
    return _Compiler(spec, library, sources or {}).run()
