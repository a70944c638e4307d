"""The files a run writes: ``check_out`` (what a run checks of ``out`` before it starts),
``Output`` (the files of one run, locked, written aside and moved into place when an
existing file is to be replaced), ``frames_note`` (where a stopped run's frames are) and
``resume_destination``. An existing file is never destroyed without ``overwrite``."""
from __future__ import annotations

import contextlib
import os
from pathlib import Path

from ..filesafety import (Busy, WriteLock, busy_message, check_output_path, lock_holder,
                          partial_path)
from ..io.h5md import read_trajectory


def _holds(path) -> str:
    """What an existing file holds, in words (for the refusal to overwrite it)."""
    try:
        t = read_trajectory(path)
        return f"a jaxsph trajectory of {t.n_frames} frames (run {t.status})"
    except Exception:  # noqa: BLE001 - any unreadable file: say so, still refuse
        return f"{os.path.getsize(path)} bytes that are not a readable jaxsph trajectory"


def _exists(path) -> FileExistsError:
    return FileExistsError(f"{path} exists and holds {_holds(path)}: pass --overwrite "
                           "(overwrite=True) or choose another --out")


#: ``/parameters`` 'extra' key of a file written aside (``<stem>.partial.h5``) to replace
#: another: ``{"name": the file it is moved onto when its run completes, "replaces": that
#: file's [size, mtime_ns] when the run began (None: there was none)}``. ``resume`` of the
#: file in place honours it: the completed run is moved there, as ``--overwrite`` promised.
STAGED_FOR = "staged_for"


def _identity(path):
    """[size, mtime_ns] of a non-empty file, else None (missing, or empty: a lock's file)."""
    try:
        st = os.stat(path)
    except FileNotFoundError:
        return None
    return [st.st_size, st.st_mtime_ns] if st.st_size else None


def same_path(a, b) -> bool:
    a, b = Path(a), Path(b)
    if a.exists() and b.exists():
        return os.path.samefile(a, b)
    return Path(os.path.abspath(a)) == Path(os.path.abspath(b))


def _precious(path):
    """What ``path`` (a staging file about to be written) holds when writing it would lose
    something — the frames of a run that a message told the user to resume, or a file that
    is not a jaxsph trajectory — in words; None when it is missing, empty, or a trajectory
    without frames. ``Busy`` when another run holds it."""
    path = Path(path)
    holder = lock_holder(path)
    if holder is not None:
        raise Busy(busy_message(path, holder))
    try:
        if not path.stat().st_size:
            return None
        if read_trajectory(path).n_frames == 0:
            return None
    except FileNotFoundError:
        return None
    except Exception:  # noqa: BLE001 - unreadable: not ours to destroy
        pass
    return _holds(path)


def _kept(staging, target, holds) -> FileExistsError:
    """The refusal to write a run to ``staging`` (``target``'s partial file) that holds
    something (see ``_precious``)."""
    try:
        status = read_trajectory(staging).status
    except Exception:  # noqa: BLE001
        status = None
    why = (f"the new run would be written to {staging} first (and moved onto {target} when "
           f"it completes), but {staging} holds {holds}")
    if status in ("killed", "failed", "interrupted"):
        return FileExistsError(
            f"{why}, left by a run of {target} that did not complete: continue that run with "
            f"jaxsph run --resume {staging} (it is moved onto {target} when it completes), "
            f"or move or delete {staging} yourself, then run this again")
    if status == "completed":
        return FileExistsError(
            f"{why}, a completed run that was never moved onto {target}: move it there "
            f"yourself (mv {staging} {target}) or delete it, then run this again")
    return FileExistsError(f"{why}: move or delete {staging} yourself, then run this again")


def _check_staging(staging, target) -> None:
    """``FileExistsError`` (or ``Busy``) if a run of ``target`` may not write ``staging``."""
    holds = _precious(staging)
    if holds is not None:
        raise _kept(staging, target, holds)


def landing_of(source, extra, overwrite: bool = False):
    """The file ``source`` is moved onto when its resumed run completes: for a
    ``<stem>.partial.h5`` written aside to replace ``<stem>.h5`` (its ``STAGED_FOR``
    record), that file; else None. ``FileExistsError`` if that file has changed since the
    staged run began (another run wrote it), unless ``overwrite``."""
    record = (extra or {}).get(STAGED_FOR)
    if not isinstance(record, dict) or not isinstance(record.get("name"), str):
        return None
    source = Path(source)
    landing = source.with_name(Path(record["name"]).name)
    if landing.name == source.name or not source.name.startswith(landing.stem + ".partial"):
        return None  # a copy under another name: an ordinary file
    now = _identity(landing)
    if not overwrite and now is not None and now != record.get("replaces"):
        raise FileExistsError(
            f"{source} was written to replace {landing} (a run under --overwrite), but "
            f"{landing} has changed since (it now holds {_holds(landing)}): pass --out NEW.h5 "
            f"to continue the run into a new file, or --overwrite to replace {landing} with "
            "it when it completes")
    return landing


def check_out(out, overwrite: bool = False, source=None) -> Path:
    """Check now what ``simulate(..., out=out, overwrite=overwrite)`` checks before it runs:
    ``out`` is a possible trajectory file name (not a folder, ``.h5``, a writable folder),
    no other run writes it, and it does not exist unless ``overwrite`` — and then its
    ``<stem>.partial.h5``, where the run is written first, holds nothing a run could lose
    (the frames of an earlier run that did not complete: resume that, or move it away).
    ``source``: the file a resumed run continues (it may be that partial file). Returns the
    Path."""
    path = check_output_path(out)
    holder = lock_holder(path)
    if holder is not None:
        raise Busy(busy_message(path, holder))
    if path.exists() and path.stat().st_size > 0:
        if not overwrite:
            raise _exists(path)
        staging = partial_path(path)
        if source is None or not same_path(staging, source):
            _check_staging(staging, path)
    return path


class Output:
    """The files a run writes, locked for the run (see ``simulate``'s ``overwrite``).

    ``target``: the trajectory written (``out``); ``path``: the file frames go to —
    ``target``, or with ``aside`` its ``<stem>.partial.h5``, moved onto ``target`` when the
    run completes; ``final``: where the completed file ends up — ``target``, or for a
    ``<stem>.partial.h5`` resumed in place the ``<stem>.h5`` it was written to replace
    (``STAGED_FOR``). ``staged``: the ``STAGED_FOR`` record the file carries (None when
    ``path`` is ``final``). ``staging``: where a continued file is copied first.
    """

    def __init__(self, out, overwrite: bool, continue_from=None):
        self.target = check_output_path(out)
        # The lock opens the file itself, before the writer exists: make its folder first
        # (``runs/`` on a fresh clone; check_output_path said it can be made).
        self.target.parent.mkdir(parents=True, exist_ok=True)
        self.locks = []
        self.created = []  # files made (empty) for their lock: removed if still empty
        self.completed = False
        try:
            self._claim(overwrite, continue_from)
        except BaseException:
            self.release()
            raise

    def _lock_new(self, path) -> None:
        """Lock ``path``, creating it; ``FileExistsError``/``Busy`` if it appears meanwhile."""
        existed = path.exists()
        try:
            self.locks.append(WriteLock(path, create=True if existed else "exclusive"))
        except FileExistsError:  # another run has just created it
            holder = lock_holder(path)
            raise (Busy(busy_message(path, holder)) if holder else _exists(path)) from None
        if not existed:
            self.created.append(path)

    def _claim(self, overwrite, continue_from):
        target = self.target
        self.staging = partial_path(target)
        self.final = target
        source = None if continue_from is None else Path(continue_from[0])
        same = source is not None and target.exists() and os.path.samefile(source, target)
        onto = None  # continuing X.partial.h5 with out=X.h5: in place, then moved there
        if source is not None and not same and same_path(self.staging, source):
            if not overwrite:
                check_out(target)  # Busy if a run writes it, else FileExistsError
            onto, target = target, source
            self.target, self.staging, same = target, partial_path(target), True
        if source is not None:  # no run may write the source while it is copied
            self.locks.append(WriteLock(source, write=same))
        if same:
            traj = read_trajectory(source)
            n, frame = traj.n_frames, continue_from[1]
            last = frame in (-1, n - 1)
            if not last and not overwrite:
                raise ValueError(
                    f"resuming {source} in place from frame {frame} would drop its frames "
                    f"{frame % n + 1}…{n - 1}: pass --out NEW.h5 to write the continued run "
                    f"to a new file, or --overwrite to replace {source} once the run completes")
            self.aside = not last
            landing = onto or landing_of(source, traj.extra, overwrite)
            if landing is not None:  # a staged run resumed: it ends up where it was meant to
                self.final = landing
                if landing.exists() and landing.stat().st_size > 0:
                    self.locks.append(WriteLock(landing))
                else:
                    self._lock_new(landing)
        elif target.exists() and target.stat().st_size > 0:
            if not overwrite:
                check_out(target)  # Busy if a run writes it, else FileExistsError
            self.locks.append(WriteLock(target))
            self.aside = True
        else:
            self._lock_new(target)
            self.aside = False
        if self.aside:  # the run's own file: never over one a message pointed to
            _check_staging(self.staging, target)
        elif source is not None and _precious(self.staging) is not None:
            # only a scratch copy, moved onto target at once: leave that file be
            self.staging = target.with_name(f"{target.stem}.partial-{os.getpid()}{target.suffix}")
        if self.aside or source is not None:
            self.locks.append(WriteLock(self.staging, create=True))
        self.path = self.staging if self.aside else target
        self.staged = None
        if self.path != self.final:
            self.staged = {"name": self.final.name, "replaces": _identity(self.final)}

    @property
    def elsewhere(self) -> bool:
        """The frames go to another file than the one the completed run ends up in."""
        return self.path != self.final

    def complete(self) -> None:
        if self.aside:
            os.replace(self.path, self.target)
        if self.final != self.target:
            os.replace(self.target, self.final)
        self.path = self.final
        self.completed = True

    def release(self) -> None:
        for lock in self.locks:
            lock.release()
        self.locks = []
        for path in self.created:
            if not self.completed or path != self.final:
                with contextlib.suppress(OSError):
                    if not path.stat().st_size:
                        path.unlink()
        self.created = []


def frames_note(output, n_frames: int) -> str:
    """Where the frames of a stopped run are, for its error message."""
    if output is None:
        return ""
    where = (f"Frames 0…{n_frames - 1} are in {output.path}" if n_frames
             else f"No frame was written to {output.path}")
    if output.elsewhere and n_frames:
        where += (f" ({output.final} is unchanged; resume with jaxsph run --resume "
                  f"{output.path}, which moves it onto {output.final} when it completes)")
    elif output.elsewhere:
        where += f" ({output.final} is unchanged)"
    return where + "."


def resume_destination(path, out=None) -> Path:
    """The file ``resume(path, out=out)`` leaves the completed run in: ``out``, else
    ``path`` itself — or, for a ``<stem>.partial.h5`` left by a run under ``overwrite``,
    the ``<stem>.h5`` it is moved onto (its pictures go next to that). Reads only the
    file's metadata; ``resume`` itself checks the rest."""
    path = Path(path)
    if out is not None and not same_path(out, path):
        return Path(out)
    try:
        extra = read_trajectory(path).extra
    except Exception:  # noqa: BLE001 - resume says what is wrong with it
        return path
    # (a changed <stem>.h5 is refused by resume without overwrite: then nothing moves)
    landing = landing_of(path, extra, overwrite=True)
    return path if landing is None else landing
