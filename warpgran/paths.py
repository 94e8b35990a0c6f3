"""Every file a run writes, planned and checked before anything is written; temporary files; the writer lock.

``plan_run`` lists the files of one ``warpgran run`` by role::

    out         OUT.h5             the run file (frames, status)
    xdmf        OUT.xdmf           ParaView sidecar, rewritten when the run file closes
    lastgood    OUT.lastgood.h5    the last state that passed the checks, written if the run fails
    checkpoint  OUT.ckpt.h5        (or --checkpoint) every --checkpoint-every steps and on SIGINT/SIGTERM
    rrd         --rrd PATH         Rerun recording
    lock        <each of out, checkpoint, rrd>.lock   held while the run writes (see RunLock)

and refuses (:class:`PathError`, one line) a plan in which two roles share a file (also through a hard link), a
written file is an input (the scene file), a written path is a directory, a symbolic link or another non-regular
file, a directory is missing or not writable, or a file exists that the run would overwrite without ``--force``
(with ``--resume`` the run file, its sidecars and the checkpoint are the run's own). Temporary files
(``.NAME.XXXXXXXX.tmp`` beside their target, :func:`atomic_file`) are created with ``O_EXCL`` under random names and
renamed over the target, so that a link planted at a predictable name is never followed.
"""

from __future__ import annotations

import contextlib
import errno
import fcntl
import json
import math
import os
import socket
import stat
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

LOCK_MAGIC = "warpgran-lock/1"


class PathError(ValueError):
    """A run's files cannot be written as planned (exit status 2); ``str(err)`` is one line."""


class LockedError(RuntimeError):
    """Another process writes the same file (exit status 4); ``str(err)`` names it."""


def _key(p: Path) -> str:
    """A path's identity for comparison: its directory resolved (links followed), its own name kept."""
    return os.path.join(os.path.realpath(p.parent), p.name)


@dataclass
class RunPaths:
    """The files a run reads and writes, by role (None: not written)."""

    out: Path | None = None
    xdmf: Path | None = None
    lastgood: Path | None = None
    checkpoint: Path | None = None
    rrd: Path | None = None
    scene: Path | None = None
    resume: bool = False
    force: bool = False
    locks: list[Path] = field(default_factory=list)

    def writes(self) -> dict[str, Path]:
        """Role -> path of every file the run may write (lock files included)."""
        w = {r: getattr(self, r) for r in ("out", "xdmf", "lastgood", "checkpoint", "rrd")
             if getattr(self, r) is not None}
        w.update({f"lock of {p.name}": p for p in self.locks})
        return w

    def describe(self) -> str:
        """One line: the files the run writes."""
        return ", ".join(f"{r} {p}" for r, p in self.writes().items() if not r.startswith("lock")) or "no file"


def lock_path(p: Path) -> Path:
    return p.with_name(p.name + ".lock")


def plan_run(*, scene: str | Path, out: str | Path | None, checkpoint: str | Path | None = None,
             rrd: str | Path | None = None, checkpoint_every: int | None = None, resume: bool = False,
             force: bool = False, inputs: dict | None = None) -> RunPaths:
    """The checked plan of a run's files (see the module docstring); raises PathError. ``inputs``: other files
    the run reads, {what: path} (e.g. {"the prepared state (--from)": "bed.h5"}), which no output may be."""
    if out is not None and (str(out).endswith(os.sep) or Path(out).is_dir()):
        raise PathError(f"--out {out}: is a directory; give a file name, e.g. --out {Path(out) / 'run.h5'}")
    outp = Path(out) if out is not None else None
    ck = Path(checkpoint) if checkpoint else (outp.with_suffix(".ckpt.h5") if outp is not None else None)
    if checkpoint_every and ck is None:
        raise PathError("--checkpoint-every needs --out (the checkpoint is OUT.ckpt.h5) or --checkpoint PATH")
    if resume and ck is None:
        raise PathError("--resume: give --out (the checkpoint OUT.ckpt.h5 is read) or --checkpoint PATH")
    plan = RunPaths(out=outp, checkpoint=ck, rrd=Path(rrd) if rrd else None, scene=Path(scene),
                    resume=resume, force=force)
    if outp is not None:
        plan.xdmf, plan.lastgood = outp.with_suffix(".xdmf"), outp.with_suffix(".lastgood.h5")
    plan.locks = [lock_path(p) for p in (plan.out, plan.checkpoint, plan.rrd) if p is not None]
    ins = {"the scene file": plan.scene, **{k: Path(v) for k, v in (inputs or {}).items() if v is not None}}
    check_writes(plan.writes(), inputs=ins, force=force,
                 own=("out", "xdmf", "lastgood", "checkpoint") if resume else (), resume_hint=True)
    if resume:
        if not ck.exists():
            raise PathError(f"--resume: no checkpoint {ck}")
        if not stat.S_ISREG(os.stat(ck).st_mode):
            raise PathError(f"--resume: checkpoint {ck} is not a regular file")
    return plan


def plan_outputs(outputs: dict, *, inputs: dict, force: bool = False) -> list[Path]:
    """Check the files a command other than ``run`` writes ({role: path}, e.g. {"out": "bed.h5"}) as
    :func:`plan_run` does (distinct, not an input, no link or directory, a writable directory, existing only
    with ``force``); returns their lock files (for :class:`RunLock`). Raises PathError."""
    outs = {r: Path(p) for r, p in outputs.items()}
    locks = [lock_path(p) for p in outs.values()]
    check_writes({**outs, **{f"lock of {p.name}": p for p in locks}},
                 inputs={k: Path(v) for k, v in inputs.items() if v is not None}, force=force)
    return locks


def check_writes(writes: dict, *, inputs: dict, force: bool, own=(), resume_hint: bool = False) -> None:
    """The checks of :func:`plan_run` on {role: path} written and {what: path} read; ``own``: roles that may
    exist without ``force`` (the run's own files on --resume); ``resume_hint``: the refusal of an existing
    run file or checkpoint mentions --resume."""
    seen: dict[str, str] = {}
    ins = {_key(p): what for what, p in inputs.items()}
    for role, p in writes.items():
        k = _key(p)
        if k in ins:
            raise PathError(f"{p} is {ins[k]} and would be {_role(role)}: give another path")
        if k in seen:
            raise PathError(f"{p} would be both {_role(seen[k])} and {_role(role)}: give distinct paths")
        seen[k] = role
    # hard links and other spellings of one file: compare inodes of what exists
    inodes: dict[tuple[int, int], tuple[bool, str]] = {}
    for is_input, role, p in ([(True, w, p) for w, p in inputs.items()]
                              + [(False, r, p) for r, p in writes.items()]):
        try:
            st = os.stat(p) if is_input else os.lstat(p)  # a written path that is a symbolic link: refused below
        except OSError:
            continue
        ino = (st.st_dev, st.st_ino)
        if ino in inodes:
            if is_input and inodes[ino][0]:  # two inputs may be one file
                continue
            raise PathError(f"{p} ({_role(role)}) is the same file as {inodes[ino][1]} (a hard link): give "
                            f"distinct paths")
        inodes[ino] = (is_input, f"{p} ({_role(role)})")

    for role, p in writes.items():
        _check_writable_target(role, p)
        if role.startswith("lock"):
            continue
        if not os.path.lexists(p):
            continue
        if not (role in own or force):
            what = "" if role == "out" else f" (the run's {role} file)" if role in _ROLE else f" ({role})"
            raise PathError(f"{p} exists{what}: use --force to overwrite it"
                            + (", --resume to continue the run" if resume_hint and role in ("out", "checkpoint")
                               else ""))


def _flag(role: str) -> str:
    if role.startswith("lock"):
        return "lock file"
    return {"out": "--out", "checkpoint": "--checkpoint", "rrd": "--rrd", "the scene file": "scene"}.get(role, role)


_ROLE = {"out": "the run file (--out)", "xdmf": "its XDMF sidecar (OUT.xdmf)",
         "lastgood": "its last-good sidecar (OUT.lastgood.h5)",
         "checkpoint": "the checkpoint (--checkpoint, default OUT.ckpt.h5)", "rrd": "the Rerun recording (--rrd)"}


def _role(role: str) -> str:
    return _ROLE.get(role, f"the {role}" if role.startswith("lock") else role)


def _check_writable_target(role: str, p: Path) -> None:
    """A written path: not a link, not a directory or other non-regular file, in a writable directory."""
    try:
        st = os.lstat(p)
    except FileNotFoundError:
        st = None
    except OSError as e:
        raise PathError(f"{_flag(role)} {p}: {e.strerror}") from None
    if st is not None:
        if stat.S_ISLNK(st.st_mode):
            raise PathError(f"{_flag(role)} {p}: is a symbolic link; warpgran writes no file through a link: "
                            f"give the path of its target ({os.path.realpath(p)})")
        if stat.S_ISDIR(st.st_mode):
            raise PathError(f"{_flag(role)} {p}: is a directory; give a file name")
        if not stat.S_ISREG(st.st_mode):
            raise PathError(f"{_flag(role)} {p}: is not a regular file")
    parent = p.parent if str(p.parent) else Path(".")
    if not parent.is_dir():
        raise PathError(f"{_flag(role)} {p}: directory {parent} does not exist")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise PathError(f"{_flag(role)} {p}: directory {parent} is not writable")


# --------------------------------------------------------------------------------------------------------------
# temporary files
# --------------------------------------------------------------------------------------------------------------
def packaged_file(name: str | Path, folder: Path, suffix: str = ".toml") -> Path | None:
    """An input given by path or by the name of a packaged file: ``name`` itself if it exists or has a directory
    part, else ``folder/name`` (``suffix`` added when missing) if that exists, else None (the caller's error
    names what is packaged)."""
    p = Path(name)
    if p.exists() or len(p.parts) != 1:
        return p
    cand = folder / (p.name if p.suffix == suffix else p.name + suffix)
    return cand if cand.exists() else None


@contextlib.contextmanager
def atomic_file(path: str | Path):
    """Write ``path`` atomically: yields a binary file object on a fresh temporary file in the same directory
    (``O_EXCL``, random name ``.NAME.XXXXXXXX.tmp``: a planted link is never followed), which is flushed, fsync'ed
    and renamed over ``path`` when the block ends normally, and removed when it raises."""
    path = Path(path)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent if str(path.parent) else ".")
    os.fchmod(fd, 0o666 & ~_umask())  # mkstemp's 0600 -> what open() would have given
    fh = os.fdopen(fd, "w+b")
    try:
        yield fh
        fh.flush()
        os.fsync(fh.fileno())
        fh.close()
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            fh.close()
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise


def _umask() -> int:
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def jsonable(x):
    """``x`` with what JSON cannot hold made plain: paths as strings, numpy values as lists or numbers, tuples as
    lists, and non-finite floats as None (JSON has no NaN or infinity)."""
    if isinstance(x, dict):
        return {k: jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [jsonable(v) for v in x]
    if isinstance(x, Path):
        return str(x)
    if hasattr(x, "tolist"):  # numpy arrays and scalars, made plain in turn (a numpy NaN too)
        return jsonable(x.tolist())
    if isinstance(x, float) and not math.isfinite(x):
        return None
    return x


def write_json(path: str | Path, data) -> None:
    """Write ``data`` (made plain by ``jsonable``) as indented JSON to ``path``, atomically (``atomic_file``)."""
    text = json.dumps(jsonable(data), indent=1)
    with atomic_file(path) as fh:
        fh.write(text.encode())


# --------------------------------------------------------------------------------------------------------------
# the writer lock
# --------------------------------------------------------------------------------------------------------------
class RunLock:
    """Exclusive ``flock`` on ``FILE.lock`` for each written file, held while a run writes; a second writer of
    any of these files gets :class:`LockedError` naming the first (pid, host, command, start time).

    The lock file holds one line (``warpgran-lock/1 pid=... host=... since=... cmd=...``) and is removed on
    release; a lock file left by a killed writer is not held and is taken over."""

    def __init__(self, paths):
        self.paths = [Path(p) for p in paths]
        self._fds: list[tuple[Path, int]] = []

    def __enter__(self):
        self.acquire()
        return self

    def __exit__(self, *exc):
        self.release()

    def acquire(self) -> None:
        try:
            for p in self.paths:
                self._fds.append((p, _take(p)))
        except BaseException:
            self.release()
            raise

    def release(self) -> None:
        while self._fds:
            p, fd = self._fds.pop()
            with contextlib.suppress(OSError):
                if os.path.samestat(os.fstat(fd), os.lstat(p)):
                    os.unlink(p)
            os.close(fd)


def _take(p: Path) -> int:
    for _ in range(10):
        try:
            fd = os.open(p, os.O_RDWR | os.O_CREAT | os.O_NOFOLLOW | os.O_CLOEXEC, 0o644)
        except OSError as e:
            if e.errno == errno.ELOOP:
                raise PathError(f"lock file {p} is a symbolic link: remove it") from None
            raise PathError(f"lock file {p}: {e.strerror}") from None
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = _read_holder(fd)
            os.close(fd)
            target = p.name[: -len(".lock")]
            raise LockedError(f"{p.parent / target} is being written by another warpgran process ({holder}): "
                              f"wait for it to end, or give another output path") from None
        try:
            same = os.path.samestat(os.fstat(fd), os.lstat(p))
        except FileNotFoundError:
            same = False
        if not same:  # released and removed by its holder between our open and our lock: try again
            os.close(fd)
            continue
        text = _read_holder(fd, raw=True)
        if text and not text.startswith(LOCK_MAGIC):
            os.close(fd)
            raise PathError(f"{p} exists and is not a warpgran lock file: move it away")
        line = (f"{LOCK_MAGIC} pid={os.getpid()} host={socket.gethostname()} "
                f"since={time.strftime('%Y-%m-%dT%H:%M:%S')} cmd={' '.join(sys.argv)[:300]}\n")
        os.ftruncate(fd, 0)
        os.pwrite(fd, line.encode(), 0)
        return fd
    raise LockedError(f"{p}: the lock kept changing hands: another warpgran process writes the same files")


def _read_holder(fd: int, raw: bool = False) -> str:
    try:
        text = os.pread(fd, 1024, 0).decode(errors="replace")
    except OSError:
        text = ""
    if raw:
        return text
    text = text.strip().removeprefix(LOCK_MAGIC).strip()
    return text or "holder unknown"


__all__ = ["PathError", "LockedError", "RunPaths", "plan_run", "plan_outputs", "check_writes", "atomic_file", "RunLock",
           "lock_path"]
