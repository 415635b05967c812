"""``humim eval DIR [CLIP]``: compare a result folder with a synthetic clip's ground truth.

Prints a table (3-D error per keypoint [mm], 2-D reprojection error [px], fraction of frames
tracked, joint-angle errors [deg], frames/s) and writes ``DIR/metrics.json``.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from ..exceptions import ClipError
from ..export import SUMMARY_JSON, write_json
from ..metrics import METRICS_JSON, TRACKED_THRESHOLD_MM, evaluate, format_table
from .report import add_allow_incomplete


def _clip_from_summary(result: Path) -> Path:
    """The clip folder recorded in ``summary.json`` (key ``clip``), relative paths from the result folder."""
    path = result / SUMMARY_JSON
    try:
        clip = json.loads(path.read_text()).get("clip") if path.is_file() else None
    except (OSError, json.JSONDecodeError, AttributeError):
        clip = None
    if not isinstance(clip, str) or not clip:
        raise ClipError(f"no CLIP given and {path} does not name one (key 'clip'); "
                        f"usage: humim eval DIR CLIP")
    p = Path(clip)
    if not p.is_absolute() and not p.exists():
        p = result / p
    return p


def _run(args: argparse.Namespace) -> int:
    from ..results import check_result

    result = Path(args.result)
    check_result(result, allow_incomplete=args.allow_incomplete)
    clip = Path(args.clip) if args.clip else _clip_from_summary(result)
    metrics = evaluate(result, clip, tracked_threshold_mm=args.threshold_mm)
    print(format_table(metrics))
    out = Path(args.out) if args.out else result / METRICS_JSON
    write_json(out, metrics.to_dict(per_frame=args.per_frame))
    print(f"wrote {out}")
    return 0


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``eval`` subcommand."""
    p = sub.add_parser("eval", help="compare a result folder with a clip's truth.npz (3-D/2-D errors)",
                       description="Compare a result folder with a synthetic clip's ground truth; "
                                   "print the errors and write DIR/metrics.json.")
    p.add_argument("result", metavar="DIR", help="result folder with poses.csv (and summary.json)")
    p.add_argument("clip", metavar="CLIP", nargs="?",
                   help="clip folder with truth.npz and scene.json (default: 'clip' in DIR/summary.json)")
    p.add_argument("--threshold-mm", type=float, default=TRACKED_THRESHOLD_MM,
                   help="head/hand error under which a frame counts as tracked [mm] (default %(default)s)")
    p.add_argument("--out", default=None, help="metrics file (default DIR/metrics.json)")
    p.add_argument("--per-frame", action="store_true", help="also store per-frame errors in metrics.json")
    add_allow_incomplete(p)
    p.set_defaults(func=_run)
