"""Safety of trajectory files: safe opening, write locks, output paths, repair (below every
layer: the H5MD reader and writer, the run driver and the particle importers use it).

- ``open_h5``: open an HDF5 file for reading without ever hanging. A complete file is
  opened plainly (HDF5 checks its length against the end-of-file address the superblock
  records, so a cut-short copy fails at once); a file flagged as still being written (a live
  run, or a killed one) is opened in SWMR mode with a bounded number of metadata re-reads
  (HDF5's default, 100 with exponential back-off, waits for hours on a truncated file).
- ``WriteLock``: an advisory lock held by a run on the file it writes (Linux open-file-
  description locks: the kernel drops them when the process dies, so a killed run leaves
  no stale lock; they do not interfere with HDF5's own ``flock`` nor with SWMR readers).
  A second lock whose offset encodes the writer's pid lets another process name it.
- ``check_output_path``, ``partial_path``: where a run may write.
- ``repair``: rewrite a killed run's file so that plain ``h5py.File(path, "r")`` opens it.

It imports nothing from jaxsph: it sits below every layer.
"""
from __future__ import annotations

import contextlib
import ctypes
import ctypes.util
import errno
import fcntl
import glob
import os
import struct
from pathlib import Path

import h5py

#: Metadata re-reads an SWMR reader makes before giving up (HDF5's own default is 100 with
#: exponential back-off; 24 waits at most a few tens of milliseconds per object).
SWMR_READ_ATTEMPTS = 24
#: Suffixes accepted for trajectory files.
SUFFIXES = (".h5", ".hdf5", ".h5md")
_SIGNATURE = b"\x89HDF\r\n\x1a\n"


# ----------------------------------------------------------------------------- reading
def superblock(path) -> dict | None:
    """Version, status flags and stored end-of-file address of an HDF5 file's superblock
    (versions 2 and 3, as jaxsph writes; None for other files)."""
    try:
        with open(path, "rb") as fh:
            for base in (0, 512, 1024, 2048, 4096):
                fh.seek(base)
                head = fh.read(48)
                if head[:8] == _SIGNATURE:
                    break
            else:
                return None
    except OSError:
        return None
    version = head[8]
    if version not in (2, 3) or len(head) < 12 + 4 * head[9]:
        return {"version": version}
    o = head[9]
    addr = [int.from_bytes(head[12 + i * o:12 + (i + 1) * o], "little") for i in range(3)]
    return {"version": version, "flags": head[11], "eof": addr[0] + addr[2]}


def _hdf5_library():
    """The HDF5 C library h5py uses (for the one setting h5py does not wrap), or None."""
    here = Path(h5py.__file__).parent
    names = sorted(glob.glob(str(here.parent / "h5py.libs" / "libhdf5-*.so*"))
                   + glob.glob(str(here / ".dylibs" / "libhdf5.*dylib")))
    names = [n for n in names if "_hl" not in Path(n).name]
    if not names:  # an h5py built against a system HDF5: the one the loader would pick
        try:
            with open("/proc/self/maps") as maps:
                names = sorted({line.split()[-1] for line in maps
                                if "/libhdf5." in line or "/libhdf5-" in line})
        except OSError:
            pass
        names = [n for n in names if "_hl" not in Path(n).name] or [ctypes.util.find_library("hdf5")]
    for name in names:
        if name:
            try:
                lib = ctypes.CDLL(name)
                lib.H5Pset_metadata_read_attempts.argtypes = [ctypes.c_int64, ctypes.c_uint]
                return lib
            except (OSError, AttributeError):
                continue
    return None


_LIB = []


def _swmr_open(path) -> h5py.File:
    fapl = h5py.h5p.create(h5py.h5p.FILE_ACCESS)
    fapl.set_libver_bounds(h5py.h5f.LIBVER_LATEST, h5py.h5f.LIBVER_LATEST)
    fapl.set_file_locking(False, True)
    if not _LIB:
        _LIB.append(_hdf5_library())
    if _LIB[0] is not None:
        _LIB[0].H5Pset_metadata_read_attempts(fapl.id, SWMR_READ_ATTEMPTS)
    fid = h5py.h5f.open(os.fsencode(str(path)), h5py.h5f.ACC_RDONLY | h5py.h5f.ACC_SWMR_READ,
                        fapl=fapl)
    return h5py.File(fid)


def truncated_message(path, size: int, stored: int) -> str:
    return (f"{path} is truncated ({size} of {stored} bytes; the copy or the disk was cut "
            f"short): copy it again from the original, or resume from that")


def damaged_message(path, error) -> str:
    size = os.path.getsize(path) if os.path.exists(path) else 0
    return (f"{path} is damaged or truncated (HDF5 cannot read it: {error}; the file holds "
            f"{size} bytes — was the copy or the disk cut short?)")


def is_flagged(path) -> bool:
    """True if the file's superblock says it is open for writing (a live or killed writer)."""
    sb = superblock(path)
    return bool(sb and sb.get("flags"))


@contextlib.contextmanager
def open_h5(path):
    """Open HDF5 file ``path`` for reading (see the module doc): fails within moments with
    a message naming the file if it is truncated or damaged; HDF5 errors raised while
    reading inside the ``with`` block become such an ``OSError`` too."""
    path = Path(path)
    if path.is_dir():  # HDF5's own message is several lines of C error fields
        raise IsADirectoryError(f"{path} is a folder, not a trajectory file: give the .h5 "
                                "file a run wrote (e.g. runs/dambreak.h5)")
    try:
        f = h5py.File(path, "r", libver="latest", locking=False)
    except OSError as e:
        text = str(e)
        if "file signature not found" in text:
            raise OSError(f"cannot read {path}: not an HDF5 file (no HDF5 signature in its "
                          f"{os.path.getsize(path)} bytes); give the .h5 file a run wrote"
                          ) from None
        if "truncated file" in text:
            sb = superblock(path) or {}
            raise OSError(truncated_message(path, os.path.getsize(path),
                                            sb.get("eof", 0))) from None
        if "already open for write" not in text:
            raise OSError(f"cannot read {path} as an HDF5 file: {e}") from None
        sb = superblock(path) or {}
        if sb.get("eof") and os.path.getsize(path) < sb["eof"]:
            raise OSError(truncated_message(path, os.path.getsize(path), sb["eof"])) from None
        try:
            f = _swmr_open(path)
        except (OSError, RuntimeError) as e2:
            raise OSError(damaged_message(path, e2)) from None
    try:
        yield f
    except RuntimeError as e:
        raise OSError(damaged_message(path, e)) from None
    except (OSError, KeyError) as e:
        if "Unable to" in str(e) or "checksum" in str(e) or "addr overflow" in str(e):
            raise OSError(damaged_message(path, e)) from None
        raise
    finally:
        with contextlib.suppress(Exception):
            f.close()


def chunks_present(dataset, n: int, size: int) -> int:
    """How many of the first ``n`` entries (one HDF5 chunk each) of ``dataset`` lie wholly
    inside a file of ``size`` bytes (a cut-short copy of a killed run's file reads zeros
    beyond its end)."""
    for i in range(n):
        try:
            info = dataset.id.get_chunk_info_by_coord((i,) + (0,) * (dataset.ndim - 1))
        except Exception:
            return i
        if info.byte_offset is None or info.byte_offset + info.size > size:
            return i
    return n


# ----------------------------------------------------------------------------- locking
_MUTEX = 1 << 40      # the byte every writer locks (far beyond any real file's end)
_PID_TAG = 1 << 41    # + pid: one more locked byte whose offset names the holder's pid
_OFD = hasattr(fcntl, "F_OFD_SETLK")


def _flock_struct(kind, start, length):
    return struct.pack("hhqqi4x", kind, os.SEEK_SET, start, length, 0)


def _setlk(fd, kind, start, length) -> bool:
    try:
        fcntl.fcntl(fd, fcntl.F_OFD_SETLK, _flock_struct(kind, start, length))
        return True
    except OSError as e:
        if e.errno in (errno.EAGAIN, errno.EACCES):
            return False
        raise


def _getlk(fd, kind, start, length):
    got = fcntl.fcntl(fd, fcntl.F_OFD_GETLK, _flock_struct(kind, start, length))
    ltype, _, lstart, _, _ = struct.unpack("hhqqi4x", got)
    return None if ltype == fcntl.F_UNLCK else lstart


def lock_holder(path):
    """(pid or 0 if unknown, 'written'|'read') of a jaxsph run holding a lock on ``path``,
    or None when no run holds one (or the file does not exist)."""
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:
        return None
    try:
        if _OFD:
            if _getlk(fd, fcntl.F_WRLCK, _MUTEX, 1) is None:
                return None
            writing = _getlk(fd, fcntl.F_RDLCK, _MUTEX, 1) is not None
            tag = _getlk(fd, fcntl.F_WRLCK, _PID_TAG, 1 << 32)
            return (tag - _PID_TAG if tag is not None else 0), ("written" if writing else "read")
        try:  # elsewhere: a plain flock, without a pid
            fcntl.flock(fd, fcntl.LOCK_SH | fcntl.LOCK_NB)
            return None
        except OSError:
            return 0, "written"
    finally:
        os.close(fd)


def busy_message(path, holder) -> str:
    pid, how = holder
    who = f"pid {pid}" if pid else "pid unknown"
    if how == "written":
        return f"{path} is being written by another jaxsph run ({who})"
    return f"{path} is being read by another jaxsph run that resumes from it ({who})"


class Busy(OSError):
    """Another jaxsph run holds the file (the message names the file and the pid)."""

    def __init__(self, message: str):
        super().__init__(errno.EBUSY, message)

    def __str__(self):
        return self.strerror


class WriteLock:
    """A lock on ``path`` held until ``release`` (or the process ends).

    Args:
        path: the file. write: exclusive (a run writes it) or shared (a run reads it to
            resume from). create: create the file if missing; 'exclusive': it must not
            exist yet (``FileExistsError``).

    Raises ``OSError`` "FILE is being written by another jaxsph run (pid N)" when another
    run holds a conflicting lock.
    """

    def __init__(self, path, *, write: bool = True, create=False):
        self.path = Path(path)
        flags = os.O_RDWR if write else os.O_RDONLY
        if create:
            flags |= os.O_CREAT | (os.O_EXCL if create == "exclusive" else 0)
        self.fd = os.open(self.path, flags, 0o644)
        try:
            kind = fcntl.F_WRLCK if write else fcntl.F_RDLCK
            if _OFD:
                ok = _setlk(self.fd, kind, _MUTEX, 1)
                if ok:
                    _setlk(self.fd, kind, _PID_TAG + os.getpid(), 1)
            else:
                try:
                    fcntl.flock(self.fd, (fcntl.LOCK_EX if write else fcntl.LOCK_SH) | fcntl.LOCK_NB)
                    ok = True
                except OSError:
                    ok = False
            if not ok:
                raise Busy(busy_message(self.path, lock_holder(self.path) or (0, "written")))
        except BaseException:
            os.close(self.fd)
            raise

    def release(self) -> None:
        if self.fd is not None:
            os.close(self.fd)  # the kernel drops the locks with the last descriptor
            self.fd = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.release()


# ----------------------------------------------------------------------------- output paths
def partial_path(out) -> Path:
    """Where a run writes before its file is moved onto ``out``: ``<stem>.partial<suffix>``."""
    out = Path(out)
    return out.with_name(f"{out.stem}.partial{out.suffix or '.h5'}")


def check_output_path(out, what: str = "--out") -> Path:
    """``out`` as a Path, after checking it can be a trajectory file: not a folder, a
    ``.h5``-like name, a parent folder that exists (or can be made) and is writable."""
    path = Path(out).expanduser()
    if path.is_dir():
        raise ValueError(f"{what} {out} is a folder: give a file name such as "
                         f"{path / 'run.h5'}")
    if path.suffix.lower() not in SUFFIXES:
        raise ValueError(f"{what} {out}: a trajectory file name ends in "
                         f"{' or '.join(SUFFIXES)} (e.g. {path.with_suffix('.h5')})")
    parent = path.parent
    existing = parent
    while not existing.exists() and existing != existing.parent:
        existing = existing.parent
    if not existing.is_dir():
        raise ValueError(f"{what} {out}: {existing} is a file, not a folder")
    if not os.access(existing, os.W_OK | os.X_OK):
        raise PermissionError(f"{what} {out}: the folder {existing} is not writable")
    return path


def repair(path) -> Path:
    """Rewrite a killed run's file (flagged 'open for write') through a copy, so that any
    HDF5 reader opens it; refuses while a live run writes it. Returns the path."""
    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"{path} does not exist")
    if not is_flagged(path):
        # 'nothing to repair' only for a readable, complete HDF5 file: a folder, another
        # kind of file or a cut-short copy is an error that says what the file is
        with open_h5(path):
            pass
        sb = superblock(path) or {}
        if sb.get("eof") and os.path.getsize(path) < sb["eof"]:
            raise OSError(truncated_message(path, os.path.getsize(path), sb["eof"]))
        return path
    tmp = partial_path(path).with_name(partial_path(path).stem + ".repair" + path.suffix)
    with WriteLock(path):
        with WriteLock(tmp, create=True) as lock:
            try:
                with open_h5(path) as src, h5py.File(tmp, "w", libver="latest",
                                                      locking=False) as dst:
                    for name in src:
                        src.copy(src[name], dst, name=name)
                    for key, value in src.attrs.items():
                        dst.attrs[key] = value
                os.replace(tmp, path)
            except BaseException:
                with contextlib.suppress(OSError):
                    os.unlink(tmp)
                raise
            finally:
                lock.release()
    return path


#: A run stops (cleanly, with its summary written) when less than this many bytes, plus the
#: size of what it is about to write, are free on the disk or below the file-size limit.
MIN_FREE_BYTES = 1 << 18


def room_left(path) -> int:
    """Bytes that can still be written to file ``path``: free disk space for the user,
    and the process's file-size limit (``ulimit -f``) less the file's size."""
    path = Path(path)
    st = os.statvfs(path.parent if not path.exists() else path)
    room = st.f_bavail * st.f_frsize
    try:
        import resource

        soft, _ = resource.getrlimit(resource.RLIMIT_FSIZE)
        if soft != resource.RLIM_INFINITY:
            room = min(room, soft - (path.stat().st_size if path.exists() else 0))
    except (ImportError, OSError, ValueError):
        pass
    return room


def check_room(path, nbytes: int) -> None:
    """``OSError`` (ENOSPC) if fewer than ``nbytes + MIN_FREE_BYTES`` bytes can be written."""
    room = room_left(path)
    if room < nbytes + MIN_FREE_BYTES:
        raise OSError(errno.ENOSPC, f"No space left: {max(room, 0)} bytes free for {path}, "
                      f"{nbytes + MIN_FREE_BYTES} needed")


def disk_full(error) -> bool:
    """True for an error that means the disk (or the file-size limit) is full."""
    seen = set()
    while error is not None and id(error) not in seen:
        seen.add(id(error))
        if getattr(error, "errno", None) in (errno.ENOSPC, errno.EFBIG, errno.EDQUOT):
            return True
        text = str(error).lower()
        if ("no space left" in text or "file too large" in text or "errno = 28" in text
                or "errno = 27" in text or "quota" in text):
            return True
        error = error.__cause__ or error.__context__
    return False

