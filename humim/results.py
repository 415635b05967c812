"""The result folder of a tracking run (``humim track --out DIR``): it never claims more than is true.

Writing (:class:`ResultFolder`, used by :func:`humim.pipeline.track_clip`):

* **One run at a time.** A run holds ``fcntl.flock`` on ``.DIR.humim-lock`` beside DIR from the moment
  it starts writing until its result is in place. The kernel releases the lock when the process
  ends, however it ends (kill -9 included), so a lock is never stale. A second run into DIR while
  one holds it is refused (:class:`~humim.exceptions.ResultBusy`), naming the folder and the pid of
  the run that holds it.
* **A new folder** (DIR absent, or holding neither poses.csv nor summary.json) is written in place.
  summary.json comes first and says ``"complete": false`` and ``"running"`` (pid, host, start
  time). Then poses.csv is written row by row. The final summary.json goes last, replacing the first
  in one step (a temporary file and ``os.replace``). So at every instant summary.json either says
  the run has not finished, or describes poses.csv exactly (``frames_done`` = its rows).
* **A folder that already holds a result** stays as it is until the new run ends. The new run writes
  ``.DIR.humim-staging`` beside DIR, on the same file system. When it ends complete, two renames
  put it in place (DIR -> ``.DIR.humim-previous``, staging -> DIR). Then the earlier run's files
  are deleted (derived ones such as metrics.json or report.html described its poses.csv), and files
  humim did not write are moved into the new DIR. A re-run that stops early (an error, Ctrl-C,
  SIGTERM) leaves an earlier *complete* result in DIR untouched and its own partial result in
  ``DIR.incomplete``. An earlier result that was itself incomplete is replaced.
* **A run that was killed** leaves its staging folder, or a swap half done. The next run into DIR
  settles that first, under the lock: a swap interrupted between its two renames is finished (or the
  earlier result put back), and a partial staging folder becomes ``DIR.incomplete``.

Reading (:func:`check_result`, used by ``humim eval``, ``report`` and ``export``): a result is
*complete* when summary.json says ``"complete": true`` and its ``frames_done`` is the number of rows
in poses.csv. Anything else is refused with one line (:class:`~humim.exceptions.IncompleteResult`):
no summary.json, a run still going or killed, ``complete: false``, or a summary.json that counts
other rows than poses.csv holds. With ``allow_incomplete``, one warning says how many frames of how
many the result has, and the command goes on.
"""

from __future__ import annotations

import contextlib
import contextvars
import datetime
import errno
import functools
import os
import shutil
import socket
import time
import warnings
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TypeVar

from .exceptions import ClipError, HumimWarning, IncompleteResult, ResultBusy
from .export import (
    ANGLES_CSV,
    BODY_JSON,
    CLINICAL_JSON,
    INIT_ESTIMATED_JSON,
    KEYPOINTS2D_NPZ,
    MARKERS_TRC,
    METRICS_JSON,
    MOTION_BVH,
    OVERLAY_MP4,
    POSES_CSV,
    POSES_RAW_CSV,
    REPORT_HTML,
    SCENE_ESTIMATED_JSON,
    SUMMARY_JSON,
    TMP_SUFFIX,
    read_summary,
    write_json,
)

try:
    import fcntl
except ImportError:  # pragma: no cover - Windows: no flock; concurrent runs into one folder are not refused there
    fcntl = None  # type: ignore[assignment]

#: Files humim writes into a result folder. A re-run deletes the earlier run's copies of these (they
#: describe its poses.csv) and moves anything else in the folder into the new result.
RESULT_FILES = (POSES_CSV, POSES_RAW_CSV, SUMMARY_JSON, OVERLAY_MP4, KEYPOINTS2D_NPZ, BODY_JSON, SCENE_ESTIMATED_JSON,
                INIT_ESTIMATED_JSON, METRICS_JSON, REPORT_HTML, CLINICAL_JSON, ANGLES_CSV, MARKERS_TRC, MOTION_BVH)
#: Files derived from poses.csv by other commands (named when a re-run deletes them).
DERIVED_FILES = (METRICS_JSON, REPORT_HTML, CLINICAL_JSON, ANGLES_CSV, MARKERS_TRC, MOTION_BVH, OVERLAY_MP4)
INCOMPLETE_SUFFIX = ".incomplete"
#: How long a starting run retries a lock held for a moment (by a reader checking it) [s].
LOCK_RETRY_SECONDS = 0.5


def lock_path(out: Path) -> Path:
    """The lock file of result folder ``out``: ``.<name>.humim-lock`` beside it (it stays there)."""
    return out.parent / f".{out.name}.humim-lock"


def staging_path(out: Path) -> Path:
    """Where a run writes while ``out`` still holds an earlier result: ``.<name>.humim-staging`` beside it."""
    return out.parent / f".{out.name}.humim-staging"


def previous_path(out: Path) -> Path:
    """Where the earlier result waits while the new one is renamed into place: ``.<name>.humim-previous``."""
    return out.parent / f".{out.name}.humim-previous"


def incomplete_path(out: Path) -> Path:
    """Where a re-run that stopped early leaves its partial result: ``<name>.incomplete`` beside ``out``."""
    return out.with_name(out.name + INCOMPLETE_SUFFIX)


@contextlib.contextmanager
def _fs(action: str, path: Path) -> Iterator[None]:
    """OSError -> one-line ClipError naming the path and what could not be done."""
    try:
        yield
    except OSError as e:
        raise ClipError(f"{path}: cannot {action} ({e.strerror or e})") from e


# ---------------------------------------------------------------------------------------------- state
def count_rows(poses: Path) -> int:
    """Data rows of a poses.csv as :func:`humim.export.read_poses` reads them: non-blank lines after the
    header (LF, CRLF or CR endings); a last line without a newline only when it has every column
    (a line cut off by a stopped run is dropped)."""
    with _fs("read", poses):
        data = poses.read_bytes()
    lines = data.replace(b"\r\n", b"\n").replace(b"\r", b"\n").split(b"\n")
    if len(lines) < 2:
        return 0
    body, last = lines[1:-1], lines[-1]
    whole = last.strip() and last.count(b",") == lines[0].count(b",") and not last.rstrip().endswith(b",")
    return sum(1 for ln in body if ln.strip()) + (1 if whole else 0)


def _summary(folder: Path) -> dict[str, Any] | None:
    """summary.json of ``folder`` (None when absent); ClipError naming the file when it is not JSON."""
    return read_summary(folder) if (folder / SUMMARY_JSON).is_file() else None


def holds_result(folder: Path) -> bool:
    """Whether ``folder`` holds a result of any kind (a poses.csv or a summary.json)."""
    return (folder / POSES_CSV).is_file() or (folder / SUMMARY_JSON).is_file()


def _is_complete(folder: Path) -> bool:
    """summary.json says complete, no run is marked running, and ``frames_done`` = poses.csv's rows."""
    try:
        s = _summary(folder)
        rows = count_rows(folder / POSES_CSV) if (folder / POSES_CSV).is_file() else None
    except ClipError:
        return False
    return bool(s) and s.get("complete") is True and "running" not in s and rows is not None \
        and s.get("frames_done") == rows


def running_holder(folder: Path) -> str | None:
    """Who is writing result folder ``folder`` (the lock file's text, e.g. ``pid 123 on host, started ...``),
    or None when no process holds its lock."""
    p = lock_path(Path(folder))
    if fcntl is None or not p.is_file():
        return None
    try:
        fd = os.open(p, os.O_RDONLY)
    except OSError:
        return None
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_SH | fcntl.LOCK_NB)
        except OSError:
            return os.pread(fd, 300, 0).decode("utf-8", "replace").strip() or "pid unknown"
        fcntl.flock(fd, fcntl.LOCK_UN)
        return None
    finally:
        os.close(fd)


# ---------------------------------------------------------------------------------------------- lock
class _Lock:
    """An exclusive flock on a lock file, holding this process's description in the file."""

    def __init__(self, path: Path, folder: Path) -> None:
        self.path = path
        self._file: Any = None  # a file object, so that even a lock never released is released with it
        if fcntl is None:  # pragma: no cover
            return
        with _fs("create its lock file", path):
            fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
        deadline = time.monotonic() + LOCK_RETRY_SECONDS
        while True:
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
                break
            except OSError as e:
                busy = e.errno in (errno.EWOULDBLOCK, errno.EAGAIN, errno.EACCES)
                if busy and time.monotonic() < deadline:
                    time.sleep(0.05)  # perhaps a reader checking the lock for a moment
                    continue
                holder = os.pread(fd, 300, 0).decode("utf-8", "replace").strip() or "pid unknown"
                os.close(fd)
                if not busy:
                    raise ClipError(f"{path}: cannot lock ({e.strerror})") from e
                raise ResultBusy(f"{folder}: another humim run ({holder}) is writing this result folder; "
                                 "wait for it to end, or choose another --out") from None
        me = f"pid {os.getpid()} on {socket.gethostname()}, started {_now()}\n".encode()
        os.pwrite(fd, me, 0)
        os.ftruncate(fd, len(me))
        self._file = os.fdopen(fd, "rb", buffering=0)

    def release(self) -> None:
        """Unlock (closing the file releases the flock)."""
        if self._file is not None:
            self._file.close()
            self._file = None


def _now() -> str:
    return datetime.datetime.now().astimezone().isoformat(timespec="seconds")


# ---------------------------------------------------------------------------------------------- moving results
def _humim_names(folder: Path) -> set[str]:
    """Names in ``folder`` that humim wrote: RESULT_FILES, its temporary files, the summary's ``outputs``."""
    names = set(RESULT_FILES)
    try:
        outputs = (_summary(folder) or {}).get("outputs")
    except ClipError:
        outputs = None
    if isinstance(outputs, dict):
        names |= {v for v in outputs.values() if isinstance(v, str) and "/" not in v and v not in ("", ".", "..")}
    return names


def _retire(old: Path, into: Path | None) -> list[str]:
    """Delete the humim files of the result folder ``old``, move its other entries into ``into`` (when
    given and free there), remove ``old`` if it is then empty. Returns the derived files deleted."""
    names = _humim_names(old)
    derived = []
    with _fs("clear away the earlier result", old):
        for entry in sorted(old.iterdir()):
            if entry.name in names or entry.name.endswith(TMP_SUFFIX):
                if entry.is_dir() and not entry.is_symlink():
                    shutil.rmtree(entry)
                else:
                    entry.unlink()
                if entry.name in DERIVED_FILES:
                    derived.append(entry.name)
            elif into is not None and not (into / entry.name).exists() and not (into / entry.name).is_symlink():
                os.rename(entry, into / entry.name)
    try:
        old.rmdir()
    except OSError:
        warnings.warn(f"{old}: left in place, it holds files that are not humim's and could not be moved into "
                      f"{into}", HumimWarning, stacklevel=4)
    return derived


def _rows(folder: Path) -> int:
    """Complete rows of ``folder``'s poses.csv (0 without one)."""
    return count_rows(folder / POSES_CSV) if (folder / POSES_CSV).is_file() else 0


def _describe(folder: Path) -> str:
    """'N of M frames' of a (partial) result folder."""
    try:
        s = _summary(folder) or {}
        rows = _rows(folder)
    except ClipError:
        return "unreadable"
    total = s.get("frames_total")
    return f"{rows} of {total if isinstance(total, int) else 'an unknown number of'} frames"


def _install(new: Path, out: Path) -> list[str]:
    """Put the result folder ``new`` at ``out`` (which may hold an earlier result). Returns the derived
    files of the earlier result deleted."""
    aside = previous_path(out)
    if out.exists():
        with _fs("move the earlier result aside", out):
            os.rename(out, aside)
    with _fs("move the new result into place", out):
        os.rename(new, out)
    return _retire(aside, out) if aside.exists() else []


def _settle(new: Path, out: Path, what: str = "this run's partial result") -> Path:
    """Where the finished (or stopped, or killed) run's folder ``new`` goes: into ``out`` when it is
    complete or ``out`` holds no complete result, else to ``<out>.incomplete``; a run that wrote no frame
    changes nothing (its folder is removed). Returns where it went."""
    if not _is_complete(new) and _rows(new) == 0:
        _retire(new, None)
        return out
    if _is_complete(new) or not _is_complete(out):
        derived = _install(new, out)
        if derived:
            warnings.warn(f"{out}: replaced the earlier result; removed its {', '.join(derived)} (derived from the "
                          "earlier poses.csv)", HumimWarning, stacklevel=4)
        return out
    dest = incomplete_path(out)
    if dest.exists():
        _retire(dest, None)
    n = 1
    while dest.exists():
        dest = incomplete_path(out).with_name(f"{incomplete_path(out).name}-{n}")
        n += 1
    with _fs("move the partial result aside", new):
        os.rename(new, dest)
    warnings.warn(f"{out}: kept the earlier complete result; {what} ({_describe(dest)}) is in "
                  f"{dest}", HumimWarning, stacklevel=4)
    return dest


def _recover(out: Path) -> None:
    """Settle what a killed run into ``out`` left behind (called under the lock)."""
    aside, staging = previous_path(out), staging_path(out)
    if aside.exists():
        if out.exists():  # killed while the earlier result was being cleared away
            _retire(aside, out)
        elif staging.exists() and _is_complete(staging):  # killed between the two renames of a complete run
            with _fs("move the new result into place", out):
                os.rename(staging, out)
            _retire(aside, out)
        else:
            with _fs("put the earlier result back", out):
                os.rename(aside, out)
            warnings.warn(f"{out}: put the earlier result back (a run was stopped while replacing it)",
                          HumimWarning, stacklevel=4)
    if staging.exists():  # a run killed before its result was moved into place
        _settle(staging, out, "the partial result of a run that was stopped")


# ---------------------------------------------------------------------------------------------- writing
class ResultFolder:
    """The folder one tracking run writes (see the module docstring). Open it, write into :attr:`path`,
    and :meth:`close` it with the final summary (or use it as a context manager).

    ``frames_total`` (the frames the run means to track) goes into the first summary.json, so that a
    killed run's folder says how many frames of how many it holds. ``reuse``: files of an earlier result
    the new run may read again (its detections): linked into the staging folder, where the new run
    finds them (and may replace them).

    Attributes:
        out: the result folder asked for.
        path: where to write now: ``out`` itself, or its staging folder while ``out`` holds an earlier result.
        replacing: whether ``out`` held an earlier result when the run started.

    Raises:
        ResultBusy: another run holds ``out``'s lock.
        ClipError: ``out`` is a file, or a folder cannot be created or moved (the message names it).
    """

    def __init__(self, out: str | Path, *, frames_total: int | None = None, reuse: Sequence[str] = ()) -> None:
        self.out = Path(out)
        if self.out.is_symlink():  # the folder it points to is the result (the link is left as it is)
            self.out = self.out.resolve()
        if self.out.exists() and not self.out.is_dir():
            raise ClipError(f"{self.out}: exists and is not a folder (the result is a folder)")
        with _fs("create the folder", self.out.parent):
            self.out.parent.mkdir(parents=True, exist_ok=True)
        self._lock = _Lock(lock_path(self.out), self.out)
        self._closed = False
        try:
            _recover(self.out)
            self.replacing = holds_result(self.out)
            if self.replacing and os.path.ismount(self.out):
                raise ClipError(f"{self.out}: is a mount point holding a result, which a new run cannot replace in "
                                f"one step; choose a folder inside it (e.g. --out {self.out / 'run2'})")
            self.path = staging_path(self.out) if self.replacing else self.out
            with _fs("create the folder", self.path):
                self.path.mkdir(exist_ok=not self.replacing)
            if self.replacing:
                _carry(self.out, self.path, reuse)
            self._first = {
                "complete": False,
                "running": {"pid": os.getpid(), "host": socket.gethostname(), "started": _now()},
                **({"frames_total": int(frames_total)} if frames_total is not None else {}),
                "note": "a humim run is writing this folder; this file is replaced when the run ends"}
            write_json(self.path / SUMMARY_JSON, self._first)
        except BaseException:
            self._lock.release()
            raise
        guarded = _open_folders.get()
        if guarded is not None:
            guarded.append(self)

    def close(self, summary: Mapping[str, Any] | None = None) -> Path:
        """Write the final ``summary`` (its ``complete`` and ``frames_done`` must be true to poses.csv),
        move the result into place and unlock. Without ``summary`` the folder keeps saying the run did not
        finish. Returns where the result is: :attr:`out`, or ``<out>.incomplete`` when an earlier complete
        result was kept."""
        if self._closed:
            return self.out
        self._closed = True
        try:
            if summary is not None:
                write_json(self.path / SUMMARY_JSON, dict(summary))
            return _settle(self.path, self.out) if self.replacing else self.out
        finally:
            self._lock.release()

    def abandon(self, error: str) -> Path:
        """Close a run that ends before its final summary (an error while setting up): unless already
        closed, summary.json says the run stopped, with ``error``, after the frames poses.csv holds."""
        if self._closed:
            return self.out
        first = {k: v for k, v in self._first.items() if k not in ("running", "note")}
        return self.close({**first, "complete": False, "frames_done": _rows(self.path), "error": error})

    def __enter__(self) -> ResultFolder:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: object) -> None:
        if exc_type is not None:
            self.abandon(f"{exc_type.__name__}: {exc}")
        else:
            self.close()


def _carry(old: Path, new: Path, names: Sequence[str]) -> None:
    """Hard-link (else copy) the files ``names`` of ``old`` into ``new``; ``old`` keeps them."""
    for name in names:
        src = old / name
        if src.is_file():
            try:
                os.link(src, new / name)
            except OSError:
                with _fs("copy", src):
                    shutil.copy2(src, new / name)


_open_folders: contextvars.ContextVar[list[ResultFolder] | None] = contextvars.ContextVar("humim_result_folders",
                                                                                           default=None)
F = TypeVar("F", bound=Callable[..., Any])


def closes_result_folders(fn: F) -> F:
    """Decorator: every :class:`ResultFolder` opened during a call of ``fn`` and still open when it ends
    (an error raised between opening and writing the final summary) is closed, so its lock is released
    and its folder settled (a run that wrote no frame changes nothing) at once, not when the traceback
    is freed."""
    @functools.wraps(fn)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        token = _open_folders.set([])
        error = None
        try:
            return fn(*args, **kwargs)
        except BaseException as e:
            error = f"{type(e).__name__}: {e}"
            raise
        finally:
            opened = _open_folders.get() or []
            _open_folders.reset(token)
            for folder in opened:
                folder.abandon(error or "the run ended without writing its summary")

    return wrapper  # type: ignore[return-value]


# ---------------------------------------------------------------------------------------------- reading
@dataclass
class ResultStatus:
    """What :func:`check_result` found.

    Attributes:
        folder: the result folder.
        complete: summary.json says complete and counts poses.csv's rows.
        rows: complete rows in poses.csv.
        frames_total: the clip's frame count per summary.json (None when it does not say).
        problem: why the result is not complete (one sentence), "" when it is.
    """

    folder: Path
    complete: bool
    rows: int
    frames_total: int | None
    problem: str = ""


def _of_total(rows: int, total: Any) -> str:
    return f"{rows} frame(s) of {total}" if isinstance(total, int) and not isinstance(total, bool) else \
        f"{rows} frame(s) of an unknown total"


def result_status(folder: str | Path) -> ResultStatus:
    """Whether a result folder is complete, and if not, why (see the module docstring)."""
    folder = Path(folder)
    poses = folder / POSES_CSV
    s = _summary(folder) if folder.is_dir() else None
    if not poses.is_file():
        if previous_path(folder).exists() and not folder.exists():
            raise ClipError(f"no result at {folder}: a run was stopped while replacing it; the earlier result is in "
                            f"{previous_path(folder)} (the next humim track --out {folder} puts it back)")
        if s is not None and "running" in s:
            who = running_holder(folder)
            state = f"is being written by a humim run ({who})" if who else \
                "was being written by a run that stopped before its first frame"
            raise IncompleteResult(f"{folder} {state}: no poses.csv yet")
        if s is not None and s.get("complete") is not True:
            raise IncompleteResult(f"{folder}: the run stopped before its first frame "
                                   f"({s.get('error') or 'no error recorded'}): no poses.csv")
        raise ClipError(f"no result: {poses} does not exist")
    rows = count_rows(poses)
    total = s.get("frames_total") if s else None
    total = total if isinstance(total, int) and not isinstance(total, bool) else None
    if s is None:
        problem = (f"{folder} has no summary.json: not a finished humim result (a run stopped before it ended, or "
                   f"poses.csv copied alone); {_of_total(rows, None)}")
    elif "running" in s:
        run = s["running"] if isinstance(s["running"], dict) else {}
        who = running_holder(folder)
        problem = (f"{folder} is still being written by a humim run ({who}): {rows} frame(s) so far" if who else
                   f"{folder}: the run that wrote it (pid {run.get('pid', '?')}, started {run.get('started', '?')}) "
                   f"stopped without finishing (killed?); {_of_total(rows, total)}")
    elif s.get("complete") is not True:
        why = s.get("error") or ("no error recorded" if "complete" in s else "summary.json has no 'complete': true")
        problem = f"{folder} is incomplete ({why}): {_of_total(rows, total)}"
    elif s.get("frames_done") != rows:
        problem = (f"{folder}: summary.json says {s.get('frames_done')} frame(s) were tracked but poses.csv has "
                   f"{rows} row(s): they do not belong together (an edited or copied file?)")
    else:
        return ResultStatus(folder, True, rows, total)
    return ResultStatus(folder, False, rows, total, problem)


def check_result(folder: str | Path, *, allow_incomplete: bool = False) -> ResultStatus:
    """:func:`result_status`, refused with one line unless complete: IncompleteResult, or with
    ``allow_incomplete`` a HumimWarning saying how many frames of how many the result has.

    Raises:
        IncompleteResult: the result is not complete (and ``allow_incomplete`` is False), or has no frame.
        ClipError: no poses.csv, or an unreadable summary.json.
    """
    st = result_status(folder)
    if st.problem:
        if not allow_incomplete:
            raise IncompleteResult(f"{st.problem}; --allow-incomplete uses it anyway")
        warnings.warn(f"{st.problem}; used anyway (--allow-incomplete)", HumimWarning, stacklevel=2)
    return st


__all__ = [
    "DERIVED_FILES",
    "RESULT_FILES",
    "ResultFolder",
    "ResultStatus",
    "check_result",
    "count_rows",
    "holds_result",
    "incomplete_path",
    "lock_path",
    "result_status",
    "running_holder",
    "staging_path",
]
