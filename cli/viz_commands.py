"""``gocmpc replay RUN_DIR`` (a run in rerun's viewer) and ``gocmpc export RUN_DIR --mcap``,
plus the hooks ``gocmpc run --rerun / --rerun-save`` uses (:func:`open_rerun`)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from .common import CliError, Debug, ExitCode, console, handle_errors
from .tables import progress_bar

Rerun = Annotated[bool, typer.Option(
    "--rerun", help="Show the run in rerun's viewer (pip install 'gocmpc[viz]').")]
RerunSave = Annotated[Path | None, typer.Option(
    "--rerun-save", help="Write a rerun recording (.rrd); works headless.")]


def open_rerun(goc, spawn: bool, save: Path | None, camera: bool = False,
               name: str | None = None):
    """A :class:`gocmpc.viz.rerun_log.RerunLog`, or None when neither option is given."""
    if not spawn and save is None:
        return None
    if save is not None and save.suffix != ".rrd":
        raise CliError(f"--rerun-save '{save}': a rerun recording ends in .rrd",
                       code=ExitCode.USAGE)
    from gocmpc.viz.rerun_log import RerunLog

    return RerunLog(goc, spawn=spawn, save=save, camera=camera, recording_id=name)


def log_rerun(log, backend, obs, rec: dict) -> None:
    """One cycle to the viewer, with the camera's image when the backend has one."""
    if log is None:
        return
    from gocmpc.viz.rerun_log import camera_image

    log.log_record(rec, camera_image(backend, obs.keypoints))


@handle_errors
def replay(
    run_dir: Annotated[Path, typer.Argument(help="A run directory (runs/<task>-<time>).")],
    rerun: Rerun = False,
    rerun_save: RerunSave = None,
    quiet: Annotated[bool, typer.Option(help="No progress bar.")] = False,
    debug: Debug = False,
) -> None:
    """Replay a run directory's log in rerun's viewer, or into an .rrd file."""
    from gocmpc.viz.rerun_log import replay as replay_run
    from gocmpc.viz.rundir import load_run

    if not rerun and rerun_save is None:
        raise CliError("nothing to do", hint="--rerun (viewer) or --rerun-save FILE.rrd",
                       code=ExitCode.USAGE)
    if rerun_save is not None and rerun_save.suffix != ".rrd":
        raise CliError(f"--rerun-save '{rerun_save}': a rerun recording ends in .rrd",
                       code=ExitCode.USAGE)
    run = load_run(run_dir)
    with progress_bar(len(run.records), "replay", not quiet) as advance:
        saved = replay_run(run, spawn=rerun, save=rerun_save, on_record=advance)
    if saved is not None and not quiet:
        console.print(f"wrote {saved} ({len(run.records)} cycles)")


@handle_errors
def export(
    run_dir: Annotated[Path, typer.Argument(help="A run directory (runs/<task>-<time>).")],
    mcap: Annotated[Path, typer.Option(
        "--mcap", help="MCAP file to write (ROS 2 messages; opens in Foxglove, ros2 bag).")],
    quiet: Annotated[bool, typer.Option(help="No progress bar.")] = False,
    debug: Debug = False,
) -> None:
    """Export a run directory as MCAP with standard ROS 2 message types."""
    from gocmpc.viz.mcap_export import export_mcap
    from gocmpc.viz.rundir import load_run

    run = load_run(run_dir)
    with progress_bar(len(run.records), "export", not quiet) as advance:
        stats = export_mcap(run, mcap, on_record=advance)
    if not quiet:
        console.print(f"wrote {mcap}: {stats.messages} messages on {len(stats.topics)} topics")


def register(app: typer.Typer) -> None:
    app.command("replay")(replay)
    app.command("export")(export)
