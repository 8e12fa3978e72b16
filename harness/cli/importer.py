"""``harness import``: a Mitsuba 3 XML scene file -> a harness scene folder (``DIR/scene.toml``)."""

from __future__ import annotations

from pathlib import Path

from harness.cli.common import shown_path, write_out
from harness.errors import InputError
from harness.exit_codes import EXIT_PASS


def add_parsers(sub) -> None:
    p = sub.add_parser("import", help="read a Mitsuba 3 XML scene into a harness scene folder (DIR/scene.toml); "
                                      "what the harness cannot represent is refused (exit 2), nothing written")
    p.add_argument("source", type=Path, metavar="SCENE.xml")
    p.add_argument("-o", "--output", type=Path, required=True, metavar="DIR",
                   help="the scene folder to write DIR/scene.toml into (the scene's name is DIR's name)")
    p.add_argument("-D", dest="defines", action="append", default=[], metavar="NAME=VALUE",
                   help="set the file's parameter $NAME, overriding its <default> (as `mitsuba -D`); repeatable")


def defines_of(texts: list[str]) -> dict[str, str]:
    """``-D NAME=VALUE`` options as a dict (the last of one name wins, as in Mitsuba)."""
    defines = {}
    for text in texts:
        name, sep, value = text.partition("=")
        if not sep or not name.strip():
            raise InputError(f"-D: expected NAME=VALUE, got {text!r}")
        defines[name.strip()] = value
    return defines


def cmd_import(args) -> int:
    from harness.outputs import check_output_file
    from harness.reference.xml_import import import_xml
    from harness.scene_folder import SCENE_FILE

    defines = defines_of(args.defines)
    target = args.output / SCENE_FILE
    check_output_file(target, "-o")  # before Mitsuba is loaded: nothing to do where nothing can be written
    scene, text = import_xml(args.source, args.output, defines)
    write_out(target, text, "-o")
    lights = ", ".join(sorted({light.type for light in scene.lights})) or "no lights"
    print(f"{scene.name}: wrote {target} from {args.source}: {len(scene.spheres)} spheres, "
          f"{len(scene.materials)} materials, {lights}")
    print(f"{scene.name}: next, `harness reference {scene.name} --scenes {shown_path(args.output.parent)}` "
          "renders its reference")
    return EXIT_PASS


COMMANDS = {"import": cmd_import}
