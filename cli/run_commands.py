"""``gocmpc run`` (one episode with a log) and ``gocmpc bench`` (seeds x planners x specs)."""

from __future__ import annotations

import contextlib
import json
import os
import time
from pathlib import Path
from typing import Annotated

import typer
from rich.markup import escape
from rich.table import Table

from gocmpc.backends import registry
from gocmpc.backends.registry import BackendOptions
from gocmpc.errors import GocmpcError
from gocmpc.ir.compile import compile_spec
from gocmpc.mpc.events import PRINTED
from gocmpc.mpc.runner import (
    CLOCK_ENV,
    EpisodeResult,
    clock_and_planners,
    record,
    run_episode,
    wall_record,
)
from gocmpc.mpc.runner import joint_states as joints_of
from gocmpc.mpc.stop import StopRequest, stop_on_sigint
from gocmpc.problem.feasibility import check_feasibility
from gocmpc.viz.report import ReportError, save_frames, write_report

from .common import (
    CliError,
    Debug,
    ExitCode,
    check_output_dir,
    check_output_file,
    check_planner,
    check_seed,
    check_time_limit,
    check_world,
    console,
    handle_errors,
    load_goc,
    parse_seeds,
    print_findings,
    write_output,
)
from .sweep_commands import Address, Executor, JsonOut, Workers, emit_records, execute
from .tables import print_collisions, print_failures, results_table
from .viz_commands import Rerun, RerunSave, log_rerun, open_rerun

FRAME_PERIOD = 0.1  # simulated seconds between recorded frames
#: how this command spells each backend option (a field of BackendOptions); worlds say which
#: options they take (gocmpc.backends.registry), so no world is named here
OPTION_FLAGS = {"gui": "--gui", "camera": "--camera", "agent_collisions": "--no-collisions",
                "robots": "--robots", "dry_run": "--dry-run"}


def _check_options(world: str, options: BackendOptions) -> None:
    """A usage error for an option ``world`` would ignore, or one it needs and lacks."""
    kind = registry.get(world)
    if bad := kind.unsupported(options):
        flags = [OPTION_FLAGS[b] for b in bad]
        where = [w for w in registry.names() if any(b in registry.get(w).options for b in bad)]
        raise CliError(f"{' and '.join(flags)} {'is' if len(flags) == 1 else 'are'} for "
                       f"--world {', '.join(where)}", code=ExitCode.USAGE)
    if lacking := kind.missing(options):
        raise CliError(f"--world {world} needs {' and '.join(OPTION_FLAGS[n] for n in lacking)}",
                       hint="e.g. --robots robots/lab.yaml; see docs/real-robot.md"
                       if "robots" in lacking else None, code=ExitCode.USAGE)


def _seeds(text: str) -> list[int]:
    return parse_seeds(text)


def _summary_table(results: list[EpisodeResult]) -> Table:
    return results_table([r.summary() for r in results])


class _EventPrinter:
    """The plain run output's event lines: one per event, except that an event that comes
    back within ``window`` s of its last occurrence (a transiently infeasible waypoint
    problem says so every cycle or two) is printed once, and one line says how often it
    came back once it has stayed away for ``window`` s (or the run is over)."""

    def __init__(self, console, window: float = 1.0):
        self.console, self.window = console, window
        self.streaks: dict[tuple, list] = {}  # event -> [first time, last time, repeats]

    def cycle(self, now: float | None, events) -> None:
        """The events of the cycle at ``now`` (None: the run is over)."""
        for key, (first, last, repeats) in list(self.streaks.items()):
            if now is not None and now - last <= self.window:
                continue
            del self.streaks[key]
            if repeats:
                stamp = last if now is None else now
                self.console.print(f"[dim]{stamp:7.2f}s[/] {'':<14} (the {key[0]} of "
                                   f"{first:.2f} s came back {repeats} times, until "
                                   f"{last:.2f} s)")
        for e in events:
            if e.kind not in PRINTED:
                continue
            key = (e.kind, e.node, e.agent, e.detail)
            streak = self.streaks.get(key)
            if streak is not None:
                streak[1], streak[2] = now, streak[2] + 1
                continue
            self.streaks[key] = [now, now, 0]
            self.console.print(f"[dim]{now:7.2f}s[/] {e.kind:<14} "
                               f"{e.node or ''} {e.agent or ''} {e.detail}")


def _clock(clock: str | None, realtime: bool, planners: str | None) -> tuple[str, str]:
    """The runner's clock and planner mode from the CLI options (usage errors named)."""
    source = "--clock"
    # a real arm is on the honest clock whatever the environment's default says
    if clock is None and not realtime and os.environ.get(CLOCK_ENV):
        clock, source = os.environ[CLOCK_ENV], f"${CLOCK_ENV}"
    clock = clock or "honest"
    if clock not in ("honest", "frozen"):
        raise CliError(f"unknown clock '{clock}' (from {source})", hint="honest or frozen",
                       code=ExitCode.USAGE)
    if realtime and clock == "frozen":
        raise CliError("--realtime runs the world in wall-clock time; it cannot be frozen",
                       code=ExitCode.USAGE)
    try:
        return clock_and_planners("realtime" if realtime else clock, planners)
    except GocmpcError as e:
        raise CliError(str(e), code=ExitCode.USAGE) from None


CLOCK_HELP = ("honest (default): the world runs on while the controller computes, as a real "
              "cell does; frozen: the world waits for every cycle, so a seed gives the same "
              "run on any machine (debugging, the old tables). Default from $GOCMPC_CLOCK.")
REALTIME_HELP = "Run the world in wall-clock time (what the UR5e backend always does)."
PLANNERS_HELP = ("process (default) or thread: the planners beside the tracker; sync: inside "
                 "each cycle, deterministic (the default with --clock frozen).")


def _collision_lines(r: EpisodeResult) -> list[str]:
    """Which bodies the run's deepest contact and closest approach were between."""
    c = r.collisions
    if c is None:
        return []
    out = []
    if c.deepest is not None:
        out.append(f"deepest unplanned contact: {c.deepest}, {c.max_penetration * 1e3:.1f} mm "
                   f"({c.contacts} cycles with contact)")
    if c.closest is not None:
        out.append(f"closest approach between agents: {c.closest}, "
                   f"{c.min_clearance * 1e3:.1f} mm")
    return out


def _pour_lines(r: EpisodeResult) -> list[str]:
    """How many of a liquid's particles ended in the target cup, success or not."""
    p = r.poured
    if p is None:
        return []
    share = p["inside"] / p["total"] if p["total"] else 0.0
    need = f"; the pour needs {p['needed']:.0%}" if p.get("needed") is not None else ""
    return [f"poured: {p['inside']}/{p['total']} particles ({share:.0%}) in {p['target']}{need}"]


@handle_errors
def run(
    spec: Annotated[Path, typer.Argument(help="Task spec (.yaml or .goc).")],
    world: Annotated[str, typer.Option("--world", "--backend",
                                       help=", ".join(registry.names()) + ".")] = "pybullet",
    planner: Annotated[str | None, typer.Option(help="goc or sequence (default: spec's).")]
    = None,
    robots: Annotated[Path | None, typer.Option(
        help="Lab file for --backend ur5e (GOCMPC_FAKE_RTDE=1: fake arms).")] = None,
    dry_run: Annotated[bool, typer.Option(
        help="ur5e: connect, read, plan and log the commands; move nothing.")] = False,
    seed: Annotated[int, typer.Option(help="Scene seed.")] = 0,
    time_limit: Annotated[float | None, typer.Option(help="Simulated seconds.")] = None,
    clock: Annotated[str | None, typer.Option(help=CLOCK_HELP)] = None,
    realtime: Annotated[bool, typer.Option(help=REALTIME_HELP)] = False,
    planners: Annotated[str | None, typer.Option(help=PLANNERS_HELP)] = None,
    out: Annotated[Path | None, typer.Option(help="Run directory.")] = None,
    gui: Annotated[bool, typer.Option(help="Show the PyBullet window.")] = False,
    camera: Annotated[bool, typer.Option(help="Keypoints from the simulated camera.")] = False,
    record_video: Annotated[Path | None, typer.Option(
        "--record", help="PyBullet: save frames as a video (.mp4, or a GIF without ffmpeg); "
                         "a relative path goes into the run directory.")] = None,
    quiet: Annotated[bool, typer.Option(help="Only the exit code.")] = False,
    as_json: Annotated[bool, typer.Option("--json", help="Print the summary as JSON.")] = False,
    rerun: Rerun = False,
    rerun_save: RerunSave = None,
    no_collisions: Annotated[bool, typer.Option(
        "--no-collisions", help="PyBullet, for debugging: agents pass through other agents "
                                "and what they hold.")] = False,
    debug: Debug = False,
) -> None:
    """Run a task to completion and write a run directory (log.jsonl, summary.json)."""
    check_world(world, registry.names(), "--world")
    options = BackendOptions(seed=seed, gui=gui, camera=camera, agent_collisions=not no_collisions,
                             robots=robots, dry_run=dry_run)
    hardware = registry.get(world).hardware
    check_planner(planner)
    check_seed(seed)
    check_time_limit(time_limit)
    if out is not None:
        check_output_dir(out)
    if record_video is not None and record_video.is_absolute():
        check_output_file(record_video)
    _, goc = load_goc(spec)
    clock, planners = _clock(clock, realtime or hardware, planners)
    # before the first cycle: what cannot hold (a static finding also ends the run at once)
    findings = check_feasibility(goc, goc.sample_scene(seed))
    if findings and not as_json:
        print_findings(findings, spec, warning=True)
    _check_options(world, options)
    backend = registry.create(world, options)
    if record_video is not None and not hasattr(backend, "render_frame"):
        raise CliError("--record needs a simulator that renders", hint="--world " + ", ".join(
            w for w in registry.names() if registry.get(w).renders),
                       code=ExitCode.USAGE)
    run_dir = out or Path("runs") / f"{goc.name}-{time.strftime('%Y%m%d-%H%M%S')}"
    viewer = open_rerun(goc, rerun, rerun_save, camera, run_dir.name)  # fails before any file
    run_dir.mkdir(parents=True, exist_ok=True)
    (run_dir / f"spec{spec.suffix}").write_text(spec.read_text())
    frames: list = []
    frame_every = max(1, round(FRAME_PERIOD / goc.settings.dt))
    live = None
    if not quiet and not as_json and console.is_terminal:
        from rich.live import Live

        from .live_view import LiveView

        view = LiveView(goc, world)
        live = Live(view, console=console, refresh_per_second=8)
    # log.jsonl: what the seed determines (the same bytes in every run of it); timing.jsonl:
    # the wall-clock side of each cycle
    with (run_dir / "log.jsonl").open("w") as log, (run_dir / "timing.jsonl").open("w") as wall, \
            live or contextlib.nullcontext():
        cycles = [0]
        printer = _EventPrinter(console)

        def on_cycle(obs, result) -> None:
            cycles[0] += 1
            rec = record(obs, result, joints_of(backend, obs))
            timing = wall_record(obs, result)
            log.write(json.dumps(rec) + "\n")
            wall.write(json.dumps(timing) + "\n")
            log.flush()  # a crash loses nothing
            wall.flush()
            log_rerun(viewer, backend, obs, rec | timing)
            if record_video is not None and cycles[0] % frame_every == 1 % frame_every:
                frames.append(backend.render_frame())
            if live is not None:
                view.update(obs, result)
            elif not quiet and not as_json:
                printer.cycle(obs.time, result.events)

        stop = StopRequest()
        guard = contextlib.nullcontext()
        if hardware:
            from .robot_run import robot_session

            guard = robot_session(backend, run_dir, {"spec": goc.name, "world": world,
                                                     "seed": seed, "dry_run": dry_run}, cycles,
                                  stop)
        with guard, stop_on_sigint(stop):
            try:
                result = run_episode(goc, backend, seed=seed, planner=planner,
                                     time_limit=time_limit, on_cycle=on_cycle, clock=clock,
                                     planners=planners, stop=stop)
            finally:
                saved = viewer.close(ok=True) if viewer is not None else None
                printer.cycle(None, [])
    if viewer is not None and viewer.failed and not quiet:
        console.print(f"[yellow]rerun logging stopped during the run:[/] {viewer.failed}")
    if saved is not None and not quiet and not as_json:
        console.print(f"rerun recording: {saved}")
    # a stop can land between a cycle's bookkeeping and its log line: the log is the count
    summary = result.summary() | ({"dry_run": True} if dry_run else {}) | \
        ({"cycles": cycles[0]} if result.stopped else {})
    if hardware:
        from .robot_run import stream_summary

        summary |= stream_summary(backend)
    write_output(run_dir / "summary.json", json.dumps(summary, indent=2) + "\n")
    if result.stopped:
        what = "every arm was stopped" if hardware else "the run was stopped"
        raise CliError(f"{result.reason}: {what}", hint=f"run log: {run_dir / 'log.jsonl'}",
                       code=ExitCode.FAILURE)
    _run_outputs(run_dir, frames, record_video, frame_every * goc.settings.dt,
                 quiet or as_json)
    if as_json:
        console.print_json(json.dumps(summary))
    elif not quiet:
        console.print(_summary_table([result]))
        for line in _collision_lines(result) + _pour_lines(result):
            console.print(line)
        console.print(f"run directory: {run_dir}")
    if dry_run and not result.success:  # nothing moved, so the task cannot progress
        if not quiet:
            console.print(f"dry run: nothing was moved; {result.reason}")
        return
    if not result.success:
        if not quiet:
            # the reason quotes relations ("[0, 0, 0.05]"): never read as markup
            console.print(f"[red]task failed:[/] {escape(result.reason)}")
        raise typer.Exit(int(ExitCode.FAILURE))


def _run_outputs(run_dir: Path, frames: list, video: Path | None, frame_period: float,
                 silent: bool) -> None:
    """Plots from the log and the recorded video; a failure here is reported, not fatal."""
    written = []
    try:
        written += write_report(run_dir / "log.jsonl", run_dir)
        if video is not None and frames:
            target = video if video.is_absolute() else run_dir / video
            written.append(save_frames(frames, target, fps=1.0 / frame_period))
            if written[-1] != target and not silent:
                console.print(f"[yellow]no video encoder: saved {written[-1]} instead[/]")
    except ReportError as e:
        if not silent:
            console.print(f"[yellow]run outputs incomplete:[/] {e}")
    if not silent and written:
        console.print("plots: " + ", ".join(p.name for p in written))


@handle_errors
def bench(
    specs: Annotated[list[str], typer.Argument(
        help="Spec files, or a family name (stacking) with --set.")],
    planner: Annotated[list[str], typer.Option(help="goc and/or sequence.")] = None,
    world: Annotated[str, typer.Option(
        help=" or ".join(registry.names(hardware=False)) + ".")] = "kinematic",
    seeds: Annotated[str, typer.Option(help="e.g. 0-9.")] = "0-9",
    set_: Annotated[list[str], typer.Option("--set", help="family parameter k=v.")] = None,
    time_limit: Annotated[float | None, typer.Option(help="Simulated seconds.")] = None,
    executor: Executor = "serial",
    address: Address = None,
    workers: Workers = None,
    json_out: JsonOut = None,
    quiet: Annotated[bool, typer.Option(help="No progress bar.")] = False,
    no_collisions: Annotated[bool, typer.Option(
        "--no-collisions", help="PyBullet, for debugging: agents pass through other agents "
                                "and what they hold.")] = False,
    clock: Annotated[str | None, typer.Option(help=CLOCK_HELP)] = None,
    planners_mode: Annotated[str | None, typer.Option("--planners", help=PLANNERS_HELP)] = None,
    debug: Debug = False,
) -> None:
    """Benchmark specs over seeds and planners; prints the paper's columns."""
    from gocmpc.sweep.trial import Trial, family_label

    clock, mode = _clock(clock, False, planners_mode)

    planners = [check_planner(p) for p in planner or ["goc"]]
    check_world(world, registry.names(hardware=False))
    seed_list = parse_seeds(seeds)
    check_time_limit(time_limit)
    if json_out is not None and str(json_out) != "-":  # '-': the records go to stdout
        check_output_file(json_out)
    params = {}
    for item in set_ or []:
        k, sep, v = item.partition("=")
        if not sep or not v.strip().isdigit():
            raise CliError(f"bad --set '{item}'", hint="e.g. --set blocks=11",
                           code=ExitCode.USAGE)
        params[k.strip()] = int(v)
    sources = []  # (label, source, text, family params)
    for s in specs:
        path = Path(s)
        if path.exists():
            goc = load_goc(path)[1]
            sources.append((goc.name, str(path), path.read_text(), {}))
        else:
            from gocmpc.spec.families import family_spec

            try:
                compile_spec(family_spec(s, params))
            except (KeyError, ValueError, GocmpcError) as e:
                raise CliError(f"'{s}' is neither a spec file nor a family: {e}") from None
            sources.append((family_label(s, params), s, None, dict(params)))
    # before any run, not at the first
    _check_options(world, BackendOptions(agent_collisions=not no_collisions))
    trials = [Trial(i, label, source, p, world, seed, text, fam, {}, time_limit,
                    collisions=not no_collisions, clock=clock, planners=mode)
              for i, (label, source, text, fam, p, seed) in enumerate(
                  (*src, p, seed) for src in sources for p in planners
                  for seed in seed_list)]
    records = execute(trials, executor, address, workers, not quiet)
    if emit_records(records, json_out):
        return
    console.print(results_table(records))
    print_failures(records)
    print_collisions(records)


def register(app: typer.Typer) -> None:
    app.command("run")(run)
    app.command("bench")(bench)
