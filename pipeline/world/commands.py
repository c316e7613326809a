"""``fgeqa scene list`` and ``fgeqa scene preview``: look at the scenes a spec or scene file builds.

SPEC is a dataset spec (its ``environments`` give the scene plans) or a user scene YAML file (it
has a top-level ``bodies`` list). ``--env NAME --seed N`` instead builds one procedural scene.
Heavy modules are imported inside the functions so ``fgeqa --help`` stays fast.
"""
from __future__ import annotations

import argparse
import sys


def register(subparsers) -> None:
    p = subparsers.add_parser("scene", help="list and preview the scenes of a spec or scene file",
                              description="Inspect the scenes a dataset spec or a user scene file builds.")
    sub = p.add_subparsers(dest="scene_command", metavar="SUBCOMMAND")

    src = argparse.ArgumentParser(add_help=False)
    src.add_argument("spec", nargs="?", metavar="SPEC",
                     help="dataset spec YAML, or a user scene YAML (one with a top-level 'bodies' list)")
    src.add_argument("--env", metavar="NAME", help="instead of SPEC: one procedural scene of this environment")
    src.add_argument("--seed", type=int, default=0, help="seed for --env (default 0)")
    src.add_argument("--targets", type=int, default=1, help="targets to place with --env (default 1)")

    ls = sub.add_parser("list", parents=[src], help="a table of scenes: id, environment, bodies, targets, mesh hash",
                        description="Build every scene SPEC plans and print one row per scene: id, environment, "
                                    "number of bodies, targets with their categories, and a prefix of the mesh hash "
                                    "(equal hashes mean identical geometry, colours and textures).")
    ls.set_defaults(func=cmd_list)

    pv = sub.add_parser("preview", parents=[src], help="write a PNG: top-down map beside rendered views",
                        description="Render one scene to a PNG: a top-down map (footprints by kind, targets, camera "
                                    "poses) beside views of the first target from four sides with each evidence "
                                    "part's pixels tinted and marked legible or not.")
    pv.add_argument("--scene", metavar="ID", help="scene id from 'fgeqa scene list' (default: the first)")
    pv.add_argument("--out", required=True, metavar="FILE.png", help="where to write the preview")
    pv.add_argument("--size", type=int, default=224, help="rendered view size in pixels (default 224)")
    pv.add_argument("--renderer", choices=("tiny", "egl"), default="tiny", help="renderer (default tiny)")
    pv.set_defaults(func=cmd_preview)

    p.set_defaults(func=lambda args: (p.print_help(), 1)[1])


def _plans(args):
    """(the scene plans named by SPEC or by --env/--seed, the spec they follow)."""
    from ..errors import UserError
    from ..spec import ScenePlan, Spec, SpecError, load_spec
    if args.env:
        if args.spec:
            raise UserError("give either SPEC or --env, not both")
        from .scene import ENVIRONMENTS
        if args.env not in ENVIRONMENTS:
            raise UserError(f"--env: unknown environment {args.env!r} (known: {', '.join(ENVIRONMENTS)})")
        return [ScenePlan(f"{args.env}-s{args.seed}", args.env, args.seed, args.targets)], Spec()
    if not args.spec:
        raise UserError("give a SPEC file or --env NAME")
    import yaml
    from pathlib import Path
    path = Path(args.spec)
    if not path.is_file():
        raise UserError(f"{path}: no such file")
    try:
        data = yaml.safe_load(path.read_text())
    except yaml.YAMLError as e:
        raise UserError(f"{path}: not valid YAML ({str(e).splitlines()[0]})") from None
    from .user_scene import looks_like_scene_file
    if looks_like_scene_file(data):
        sid = str(data.get("id") or path.stem)
        return [ScenePlan(sid, str(data.get("environment", "user")), 0, len(data.get("targets") or []), str(path))], Spec()
    try:
        spec = load_spec(path)
    except SpecError as e:
        raise UserError(str(e)) from None
    return spec.scene_plans(), spec


def _build(plan, spec):
    from ..errors import UserError
    from . import build_scene
    from .user_scene import SceneFileError
    try:
        return build_scene(plan, spec)
    except SceneFileError as e:
        raise UserError(str(e)) from None
    except ModuleNotFoundError as e:
        if e.name and e.name.endswith("environments"):
            raise UserError(f"scene {plan.id}: the procedural environments (pipeline.world.environments) "
                            "are not in this checkout") from None
        raise


def cmd_list(args) -> int:
    from tqdm import tqdm
    plans, spec = _plans(args)
    rows = []
    for plan in tqdm(plans, desc="building scenes", unit="scene", disable=len(plans) < 3, file=sys.stderr):
        s = _build(plan, spec)
        # target ids often repeat the scene id ("beach-000/t0"): show the short form
        targets = ", ".join(f"{t.id.split('/', 1)[1] if t.id.startswith(s.id + '/') else t.id}:{t.category}"
                            for t in s.targets) or "-"
        rows.append((s.id, s.environment, str(len(s.bodies)), targets, s.mesh_hash()[:12]))
    head = ("scene", "environment", "bodies", "targets", "mesh hash")
    widths = [max(len(r[i]) for r in rows + [head]) for i in range(len(head))]
    fmt = "  ".join(f"{{:<{w}}}" for w in widths)
    print(fmt.format(*head))
    print(fmt.format(*("-" * w for w in widths)))
    for r in rows:
        print(fmt.format(*r))
    return 0


def cmd_preview(args) -> int:
    from ..errors import UserError
    from ..geometry import Camera
    plans, spec = _plans(args)
    if args.scene:
        match = [p for p in plans if p.id == args.scene]
        if not match:
            raise UserError(f"--scene: no scene {args.scene!r} (known: {', '.join(p.id for p in plans)})")
        plan = match[0]
    else:
        plan = plans[0]
    if args.size < 16:
        raise UserError("--size: at least 16 pixels")
    scene = _build(plan, spec)
    from .preview import preview
    from .simulator import RendererUnavailable, World
    try:
        world = World(scene, renderer=args.renderer)
    except RendererUnavailable as e:
        raise UserError(f"--renderer: {e}") from None
    try:
        out = preview(scene, None, Camera(args.size, args.size), args.out, world=world)
    finally:
        world.close()
    print(f"wrote {out}")
    return 0
