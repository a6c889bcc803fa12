"""Checks for every path a config names, made where the field is read — by `check`, `sim` and
`run` alike, before anything moves (#25).

A path field is one of two kinds: a file robotd *writes* (``drive.record``) or a directory it
*writes into* (``telemetry.log_dir``). Either must be creatable or already the right kind of
thing, writable, and never a FIFO, socket or device (opening a FIFO for writing blocks until a
reader comes, and ignores signals while it waits), nor under /proc, /sys or /dev (writing
there changes the kernel's state, not a log). Length limits are the kernel's (PATH_MAX 4096,
NAME_MAX 255 per component): past them ``open`` fails with ENAMETOOLONG *after* the mission.
Everything is decided from ``lstat`` and ``os.access``, never by opening the path.
"""

from __future__ import annotations

import errno
import os
import stat
from pathlib import Path

MAX_PATH = 4095  # PATH_MAX (4096) less the terminating NUL
MAX_NAME = 255  # NAME_MAX: one component
KERNEL_TREES = ("/proc", "/sys", "/dev")  # pseudo-filesystems: writing there is not writing a file
MAX_LINKS = 40  # symlinks followed on one path (Linux's MAXSYMLINKS): more is a loop


def _kind(mode: int) -> str:
    if stat.S_ISFIFO(mode):
        return "a FIFO"
    if stat.S_ISSOCK(mode):
        return "a socket"
    if stat.S_ISCHR(mode) or stat.S_ISBLK(mode):
        return "a device"
    if stat.S_ISDIR(mode):
        return "a directory"
    if stat.S_ISLNK(mode):
        return "a symlink"
    return "a regular file" if stat.S_ISREG(mode) else "not a regular file"


def _text_problem(raw: object) -> str | None:
    if not isinstance(raw, str) or not raw:
        return "expected a path (a non-empty string)"
    if "\x00" in raw:
        return "contains a NUL byte, which no path can hold"
    if any(ord(c) < 0x20 or ord(c) == 0x7F for c in raw):
        return "contains a control character; use a plain path"
    if len(raw.encode("utf-8", "surrogateescape")) > MAX_PATH:
        return f"is {len(raw)} characters long; a path is at most {MAX_PATH} bytes"
    long = next((c for c in raw.split("/") if len(c.encode("utf-8", "surrogateescape")) > MAX_NAME), None)
    if long is not None:
        return f"has a component of {len(long)} characters ({long[:20]}…); at most {MAX_NAME} bytes each"
    return None


def _resolved(p: Path) -> tuple[Path | None, str | None]:
    """The path with its symlinks resolved (strictly where it exists), or why it cannot be."""
    try:
        return Path(os.path.realpath(p, strict=False)), None
    except OSError as e:  # ELOOP on some Pythons
        return None, f"cannot be resolved ({e.strerror})"
    except (ValueError, RuntimeError) as e:
        return None, f"cannot be resolved ({e})"


def _in_kernel_tree(p: Path) -> str | None:
    s = str(p)
    for tree in KERNEL_TREES:
        if s == tree or s.startswith(tree + "/"):
            return f"is under {tree} (a kernel pseudo-filesystem, not a place for files)"
    return None


def _lstat(p: Path) -> os.stat_result | None | str:
    try:
        return os.lstat(p)
    except FileNotFoundError:
        return None
    except NotADirectoryError:
        return "has a part that is not a directory"
    except OSError as e:
        if e.errno == errno.ELOOP:
            return "is a symlink loop"
        if e.errno == errno.ENAMETOOLONG:
            return "is too long for the file system"
        return f"cannot be examined ({e.strerror})"


def _follow(p: Path) -> os.stat_result | None | str:
    """stat of what ``p`` leads to (None: nothing yet), or why not: a loop, a dangling link."""
    st = _lstat(p)
    if isinstance(st, str) or st is None or not stat.S_ISLNK(st.st_mode):
        return st
    try:
        return os.stat(p)
    except FileNotFoundError:
        return "is a symlink to nothing; point it at a file or remove it"
    except OSError as e:
        return "is a symlink loop" if e.errno == errno.ELOOP else f"cannot be examined ({e.strerror})"


def _parent_problem(p: Path) -> str | None:
    """Why a missing ``p`` could not be created: its nearest existing ancestor must be a writable directory."""
    for q in p.parents:
        st = _follow(q)
        if isinstance(st, str):
            return f"{q} {st}"
        if st is None:
            continue
        if not stat.S_ISDIR(st.st_mode):
            return f"{q} is {_kind(st.st_mode)}, not a directory, so {p} cannot be created"
        if not os.access(q, os.W_OK | os.X_OK):
            return f"{q} is not writable by this user, so {p} cannot be created"
        return None
    return None


def _target(raw: object) -> tuple[Path, os.stat_result | None] | str:
    """A plain path (no NUL, no control character, within the kernel's lengths) that is not a loop
    or a dangling link: the path and the stat of what it leads to (None: nothing there yet), or why not."""
    why = _text_problem(raw)
    if why:
        return why
    p = Path(str(raw))
    st = _follow(p)
    if isinstance(st, str):
        return f"{p} {st}"
    return p, st


def _placement_problem(p: Path) -> str | None:
    """Why ``p`` (its symlinks resolved) is no place for a file: unresolvable, or under /proc, /sys, /dev."""
    real, why = _resolved(p)
    why = why or _in_kernel_tree(real)
    return f"{p} {why}" if why else None


def _output_target(raw: object) -> tuple[Path, os.stat_result | None] | str:
    """What every path robotd writes must pass first: :func:`_target`, then :func:`_placement_problem`."""
    target = _target(raw)
    if isinstance(target, str):
        return target
    why = _placement_problem(target[0])
    return why if why else target


def output_file_problem(raw: object) -> str | None:
    """Why ``raw`` cannot be a file robotd writes (truncating it), or None."""
    target = _output_target(raw)
    if isinstance(target, str):
        return target
    p, st = target
    if st is None:
        if p.parent != p and _follow(p.parent) is None:
            return f"directory {p.parent} does not exist; create it first"
        return _parent_problem(p)
    if not stat.S_ISREG(st.st_mode):
        return f"{p} is {_kind(st.st_mode)}; give the path of a regular file"
    if not os.access(p, os.W_OK):
        return f"{p} is not writable by this user"
    return None


def output_dir_problem(raw: object) -> str | None:
    """Why ``raw`` cannot be a directory robotd creates (if missing) and writes files into, or None."""
    target = _output_target(raw)
    if isinstance(target, str):
        return target
    p, st = target
    if st is None:
        return _parent_problem(p)
    if not stat.S_ISDIR(st.st_mode):
        return f"{p} is {_kind(st.st_mode)}, not a directory, so it cannot hold logs"
    if not os.access(p, os.W_OK | os.X_OK):
        return f"{p} is not writable by this user"
    return None


def input_file_problem(raw: object) -> str | None:
    """Why ``raw`` cannot be a file robotd reads (a log, a Zenoh config), or None."""
    target = _target(raw)
    if isinstance(target, str):
        return target
    p, st = target
    if st is None:
        return f"file not found: {p}"
    why = _placement_problem(p)
    if why:
        return why
    if not stat.S_ISREG(st.st_mode):
        return f"{p} is {_kind(st.st_mode)}; give the path of a regular file"
    if not os.access(p, os.R_OK):
        return f"{p} is not readable by this user"
    return None


__all__ = ["output_file_problem", "output_dir_problem", "input_file_problem", "MAX_PATH", "MAX_NAME"]
