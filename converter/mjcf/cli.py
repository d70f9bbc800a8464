"""``frankmj export-mjcf``: write a model folder for the template (or, later, a registered subject)."""

from __future__ import annotations

import argparse

from converter.errors import InputError


def cmd_export(args: argparse.Namespace) -> int:
    import mujoco

    from converter.mjcf.export import load_model, write_model_folder
    from converter.template import build_template

    if args.subject:
        raise InputError("--subject needs a registered subject folder; subject registration is not available yet")
    folder = write_model_folder(build_template(args.template), args.out)
    m = load_model(folder)
    plain = mujoco.MjModel.from_xml_path(str(folder / "model.xml"))
    print(f"wrote {folder}: nq {m.nq}, nv {m.nv}, nu {m.nu}, {m.ntendon} tendons, {m.nflex} flex "
          f"(reloaded from model.xml: nq {plain.nq}, nv {plain.nv}, nu {plain.nu})")
    return 0


def add_commands(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("export-mjcf", help="write a MuJoCo model folder (model.xml, scene.xml, assets, model.json)")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--template", default="frank", help="template preset: frank, jaw_hyoid_tongue, jaw_hyoid (default frank)")
    g.add_argument("--subject", help="a subject folder (not available yet)")
    p.add_argument("--out", required=True, help="output folder (replaced atomically)")
    p.set_defaults(func=cmd_export)
