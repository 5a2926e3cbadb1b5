"""Fuzz the spec front end: grammar walks, mutations of the shipped specs, YAML structure
mutations, hostile ReKep programs; every input must be accepted or refused with a SpecError.

    nice -n 19 python benchmarks/fuzz.py --inputs 100000 --json fuzz.json

Each input goes through what ``gocmpc validate`` does (read, validate, compile), or through
the ReKep importer. Reported: inputs tried / accepted / rejected (SpecError) / crashes (any
other exception: the input is saved under ``--crash-dir``) / slow inputs (over ``--slow`` s,
below 100 kB; counted by CPU time, which a shared machine does not inflate, and by wall
time), the slowest input and the peak memory of the process (ru_maxrss). The issue's
bar: 0 crashes, no input over 2 s below 100 kB, peak memory under 500 MB.

The same generators back the suite's small-budget fuzz tests (tests/spec/test_fuzz.py), which
count examples, never time. Timing here is wall clock on whatever machine runs it: name the
machine and its load with the numbers.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import random
import resource
import sys
import tempfile
import time
import traceback
from collections import Counter
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import yaml  # noqa: E402

from gocmpc.errors import SpecError  # noqa: E402
from gocmpc.importers.rekep import import_rekep  # noqa: E402
from gocmpc.ir.compile import compile_spec  # noqa: E402
from gocmpc.spec.loader import parse_spec_text  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
SPECS = sorted((ROOT / "specs").glob("*.yaml")) + sorted((ROOT / "specs").glob("*.goc")) \
    + sorted((ROOT / "tests" / "spec" / "fixtures").glob("*.*[lc]"))
REKEP = ROOT / "tests" / "importers" / "programs" / "stacking"

#: tokens a mutation inserts: YAML anchors and aliases, non-finite and huge numbers, deep
#: brackets, unary minus runs, line separators lark and PyYAML disagree on, quotes, keywords
HOSTILE = [
    "&a ", "*a", "&b [*a, *a, *a, *a, *a, *a, *a, *a]", ".nan", ".inf", "-.inf", "nan", "inf",
    "1e999", "9" * 400, "1" + "0" * 5000, "[" * 200, "]" * 200, "{" * 100, "-" * 300,
    "\f", "\v", "\r", "\x85", "\u2028", "\u2029", "\x00", "\ufeff", '"', "'", "\\", "#",
    ":", ": ", "- ", "?a", "?", "..", "0.3..0.45", "@", "!!python/object:os.system ''",
    "!!binary AAAA", "%YAML 1.1\n---\n", "---\n", "...\n", "task", "plan {", "stage s {",
    "agents", "grasp", "release", "after", "waypoint", "path", "norm(", "dot(", "cross(",
    "near(a.b, c.d, ", ")", "(", ",", "<=", "==", "<", "[0, 0, 0]", "-0.0", "1e-320",
    "\t", " " * 50, "\n" * 5, "é", "\U0001f916", "९", "true", "null", "~", "<<: *a",
]


@dataclass
class Outcome:
    kind: str  # accepted | rejected | crash
    seconds: float  # wall clock
    error: str | None = None
    cpu: float = 0.0  # CPU seconds of this process (what a busy shared machine does not inflate)


@dataclass
class Report:
    tried: int = 0
    accepted: int = 0
    rejected: int = 0
    crashes: int = 0
    slow: int = 0  # by CPU time
    slow_wall: int = 0  # by wall-clock time (inflated when the machine is shared)
    slowest: float = 0.0  # CPU s
    slowest_wall: float = 0.0
    slowest_input: str = ""
    by_generator: Counter = field(default_factory=Counter)
    crash_kinds: Counter = field(default_factory=Counter)

    def add(self, gen: str, text: str, out: Outcome, slow_limit: float) -> None:
        self.tried += 1
        self.by_generator[gen] += 1
        setattr(self, out.kind if out.kind != "crash" else "crashes",
                getattr(self, out.kind if out.kind != "crash" else "crashes") + 1)
        if out.kind == "crash":
            self.crash_kinds[out.error.splitlines()[-1][:120] if out.error else "?"] += 1
        small = len(text.encode("utf-8", "replace")) < 100_000
        if out.cpu > slow_limit and small:
            self.slow += 1
        if out.seconds > slow_limit and small:
            self.slow_wall += 1
        self.slowest_wall = max(self.slowest_wall, out.seconds)
        if out.cpu > self.slowest:
            self.slowest, self.slowest_input = out.cpu, f"{gen}: {text[:120]!r}"


# ---------------------------------------------------------------------- the oracle
def check_spec(text: str, syntax: str) -> Outcome:
    """Validate and compile ``text``; a SpecError is a rejection, anything else a crash."""
    start, cpu = time.perf_counter(), time.process_time()
    try:
        compile_spec(parse_spec_text(text, f"fuzz.{syntax}", syntax))
        kind, err = "accepted", None
    except SpecError as e:
        for d in e.diagnostics:  # every diagnostic must render (carets, long lines)
            d.render(e.sources.get(d.span.file) if d.span else None)
        kind, err = "rejected", None
    except Exception:  # noqa: BLE001 - this is what the fuzzer looks for
        kind, err = "crash", traceback.format_exc()
    return Outcome(kind, time.perf_counter() - start, err, time.process_time() - cpu)


def check_rekep(files: dict[str, str]) -> Outcome:
    """Import a ReKep directory made of ``files`` (never executed); SpecError = rejection."""
    start, cpu = time.perf_counter(), time.process_time()
    with tempfile.TemporaryDirectory(prefix="gocmpc-fuzz-") as d:
        for name, text in files.items():
            Path(d, name).write_text(text, encoding="utf-8", errors="surrogatepass")
        try:
            result = import_rekep(Path(d))
            compile_spec(result.spec)
            kind, err = "accepted", None
        except SpecError:
            kind, err = "rejected", None
        except Exception:  # noqa: BLE001
            kind, err = "crash", traceback.format_exc()
    return Outcome(kind, time.perf_counter() - start, err, time.process_time() - cpu)


# ---------------------------------------------------------------------- generators
def seeds() -> list[tuple[str, str]]:
    """(syntax, text) of every shipped spec."""
    return [("goc" if p.suffix == ".goc" else "yaml", p.read_text()) for p in SPECS]


def mutate(text: str, rng: random.Random, rounds: int | None = None) -> str:
    """A few random edits of ``text``: hostile tokens inserted, spans deleted, duplicated or
    repeated, characters flipped, lines shuffled."""
    for _ in range(rounds if rounds is not None else rng.randint(1, 4)):
        n = len(text)
        i = rng.randrange(n + 1)
        j = min(n, i + rng.randint(0, 40))
        op = rng.randrange(7)
        if op == 0:
            text = text[:i] + rng.choice(HOSTILE) + text[i:]
        elif op == 1:
            text = text[:i] + text[j:]
        elif op == 2:
            text = text[:i] + text[i:j] * rng.randint(2, 8) + text[i:]
        elif op == 3 and n:
            text = text[:i] + chr(rng.randrange(0x20, 0x7F)) + text[i + 1:]
        elif op == 4:
            lines = text.split("\n")
            a, b = rng.randrange(len(lines)), rng.randrange(len(lines))
            lines[a], lines[b] = lines[b], lines[a]
            text = "\n".join(lines)
        elif op == 5:
            k = rng.randrange(len(text.split("\n")))
            lines = text.split("\n")
            lines.insert(k, lines[rng.randrange(len(lines))])
            text = "\n".join(lines)
        else:
            text = text[:i] + rng.choice(HOSTILE) * rng.randint(2, 30) + text[i:]
    return text


_VALUES: list[object] = [None, True, 0, -1, 10**30, 1e308, float("nan"), float("inf"),
                         "", "?a", "red", "red.center", [], {}, [0, 0], [0.1, 0.2, 0.3],
                         "near(red.center, [0, 0, 0], 0.01)", {"kind": "ur5e"}, "x" * 300]


def mutate_yaml_structure(text: str, rng: random.Random) -> str:
    """Load a YAML spec, change its tree (replace, delete, duplicate, nest, alias), dump it.

    Nestings that PyYAML's recursive dumper cannot write (a few hundred levels: one
    session's 100k run died at input 88,000 with a RecursionError in ``safe_dump``, a
    generator bug, not a finding) are drawn again; the front end's own depth limits are
    fuzzed with deeper text by the byte-level mutations."""
    while True:
        try:
            return _mutated_tree(text, rng)
        except RecursionError:
            continue


def _mutated_tree(text: str, rng: random.Random) -> str:
    data = yaml.safe_load(text)
    for _ in range(rng.randint(1, 4)):
        node, key = _pick(data, rng)
        if node is None:
            break
        op = rng.randrange(5)
        if op == 0:
            node[key] = rng.choice(_VALUES)
        elif op == 1 and isinstance(node, dict):
            node.pop(key, None)
        elif op == 2:
            node[key] = [node[key]] * rng.randint(2, 5)
        elif op == 3:
            v = node[key]
            for _ in range(rng.randint(1, 80)):
                v = [v]
            node[key] = v
        else:
            node[key] = {"nested": node[key], "extra": rng.choice(_VALUES)}
    out = yaml.safe_dump(data, sort_keys=False, allow_unicode=True)
    if rng.random() < 0.2:  # an alias bomb beside the spec
        width, levels = rng.randint(2, 12), rng.randint(2, 9)
        bomb = ["b0: &b0 [" + ",".join(["x"] * width) + "]"]
        bomb += [f"b{i}: &b{i} [" + ",".join([f"*b{i - 1}"] * width) + "]"
                 for i in range(1, levels + 1)]
        out += "\n".join(bomb) + "\n"
    return out


def _pick(data: object, rng: random.Random) -> tuple[object, object]:
    """A random (container, key) inside ``data``."""
    node, key = None, None
    cur = data
    for _ in range(rng.randint(1, 6)):
        if isinstance(cur, dict) and cur:
            node, key = cur, rng.choice(list(cur))
        elif isinstance(cur, list) and cur:
            node, key = cur, rng.randrange(len(cur))
        else:
            break
        cur = node[key]
    return node, key


def rekep_programs(rng: random.Random) -> dict[str, str]:
    """A ReKep directory: the stacking program with one file mutated (hostile Python)."""
    files = {p.name: p.read_text() for p in REKEP.iterdir() if p.is_file()}
    name = rng.choice(sorted(n for n in files if n.endswith(".txt")))
    hostile_py = ["__import__('os').system('true')", "eval('1')", "exec('x=1')",
                  "(lambda: 1)()", "open('/etc/passwd')", "x" + " + x" * 200,
                  "keypoints[" + "9" * 40 + "]", "np.linalg.norm(" * 60 + "1" + ")" * 60]
    text = files[name]
    if rng.random() < 0.5:
        lines = text.split("\n")
        k = rng.randrange(len(lines))
        indent = "    " if lines[k].startswith("    ") else ""
        lines.insert(k, indent + "x = " + rng.choice(hostile_py))
        text = "\n".join(lines)
    else:
        text = mutate(text, rng)
    files[name] = text
    return files


def grammar_strategies() -> dict[str, object]:
    """Hypothesis strategies for random walks over grammars/goc.lark and expr.lark
    (``hypothesis.extra.lark.from_lark``): the .goc grammar as is, the .goc grammar with
    short ASCII names and numbers (many more walks reach the validator and compiler), and
    relations of the expression grammar placed in a YAML spec. Each yields (syntax, text)."""
    from hypothesis import strategies as st
    from hypothesis.extra.lark import from_lark

    from gocmpc.spec import dsl, expr

    base = (ROOT / "specs" / "block_stacking.yaml").read_text()
    slot = "near(red.center, blue.center + [0, 0, 0.05], 0.015)"
    name = st.from_regex(r"[A-Za-z_][A-Za-z0-9_]{0,6}", fullmatch=True)
    num = st.from_regex(r"(\d{1,4}\.\d{0,3}|\.\d{1,3}|\d{1,4})([eE][-+]?\d{1,3})?",
                        fullmatch=True, alphabet="0123456789.eE+-")
    ws = st.sampled_from([" ", "\n", "\t", "\f", "\r\n", "  "])
    short = {"NAME": name, "expr__NUMBER": num, "NUM": num, "WS": ws,
             "SH_COMMENT": st.just("# c\n")}
    return {
        "goc": from_lark(dsl._parser()).map(lambda t: ("goc", t)),
        "goc_ascii": from_lark(dsl._parser(), explicit=short).map(lambda t: ("goc", t)),
        "expr": from_lark(expr._parser(), start="relation").map(
            lambda r: ("yaml", base.replace(slot, json.dumps(r), 1))),
    }


def _appender(out: list) -> Callable[[tuple[str, str]], None]:
    def keep(item: tuple[str, str]) -> None:
        out.append(item)
    return keep


def grammar_texts(n: int, seed: int) -> Iterator[tuple[str, str]]:
    """``n`` (syntax, text) grammar walks: mostly .goc walks; hypothesis draws expression
    walks about 20x slower, so they get a small share (at most 100)."""
    import hypothesis
    from hypothesis import HealthCheck, Phase, given, settings

    strategies = grammar_strategies()
    n_expr = min(100, n // 20)
    n_plain = (n - n_expr) // 3
    plan = [("expr", n_expr), ("goc", n_plain), ("goc_ascii", n - n_expr - n_plain)]
    for key, count in plan:
        if count <= 0:
            continue
        out: list[tuple[str, str]] = []

        collect = settings(max_examples=count, database=None, deadline=None,
                           phases=[Phase.generate], suppress_health_check=list(HealthCheck))(
            given(strategies[key])(_appender(out)))
        hypothesis.seed(seed)(collect)()
        yield from out[:count]


# ---------------------------------------------------------------------- the run
#: inputs of each generator in every round of 1,000 (the generators take turns, so a run cut
#: short by --max-seconds still covers them all in these proportions)
ROUND = {"grammar": 100, "mutation": 600, "yaml_structure": 270, "rekep": 30}


def run(inputs: int, seed: int, slow_limit: float, crash_dir: Path | None,
        progress: Callable[[Report], None] | None = None,
        max_seconds: float | None = None, round_size: int = 1000) -> Report:
    """Try ``inputs`` inputs (or as many as fit in ``max_seconds``), in rounds of
    ``round_size`` split as :data:`ROUND` (smaller when ``inputs`` is smaller)."""
    rng = random.Random(seed)
    report = Report()
    corpus = seeds()
    yaml_corpus = [t for s, t in corpus if s == "yaml"]
    start = time.monotonic()
    size = min(round_size, sum(ROUND.values()))
    scale = min(size, inputs) / sum(ROUND.values())

    def record(gen: str, text: str, out: Outcome) -> None:
        report.add(gen, text, out, slow_limit)
        if out.kind == "crash" and crash_dir is not None:
            crash_dir.mkdir(parents=True, exist_ok=True)
            (crash_dir / f"{gen}-{report.crashes:04d}.txt").write_text(
                text + "\n\n# ---- traceback\n" + (out.error or ""), errors="replace")

    n_round = 0
    while report.tried < inputs:
        if max_seconds is not None and time.monotonic() - start > max_seconds:
            break
        left = inputs - report.tried
        counts = {k: max(1, int(v * scale)) for k, v in ROUND.items()}
        counts["mutation"] += max(0, min(left, size) - sum(counts.values())) if left < size \
            else 0
        for syntax, text in grammar_texts(min(counts["grammar"], left), seed + n_round):
            record("grammar", text, check_spec(text, syntax))
        for _ in range(min(counts["mutation"], inputs - report.tried)):
            syntax, text = rng.choice(corpus)
            text = mutate(text, rng)
            record("mutation", text, check_spec(text, syntax))
        for _ in range(min(counts["yaml_structure"], inputs - report.tried)):
            text = mutate_yaml_structure(rng.choice(yaml_corpus), rng)
            record("yaml_structure", text, check_spec(text, "yaml"))
        for _ in range(min(counts["rekep"], inputs - report.tried)):
            files = rekep_programs(rng)
            record("rekep", "\n".join(files.values()), check_rekep(files))
        n_round += 1
        if progress is not None:
            progress(report)
    return report


def peak_memory_mb() -> float:
    """Peak resident memory of this process (MB): ru_maxrss is in kB on Linux."""
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--inputs", type=int, default=10_000)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--slow", type=float, default=2.0, help="seconds that make an input slow")
    ap.add_argument("--max-seconds", type=float, default=None,
                    help="stop after this many seconds (the report says how many were tried)")
    ap.add_argument("--round", type=int, default=1000, help="inputs per round (report after each)")
    ap.add_argument("--crash-dir", type=Path, default=Path("fuzz-crashes"))
    ap.add_argument("--json", type=Path, default=None,
                    help="write the report here, after every round and at the end")
    args = ap.parse_args(argv)
    start = time.time()
    load0 = os.getloadavg()

    def summary(r: Report) -> dict:
        return {
            "inputs_tried": r.tried, "inputs_asked": args.inputs, "accepted": r.accepted,
            "rejected": r.rejected, "crashes": r.crashes, "slow_inputs_cpu": r.slow,
            "slow_inputs_wall": r.slow_wall, "slow_limit_s": args.slow,
            "slowest_cpu_s": round(r.slowest, 3), "slowest_wall_s": round(r.slowest_wall, 3),
            "slowest_input": r.slowest_input, "peak_memory_mb": round(peak_memory_mb(), 1),
            "by_generator": dict(r.by_generator), "crash_kinds": dict(r.crash_kinds),
            "seconds": round(time.time() - start, 1), "seed": args.seed,
            "machine": f"{platform.machine()}, {os.cpu_count()} cores, Python "
                       f"{platform.python_version()}, nice {os.nice(0)}",
            "load_average_start": [round(x, 2) for x in load0],
            "load_average_now": [round(x, 2) for x in os.getloadavg()],
        }

    def progress(r: Report) -> None:
        print(f"  {r.tried:>7} tried, {r.rejected} rejected, {r.crashes} crashes, "
              f"{r.slow} slow (CPU), {r.slow_wall} slow (wall), {time.time() - start:.0f} s, "
              f"load {os.getloadavg()[0]:.1f}",
              file=sys.stderr, flush=True)
        if args.json is not None:
            args.json.write_text(json.dumps(summary(r), indent=2) + "\n")

    report = run(args.inputs, args.seed, args.slow, args.crash_dir, progress, args.max_seconds,
                 args.round)
    result = summary(report)
    print(json.dumps(result, indent=2))
    if args.json is not None:
        args.json.write_text(json.dumps(result, indent=2) + "\n")
    return 1 if report.crashes else 0


if __name__ == "__main__":
    sys.exit(main())
