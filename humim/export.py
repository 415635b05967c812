"""Results out: ``poses.csv`` (joint angles and world keypoints per frame) and ``summary.json``.

``poses.csv`` header: ``frame,time,<joint>...[,<joint>_sd...],<keypoint>_x,<keypoint>_y,<keypoint>_z...
[,flags]``; joint angles in radians (metres for prismatic joints) under their URDF names, with a
tracking run's uncertainty ``<joint>_sd`` (same units, :mod:`humim.reliability`) beside them, keypoints
in world metres, and ``flags``: why the frame is not reliable (names from
:data:`humim.reliability.FLAGS` joined by ``;``, empty when nothing is against it); one row per frame.
A frame without a visible person (flag ``no_person``) has ``nan`` values. :class:`PosesWriter` writes
and flushes row by row, so a run that fails midway keeps every frame already done
(:mod:`humim.results` keeps the folder consistent); when it closes, poses.csv is replaced in one step
by the smoothed sequence (:mod:`humim.smoothing`) and the rows as tracked are kept in
``poses_raw.csv`` (same columns).
Whole files (summary.json, :func:`write_poses`, the exports) are written with :func:`atomic_file`:
a reader sees the previous file or the complete new one, never a part.
"""

from __future__ import annotations

import csv
import io
import itertools
import json
import math
import os
import warnings
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import IO, TYPE_CHECKING, Any

import numpy as np

from .exceptions import ClipError, HumimWarning

if TYPE_CHECKING:
    from .skeleton import Skeleton

POSES_CSV = "poses.csv"
POSES_RAW_CSV = "poses_raw.csv"  #: humim track: the estimate frame by frame, before smoothing
#: The column of poses.csv that holds each frame's reliability flags.
FLAGS_COLUMN = "flags"
#: Name ending of a joint's uncertainty column.
SD_SUFFIX = "_sd"
#: Separator of the flag names in the ``flags`` column.
FLAG_SEPARATOR = ";"
SUMMARY_JSON = "summary.json"
# The files other commands write into a result folder (named here, where humim.results can see them
# without importing those commands' modules).
OVERLAY_MP4 = "overlay.mp4"  #: humim track --overlay
METRICS_JSON = "metrics.json"  #: humim eval (humim.metrics)
REPORT_HTML = "report.html"  #: humim report (humim.report)
CLINICAL_JSON = "clinical.json"  #: humim report
ANGLES_CSV = "angles.csv"  #: humim export (humim.formats)
MARKERS_TRC = "markers.trc"  #: humim export
MOTION_BVH = "motion.bvh"  #: humim export
KEYPOINTS2D_NPZ = "keypoints2d.npz"  #: humim track: the detections it made (reused by a re-run)
BODY_JSON = "body.json"  #: humim track: the body it fitted
SCENE_ESTIMATED_JSON = "scene_estimated.json"  #: humim track: a plain video's camera, placed
INIT_ESTIMATED_JSON = "init_estimated.json"  #: humim track: the first pose it found
#: Largest frame index read from poses.csv (a day at 1000 frames/s; beyond: not a frame index).
MAX_FRAME = 10**8
#: Name ending of the temporary files :func:`atomic_file` writes beside their destination.
TMP_SUFFIX = ".humim-tmp"
_tmp_counter = itertools.count()


def _tmp_path(path: Path) -> Path:
    """A temporary name beside ``path``, unique per process and call (hidden, ends in TMP_SUFFIX)."""
    return path.with_name(f".{path.name}.{os.getpid()}-{next(_tmp_counter)}{TMP_SUFFIX}")


@contextmanager
def atomic_file(path: str | Path, mode: str = "w", **kwargs: Any) -> Iterator[IO[Any]]:
    """Write ``path`` in one step: a temporary file beside it (same file system), moved over it with
    ``os.replace`` when the block ends without an error, removed when it raises (``path`` untouched).

    ``mode`` is ``"w"`` or ``"wb"``; ``kwargs`` go to :func:`open` (``newline``, ``encoding``). Not a
    guard against a power cut (no fsync), only against a process that stops midway.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = _tmp_path(path)
    try:
        with tmp.open(mode, **kwargs) as f:
            yield f
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def atomic_write_text(path: str | Path, text: str, encoding: str = "utf-8") -> Path:
    """``path.write_text(text)`` through :func:`atomic_file`."""
    with atomic_file(path, encoding=encoding) as f:
        f.write(text)
    return Path(path)


@dataclass
class PoseTrack:
    """A sequence of poses: what ``poses.csv`` holds.

    Attributes:
        joint_names: joint names, q order.
        keypoint_names: keypoint names.
        frame: (T,) frame indices.
        time: (T,) seconds.
        q: (T, nq) joint values [rad]; NaN where no person was visible.
        keypoints: (T, k, 3) world positions [m].
        sd: (T, nq) uncertainty of q [rad] (one standard deviation), or None (the file has none).
        flags: (T,) per frame the reliability flags raised (tuples of :data:`humim.reliability.FLAGS`
            names, empty: nothing against the frame), or None (the file has none).
    """

    joint_names: list[str]
    keypoint_names: list[str]
    frame: np.ndarray
    time: np.ndarray
    q: np.ndarray
    keypoints: np.ndarray
    sd: np.ndarray | None = None
    flags: list[tuple[str, ...]] | None = None

    def __len__(self) -> int:
        return len(self.frame)

    def keypoint(self, name: str) -> np.ndarray:
        """(T, 3) trajectory of one keypoint."""
        try:
            return self.keypoints[:, self.keypoint_names.index(name)]
        except ValueError:
            raise ClipError(f"no keypoint {name!r} in poses; have {self.keypoint_names}") from None

    def joint(self, name: str) -> np.ndarray:
        """(T,) trajectory of one joint [rad]."""
        try:
            return self.q[:, self.joint_names.index(name)]
        except ValueError:
            raise ClipError(f"no joint {name!r} in poses; have {self.joint_names}") from None

    def flagged(self, flag: str) -> np.ndarray:
        """(T,) bool: the frames carrying ``flag`` (all False without flags)."""
        if self.flags is None:
            return np.zeros(len(self), bool)
        return np.array([flag in f for f in self.flags], dtype=bool)

    def rows(self, index: np.ndarray | slice) -> PoseTrack:
        """The track restricted to some rows (an index array, bool mask or slice)."""
        idx = np.arange(len(self))[index]
        return PoseTrack(list(self.joint_names), list(self.keypoint_names), self.frame[idx], self.time[idx],
                         self.q[idx], self.keypoints[idx], None if self.sd is None else self.sd[idx],
                         None if self.flags is None else [self.flags[i] for i in idx])


def poses_header(joint_names: Sequence[str], keypoint_names: Sequence[str], *, uncertainty: bool = False
                 ) -> list[str]:
    """Column names of poses.csv (with ``uncertainty``: the ``<joint>_sd`` columns and ``flags``)."""
    cols = ["frame", "time", *joint_names]
    if uncertainty:
        cols += [f"{j}{SD_SUFFIX}" for j in joint_names]
    for k in keypoint_names:
        cols += [f"{k}_x", f"{k}_y", f"{k}_z"]
    if uncertainty:
        cols.append(FLAGS_COLUMN)
    return cols


class PosesWriter:
    """Incremental poses.csv writer (one flushed row per frame). Use as a context manager.

    With ``uncertainty``, rows carry the joints' sd and the frame's flags. With ``finish`` (a function of the
    :class:`PoseTrack` written, returning the one to keep, e.g. :func:`humim.smoothing.smooth_track`),
    :meth:`close` writes the rows as they came to ``raw`` (poses_raw.csv) and then replaces ``path`` by
    ``finish``'s track, each in one step: poses.csv always holds every frame done. Should ``finish``
    fail, poses.csv keeps the rows as tracked and a HumimWarning says why.
    """

    def __init__(self, path: str | Path, joint_names: Sequence[str], keypoint_names: Sequence[str], *,
                 uncertainty: bool = False, raw: str | Path | None = None,
                 finish: Callable[[PoseTrack], PoseTrack] | None = None) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.joint_names, self.keypoint_names = list(joint_names), list(keypoint_names)
        self.uncertainty = bool(uncertainty or finish is not None)
        self.raw = None if raw is None else Path(raw)
        self.finish = finish
        self._f = self.path.open("w", newline="")
        self._w = csv.writer(self._f)
        self._w.writerow(poses_header(joint_names, keypoint_names, uncertainty=self.uncertainty))
        self._f.flush()
        self.nq = len(joint_names)
        self.nk = len(keypoint_names)
        self.rows = 0
        self._kept: list[tuple[int, float, np.ndarray, np.ndarray, np.ndarray, tuple[str, ...]]] = []
        self.finished: PoseTrack | None = None  #: what ``finish`` returned (after :meth:`close`)
        self._closed = False

    def write(self, frame: int, time: float, q: np.ndarray, keypoints: np.ndarray, sd: np.ndarray | None = None,
              flags: Sequence[str] = ()) -> None:
        """Append one frame: q (nq,) [rad], keypoints (k, 3) [m, world], sd (nq,) [rad] (NaN when None) and
        the frame's flags (written only by a writer made with ``uncertainty``)."""
        q = np.asarray(q, dtype=float).ravel()
        kp = np.asarray(keypoints, dtype=float).reshape(-1)
        if q.size != self.nq or kp.size != 3 * self.nk:
            raise ValueError(f"poses row has {q.size} joints / {kp.size // 3} keypoints, "
                             f"expected {self.nq} / {self.nk}")
        row = [int(frame), f"{time:.6f}", *(f"{v:.9g}" for v in q)]
        if self.uncertainty:
            s = np.full(self.nq, np.nan) if sd is None else np.asarray(sd, dtype=float).ravel()
            if s.size != self.nq:
                raise ValueError(f"poses row has {s.size} sd values, expected {self.nq}")
            fl = tuple(str(f) for f in flags)
            if any(not f or FLAG_SEPARATOR in f or "," in f for f in fl):
                raise ValueError(f"flags must be names without ';' or ',', got {fl}")
            row += [f"{v:.6g}" for v in s]
            row += [f"{v:.9g}" for v in kp]
            row.append(FLAG_SEPARATOR.join(fl))
            if self.finish is not None:
                self._kept.append((int(frame), float(time), q.copy(), kp.reshape(-1, 3).copy(), s.copy(), fl))
        else:
            row += [f"{v:.9g}" for v in kp]
        self._w.writerow(row)
        self._f.flush()
        self.rows += 1

    def track(self) -> PoseTrack:
        """The rows written so far (kept in memory by a writer with ``finish``)."""
        k = self._kept
        return PoseTrack(self.joint_names, self.keypoint_names, np.array([r[0] for r in k], dtype=int),
                         np.array([r[1] for r in k], dtype=float), np.array([r[2] for r in k]).reshape(-1, self.nq),
                         np.array([r[3] for r in k]).reshape(-1, self.nk, 3),
                         sd=np.array([r[4] for r in k]).reshape(-1, self.nq), flags=[r[5] for r in k])

    def close(self) -> None:
        """Close the file; with ``finish``, write poses_raw.csv and the finished poses.csv (see the class)."""
        if self._closed:
            return
        self._closed = True
        self._f.close()
        if self.finish is None or not self._kept:
            return
        raw = self.track()
        if self.raw is not None:
            write_poses(self.raw, raw)
        try:
            done = self.finish(raw)
        except Exception as e:  # noqa: BLE001 - the rows as tracked are kept, and the reason said
            warnings.warn(f"{self.path}: left as tracked, not smoothed ({type(e).__name__}: {e})", HumimWarning,
                          stacklevel=2)
            return
        write_poses(self.path, done)
        self.finished = done

    def __enter__(self) -> PosesWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def write_poses(path: str | Path, track: PoseTrack) -> None:
    """Write a whole PoseTrack to poses.csv (in one step: :func:`atomic_file`); with its sd and flags when it
    has either."""
    path = Path(path)
    tmp = _tmp_path(path)
    extra = track.sd is not None or track.flags is not None
    try:
        with PosesWriter(tmp, track.joint_names, track.keypoint_names, uncertainty=extra) as w:
            for i in range(len(track)):
                w.write(int(track.frame[i]), float(track.time[i]), track.q[i], track.keypoints[i],
                        None if track.sd is None else track.sd[i], () if track.flags is None else track.flags[i])
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def read_summary(folder: str | Path) -> dict[str, Any]:
    """summary.json of a result folder as a dict ({} when absent); ClipError naming the file when malformed."""
    p = Path(folder) / SUMMARY_JSON
    if not p.is_file():
        return {}
    try:
        data = json.loads(p.read_text(encoding="utf-8-sig"))
    except (OSError, UnicodeDecodeError) as e:
        raise ClipError(f"{p}: cannot read ({e})") from e
    except json.JSONDecodeError as e:
        raise ClipError(f"{p}: invalid JSON at line {e.lineno}: {e.msg}") from e
    return data if isinstance(data, dict) else {}


def _names(value: Any, what: str, source: str) -> list[str] | None:
    if value is None:
        return None
    if not (isinstance(value, list | tuple) and all(isinstance(n, str) for n in value)):
        raise ClipError(f"{source}: {what} must be a list of names, got {value!r}")
    return list(value)


def _has_uncertainty(cols: Sequence[str]) -> bool:
    """Whether poses.csv columns (after frame, time) end with ``flags`` (then they carry ``<joint>_sd`` too)."""
    return bool(cols) and cols[-1] == FLAGS_COLUMN


def split_columns(header: Sequence[str], path: str | Path, joint_names: Sequence[str] | None = None,
                  keypoint_names: Sequence[str] | None = None, source: str = "the names given") -> tuple[
                      list[str], list[str]]:
    """(joint names, keypoint names) of a poses.csv header ``frame,time,...``.

    With names given (either half fixes the split), the columns must be exactly those joints (with
    uncertainty: then their ``<joint>_sd`` columns), then the keypoints' ``_x, _y, _z`` triples (with
    uncertainty: then ``flags``). A header ending in ``flags`` has the uncertainty columns. Without names,
    the keypoints are the trailing run of complete ``<name>_x, <name>_y, <name>_z`` triples, and with
    uncertainty the columns before them are the joints then the same names ending in ``_sd``: joints named
    ``*_x, *_y, *_z`` just before the keypoints would be taken for one, which only the names (summary.json
    ``joint_names``) can tell apart.
    """
    cols = list(header[2:])
    unc = _has_uncertainty(cols)
    if unc:
        cols = cols[:-1]
    if joint_names is not None:
        jn = list(joint_names)
        rest = cols[2 * len(jn) if unc else len(jn):]
        i = len(rest)
        kp = [rest[j][:-2] for j in range(0, i - i % 3, 3)]
        if keypoint_names is not None and kp != list(keypoint_names):
            kp = list(keypoint_names)
    elif keypoint_names is not None:
        kp = list(keypoint_names)
        jn = cols[:max(len(cols) - 3 * len(kp), 0)]
        if unc:
            jn = jn[:len(jn) // 2]
    else:
        i = len(cols)
        while i >= 3 and cols[i - 3].endswith("_x") and cols[i - 2:i] == [cols[i - 3][:-2] + "_y",
                                                                       cols[i - 3][:-2] + "_z"]:
            i -= 3
        jn, kp = cols[:i], [c[:-2] for c in cols[i::3]]
        if unc:
            jn = jn[:len(jn) // 2]
    want = poses_header(jn, kp, uncertainty=unc)[2:]
    if unc:
        cols = [*cols, FLAGS_COLUMN]
    if cols != want:
        j = next((j for j, (a, b) in enumerate(zip(cols, want, strict=False)) if a != b), min(len(cols), len(want)))
        got = repr(cols[j]) if j < len(cols) else "no column"
        exp = repr(want[j]) if j < len(want) else "no column"
        raise ClipError(f"{path}: column {j + 3} is {got}, expected {exp} from the joint / keypoint names of "
                        f"{source} ({len(jn)} joints, keypoints {kp})")
    return jn, kp


def read_poses(path: str | Path, *, joint_names: Sequence[str] | None = None,
               keypoint_names: Sequence[str] | None = None) -> PoseTrack:
    """Read poses.csv (a file, or a result folder containing one).

    Columns are split into joints and keypoints by ``joint_names`` / ``keypoint_names``, else by
    the ``joint_names`` / ``keypoint_names`` lists of the summary.json beside the file, else by
    :func:`split_columns`' rule (keypoints = trailing run of complete x, y, z triples).

    Damaged files: a UTF-8 BOM is accepted; an incomplete last line (a run cut short, a truncated
    copy) is dropped with a :class:`~humim.exceptions.HumimWarning` naming it; rows out of frame
    order are sorted by frame with a warning (each row carries its frame index, so the order is
    recovered exactly). Refused with a ClipError naming the file, line and column: an empty or
    non-numeric cell, a row of the wrong length elsewhere, a frame index that is not a whole
    number, and a frame index given twice (which of the two rows is right cannot be told).
    """
    path = Path(path)
    if path.is_dir():
        path = path / POSES_CSV
    if not path.is_file():
        raise ClipError(f"no poses file at {path}")
    source = "the caller"
    if joint_names is None and keypoint_names is None:
        summary = read_summary(path.parent)
        source = str(path.parent / SUMMARY_JSON)
        joint_names = _names(summary.get("joint_names"), "'joint_names'", source)
        keypoint_names = _names(summary.get("keypoint_names"), "'keypoint_names'", source)
    try:
        text = path.read_text(encoding="utf-8-sig")
    except (OSError, UnicodeDecodeError) as e:
        raise ClipError(f"{path}: cannot read ({e})") from e
    reader = csv.reader(io.StringIO(text, newline=""))
    rows: list[tuple[int, list[str]]] = []
    header: list[str] = []
    for r in reader:
        if not header:
            header = [h.strip() for h in r]
        elif r and any(c.strip() for c in r):
            rows.append((reader.line_num, r))
    if header[:2] != ["frame", "time"]:
        got = f"{','.join(header)[:60]!r}" if header else "nothing"
        hint = " (columns must be separated by commas)" if header and ";" in header[0] else ""
        raise ClipError(f"{path}: header must start with 'frame,time', got {got}{hint}")
    jn, kp = split_columns(header, path, joint_names, keypoint_names, source)
    unc = _has_uncertainty(header[2:])
    n = len(header)
    if rows and (len(rows[-1][1]) < n or (len(rows[-1][1]) == n and not text.endswith(("\n", "\r"))
                                          and not rows[-1][1][-1].strip())):
        line, r = rows.pop()
        warnings.warn(f"{path}: line {line} is incomplete ({len(r)} of {n} columns; the file was cut short?): "
                      f"dropped, {len(rows)} complete rows kept", HumimWarning, stacklevel=2)
    data = np.empty((len(rows), n - unc))
    flags: list[tuple[str, ...]] = []
    for i, (line, r) in enumerate(rows):
        if len(r) != n:
            raise ClipError(f"{path}: line {line} has {len(r)} columns, the header has {n}")
        if unc:
            flags.append(tuple(f.strip() for f in r[-1].split(FLAG_SEPARATOR) if f.strip()))
            r = r[:-1]
        try:
            data[i] = r
        except ValueError:
            j, v = next((j, v) for j, v in enumerate(r) if not _is_number(v))
            what = "empty cell" if not v.strip() else f"{v.strip()!r} is not a number"
            raise ClipError(f"{path}: line {line}, column {header[j]!r}: {what}") from None
    frames = data[:, 0]
    bad = np.flatnonzero(~np.isfinite(frames) | (frames != np.round(frames)) | (frames < 0) | (frames > MAX_FRAME))
    if bad.size:
        raise ClipError(f"{path}: line {rows[bad[0]][0]}, column 'frame': {rows[bad[0]][1][0].strip()!r} is not a "
                        "frame index (0, 1, 2, ...)")
    order = np.argsort(frames, kind="stable")
    dup = np.flatnonzero(np.diff(frames[order]) == 0)
    if dup.size:
        a, b = order[dup[0]], order[dup[0] + 1]
        raise ClipError(f"{path}: frame {int(frames[a])} appears twice (lines {rows[a][0]} and {rows[b][0]})")
    if (order != np.arange(len(order))).any():
        first = int(np.flatnonzero(np.diff(frames) < 0)[0]) + 1
        warnings.warn(f"{path}: rows are not in frame order (line {rows[first][0]}: frame {int(frames[first])} "
                      f"after frame {int(frames[first - 1])}): sorted by frame", HumimWarning, stacklevel=2)
        data = data[order]
        flags = [flags[i] for i in order] if unc else flags
    nq = len(jn)
    sd = data[:, 2 + nq:2 + 2 * nq] if unc else None
    k0 = 2 + 2 * nq if unc else 2 + nq
    return PoseTrack(
        jn, kp, data[:, 0].astype(int), data[:, 1], data[:, 2:2 + nq],
        data[:, k0:].reshape(len(data), len(kp), 3), sd=sd, flags=flags if unc else None,
    )


#: Joint values up to this far outside the URDF limits are kept [rad, or m for prismatic joints]: rounding
#: in an edited file; a tracker's output is within the limits exactly.
LIMIT_TOLERANCE = 0.01
#: Larger magnitudes are absurd: keypoint coordinates [m] (a camera films metres, not kilometres), joint
#: values without finite limits [rad or m].
ABSURD = 1e3


def drop_implausible(track: PoseTrack, skeleton: Skeleton | None = None, source: str = POSES_CSV) -> PoseTrack:
    """A copy of ``track`` with the values no pose can have set to NaN, said in one HumimWarning.

    Dropped: non-finite cells (inf; NaN are counted); joint values outside the URDF limits of
    ``skeleton`` (joints matched by name) by more than :data:`LIMIT_TOLERANCE`; joint values without
    finite limits (or without a skeleton) and keypoint coordinates beyond +-:data:`ABSURD`. A keypoint
    with one such coordinate is dropped whole. The warning names ``source`` and counts the cells
    dropped per joint (with the limits and the worst value) and the keypoints dropped. Frames flagged
    ``no_person`` hold NaN by design (no pose is reported there) and are not counted.
    """
    q = np.array(track.q, dtype=float)
    kp = np.array(track.keypoints, dtype=float)
    hidden = track.flagged("no_person")
    lo = np.full(q.shape[1], -ABSURD)
    hi = np.full(q.shape[1], ABSURD)
    if skeleton is not None:
        for i, n in enumerate(track.joint_names):
            if n in skeleton.joint_names:
                j = skeleton.joint_index(n)
                if np.isfinite(skeleton.lower[j]):
                    lo[i] = skeleton.lower[j] - LIMIT_TOLERANCE
                if np.isfinite(skeleton.upper[j]):
                    hi[i] = skeleton.upper[j] + LIMIT_TOLERANCE
    with np.errstate(invalid="ignore"):
        bad_q = (~np.isfinite(q) | (q < lo) | (q > hi)) & ~hidden[:, None]
        bad_kp = ~np.all(np.isfinite(kp) & (np.abs(kp) <= ABSURD), axis=-1) & ~hidden[:, None]
    if not (bad_q.any() or bad_kp.any()):
        return track
    parts = []
    for i in np.flatnonzero(bad_q.any(axis=0)):
        col, n = q[bad_q[:, i], i], int(bad_q[:, i].sum())
        finite = col[np.isfinite(col)]
        if not finite.size:
            parts.append(f"{track.joint_names[i]} {n} not finite")
            continue
        worst = finite[np.argmax(np.abs(finite))]
        limit = f"outside [{lo[i] + LIMIT_TOLERANCE:.3g}, {hi[i] - LIMIT_TOLERANCE:.3g}]" \
            if abs(lo[i]) < ABSURD or abs(hi[i]) < ABSURD else f"beyond +-{ABSURD:g}"
        parts.append(f"{track.joint_names[i]} {n} {limit} (e.g. {worst:.4g})")
    shown = parts[:6] + ([f"{len(parts) - 6} more joint(s)"] if len(parts) > 6 else [])
    if bad_kp.any():
        names = [track.keypoint_names[k] for k in np.flatnonzero(bad_kp.any(axis=0))]
        shown.append(f"{int(bad_kp.sum())} keypoint position(s) not finite or beyond {ABSURD:g} m "
                     f"({', '.join(names[:4])}{', ...' if len(names) > 4 else ''})")
    frames = int((bad_q.any(axis=1) | bad_kp.any(axis=1)).sum())
    what = " and ".join(t for t in (f"{int(bad_q.sum())} joint value(s)" if bad_q.any() else "",
                                    f"{int(bad_kp.sum())} keypoint position(s)" if bad_kp.any() else "") if t)
    limits = f"limits from the URDF, +-{LIMIT_TOLERANCE:g}" if skeleton is not None else "no skeleton to give limits"
    warnings.warn(f"{source}: dropped {what} that no pose can have, in {frames} of {len(track)} frame(s) (set to "
                  f"NaN; {limits}): " + "; ".join(shown), HumimWarning, stacklevel=2)
    q[bad_q] = np.nan
    kp[bad_kp] = np.nan
    sd = None if track.sd is None else np.where(bad_q, np.nan, track.sd)
    return PoseTrack(list(track.joint_names), list(track.keypoint_names), track.frame, track.time, q, kp, sd,
                     None if track.flags is None else list(track.flags))


def _is_number(v: str) -> bool:
    try:
        float(v)
    except ValueError:
        return False
    return True


def _jsonable(obj: Any) -> Any:
    if isinstance(obj, dict):
        return {str(k): _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return _jsonable(obj.tolist())
    if isinstance(obj, np.generic):
        return _jsonable(obj.item())
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    if isinstance(obj, Path):
        return str(obj)
    return obj


def write_json(path: str | Path, data: dict[str, Any]) -> None:
    """Write a JSON file in one step (:func:`atomic_file`; numpy values converted, non-finite floats as null)."""
    atomic_write_text(path, json.dumps(_jsonable(data), indent=2) + "\n")
