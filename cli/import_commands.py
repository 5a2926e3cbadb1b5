"""``gocmpc import rekep DIR``: translate a ReKep constraint program into a spec file.

The program is parsed, never run (:mod:`gocmpc.importers.rekep`). The emitted spec is
compiled before it is written, so a written file is always a valid spec; it is written
atomically in the canonical form ``gocmpc fmt`` produces.
"""

from __future__ import annotations

from enum import StrEnum
from pathlib import Path
from typing import Annotated

import typer
from rich.text import Text

from gocmpc.errors import SpecError
from gocmpc.importers.rekep import DEFAULT_CLEARANCE, DEFAULT_TOLERANCE, import_rekep
from gocmpc.ir.compile import compile_spec
from gocmpc.spec.format import to_goc, to_yaml

from .common import Debug, check_output_file, console, emit, err_console, handle_errors

import_app = typer.Typer(name="import", help="Translate other task formats into gocmpc specs.",
                         no_args_is_help=True)


class FormatChoice(StrEnum):
    yaml = "yaml"
    goc = "goc"


class RobotChoice(StrEnum):
    point = "point"
    ur5e = "ur5e"


class DofChoice(StrEnum):
    xyz = "xyz"
    xyz_yaw = "xyz_yaw"
    xyz_tilt = "xyz_tilt"
    pose = "pose"


@import_app.command("rekep")
@handle_errors
def rekep(
    directory: Annotated[Path, typer.Argument(
        metavar="DIR", help="A ReKep task directory (metadata.json, stageN_*_constraints.txt).",
        file_okay=False)],
    output: Annotated[Path | None, typer.Option(
        "--output", "-o", help="Write the spec here (atomically) instead of to stdout.",
        dir_okay=False)] = None,
    agents: Annotated[int, typer.Option(
        "--agents", min=1, help="How many arms to declare; independent chains of stages run "
                                "in parallel when there are several.")] = 1,
    robot: Annotated[RobotChoice, typer.Option("--robot", help="Kind of arm.")] =
    RobotChoice.point,
    syntax: Annotated[FormatChoice | None, typer.Option(
        "--format", help="Spec syntax (default: from the --output suffix, else yaml).")] = None,
    scene: Annotated[Path | None, typer.Option(
        "--scene", help="YAML with `objects:` replacing generated keypoint objects; a keypoint "
                        "named kp<i> is ReKep keypoint i.", dir_okay=False)] = None,
    dof: Annotated[DofChoice | None, typer.Option(
        "--dof", help="End-effector freedom (default: the rotation the held objects need: "
                      "xyz, xyz_tilt or pose).")] = None,
    tolerance: Annotated[float, typer.Option(
        "--tolerance", min=0.0, help="A cost c becomes the relation `c <= tolerance`.")] =
    DEFAULT_TOLERANCE,
    clearance: Annotated[float, typer.Option(
        "--clearance", min=0.0, help="Add approach, hover and retreat stages this high (m) "
                                     "above each grasp and release; 0: none.")] =
    DEFAULT_CLEARANCE,
    task: Annotated[str | None, typer.Option("--task", help="Task name.")] = None,
    objects: Annotated[list[str] | None, typer.Option(
        "--object", metavar="NAME=I,J", help="Keypoints I, J, ... are one rigid object NAME "
                                             "(repeatable); wins over the inferred groups.")]
    = None,
    literal_norms: Annotated[bool, typer.Option(
        "--literal-norms", help="Write norm costs as `norm(v) <= T` instead of the smooth "
                                "squared form `dot(v, v) / 2T <= T / 2`.")] = False,
    debug: Debug = False,
) -> None:
    """Translate a ReKep constraint program into a gocmpc spec (YAML or .goc)."""
    check_output_file(output)
    target = syntax.value if syntax is not None else (
        "goc" if output is not None and output.suffix.lower() == ".goc" else "yaml")
    result = import_rekep(directory, agents=agents, robot=robot.value, scene=scene,
                          dof=dof.value if dof is not None else None, task=task,
                          tolerance=tolerance, squared_norms=not literal_norms,
                          clearance=clearance, objects=tuple(objects or ()))
    try:
        compile_spec(result.spec)
    except SpecError as e:  # the importer's checks should make this unreachable
        raise SpecError(e.diagnostics, {**result.sources, **e.sources}) from None
    text = to_yaml(result.spec) if target == "yaml" else to_goc(result.spec)
    emit(text, output)
    for line in describe(result):
        err_console.print(Text(line), soft_wrap=True)
    for note in result.notes:
        err_console.print(Text("note: ", style="cyan") + Text(note), soft_wrap=True)
    if output is not None:
        chains = ", ".join("+".join(result.segments[i - 1].name for i in c)
                           for c in result.chains)
        console.print(Text(f"{output}: {result.spec.task}: {len(result.segments)} segment(s) "
                           f"in {len(result.chains)} chain(s) ({chains})"), soft_wrap=True)


def describe(result) -> list[str]:
    """What the importer inferred: objects of several keypoints, why, and the arms' dof."""
    lines = []
    names = {i: o.name for o in result.objects for i in o.keypoints}
    for g in result.groups:
        if len(g.keypoints) < 2 and not g.given:
            continue
        name = names.get(g.keypoints[0], g.name)
        how = "given by --object" if g.given else "inferred: " + "; ".join(g.reasons)
        lines.append(f"object {name} = keypoints {', '.join(map(str, g.keypoints))} ({how})")
    why = "; ".join(result.rotation.reasons) or "no constraint turns a held object"
    lines.append(f"dof {result.dof} ({'from --dof' if result.dof != result.rotation.dof else why})")
    return lines


def register(app: typer.Typer) -> None:
    """Add the ``import`` command group to the top-level app."""
    app.add_typer(import_app, name="import")
