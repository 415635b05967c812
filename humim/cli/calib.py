"""``humim calib import FILE [--camera NAME] [--width W --height H] [--units U] --out scene.json`` and
``humim calib show FILE``: calibrations of other tools (OpenCV, Pose2Sim/anipose TOML, Qualisys) as scene.json."""

from __future__ import annotations

import argparse
import json
import re
from pathlib import Path

from ..exceptions import InvalidParameter


def _size(args: argparse.Namespace) -> tuple[int, int] | None:
    if (args.width is None) != (args.height is None):
        raise InvalidParameter("--width and --height go together (the video's frame size [px])")
    if args.width is None:
        return None
    if args.width <= 0 or args.height <= 0:
        raise InvalidParameter(f"--width and --height must be positive, got {args.width}x{args.height}")
    return args.width, args.height


def _dumps(scene: dict) -> str:
    """JSON with indent 2 and each row of numbers on one line (K and R stay readable as matrices)."""
    text = json.dumps(scene, indent=2)
    return re.sub(r"\[[^\[\]{}\"]*\]", lambda m: " ".join(m.group(0).split()).replace("[ ", "[").replace(" ]", "]"),
                  text) + "\n"


def _import(args: argparse.Namespace) -> int:
    from ..calib import read_calibration, scene_from_calibration

    size = _size(args)
    calib = read_calibration(args.file, units=args.units)
    scene = scene_from_calibration(calib, args.camera, size)
    out = Path(args.out)
    if out.is_dir():
        out = out / "scene.json"
    if not out.parent.is_dir():
        raise InvalidParameter(f"--out {out}: folder {out.parent} does not exist")
    out.write_text(_dumps(scene))
    cams = [scene["camera"]] if "camera" in scene else list(scene["cameras"].values())
    names = [calib.get(args.camera).name] if "camera" in scene else list(scene["cameras"])
    what = f"camera {names[0]}" if "camera" in scene else f"{len(names)} cameras ({', '.join(names)})"
    sizes = ", ".join(sorted({f"{c['width']}x{c['height']}" for c in cams}))
    fitted = "fitted to --width/--height" if size else "as calibrated (--width/--height fit them to another video size)"
    print(f"{out}: {what} from {calib.path} ({calib.kind}); image size {sizes} px {fitted}; fps comes from the video")
    return 0


def _show(args: argparse.Namespace) -> int:
    from ..calib import describe, read_calibration

    calib = read_calibration(args.file, units=args.units)
    print(describe(calib, _size(args)))
    return 0


def _common(p: argparse.ArgumentParser) -> None:
    p.add_argument("file", help="calibration file: OpenCV FileStorage .yml/.xml/.json, Pose2Sim/anipose .toml, "
                                "Qualisys .qca.txt")
    p.add_argument("--units", choices=("m", "cm", "mm"), default=None,
                   help="unit of the file's translations (default: metres; millimetres for Qualisys)")
    p.add_argument("--width", type=int, default=None, help="the video's frame width [px] (when the file has none, "
                                                           "or to fit the camera to a cropped or scaled video)")
    p.add_argument("--height", type=int, default=None, help="the video's frame height [px]")


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``calib`` subcommand (``import``, ``show``)."""
    p = sub.add_parser("calib", help="read a camera calibration of another tool (OpenCV, Pose2Sim/anipose, "
                                     "Qualisys): show it or import it as scene.json",
                       description="Formats, units and axes: docs/calibration.md.")
    actions = p.add_subparsers(dest="action", metavar="ACTION", required=True)
    imp = actions.add_parser("import", help="write scene.json: one camera (--camera NAME, or the file's only one) "
                                            "as \"camera\", else all as \"cameras\"")
    _common(imp)
    imp.add_argument("--camera", default=None, metavar="NAME", help="the camera to import (default: all)")
    imp.add_argument("--out", required=True, help="scene.json to write (or a folder to write it in)")
    imp.set_defaults(func=_import)
    show = actions.add_parser("show", help="print what was read: per camera size, focal length, field of view, "
                                           "centre in the world, distortion")
    _common(show)
    show.set_defaults(func=_show)
