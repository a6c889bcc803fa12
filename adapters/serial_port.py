"""Opening a serial device so that every failure names the config field and its fix, and
telling on a reconnect whether the device behind the path is still the one we opened.

A path is not a device: ``/dev/pts/3`` is handed to the next process that opens a pty once
ours closes, and ``/dev/ttyUSB0`` to whichever adapter enumerates first. So at open we record
what the kernel says about the node (device number, inode, creation time), the stable
``/dev/serial/by-id`` name that points at it if udev made one, and (the sink adds it) the
firmware's answer to the handshake.
"""

from __future__ import annotations

import errno
import os
import stat
import termios
from dataclasses import dataclass, replace
from pathlib import Path

import serial

from robotd.config.schema import ConfigError
from robotd.runtime.adapters import DeviceError

# The rates a Serializer/Element can be set to with `cfg baud`, plus 38400 which every UART has.
STANDARD_BAUDS = (2400, 4800, 9600, 19200, 38400, 57600, 115200)
BY_ID_DIR = Path("/dev/serial/by-id")
PTY_MAJORS = range(136, 144)  # Unix98 pty slaves (Linux Documentation/admin-guide/devices.txt)


def check_baud(baud: object, field: str) -> int:
    if isinstance(baud, bool) or not isinstance(baud, int) or baud not in STANDARD_BAUDS:
        rates = ", ".join(map(str, STANDARD_BAUDS))
        raise ConfigError(field, f"{baud!r} is not a standard baud rate; use one of {rates} "
                                 "(the board's default is 19200)")
    return baud


@dataclass(frozen=True)
class DeviceIdentity:
    path: str  # the configured path, resolved
    rdev: int
    ino: int
    ctime_ns: int  # a node the kernel re-created (replug, a new pty) has a new one
    by_id: str | None  # the /dev/serial/by-id link that resolved to the node at open
    firmware: str = ""

    @property
    def is_pty(self) -> bool:
        return os.major(self.rdev) in PTY_MAJORS

    def describe(self) -> str:
        dev = f"{os.major(self.rdev)}:{os.minor(self.rdev)}"
        return f"{self.by_id or self.path} (device {dev}, inode {self.ino}, firmware {self.firmware or '?'!r})"


def identify(configured: str, fd: int, by_id_dir: Path = BY_ID_DIR) -> DeviceIdentity:
    st = os.fstat(fd)
    real = os.path.realpath(configured)
    by_id = None
    if Path(configured).parent == by_id_dir:
        by_id = configured
    elif by_id_dir.is_dir():
        for link in sorted(by_id_dir.iterdir()):
            if os.path.realpath(link) == real:
                by_id = str(link)
                break
    return DeviceIdentity(real, st.st_rdev, st.st_ino, st.st_ctime_ns, by_id)


def different_device(old: DeviceIdentity, new: DeviceIdentity) -> str | None:
    """Why ``new`` is not the device ``old`` was, or None if it is.

    With a by-id name (udev's, from the adapter's USB serial number) that name must still lead to
    the node: a replugged adapter may come back under another ttyUSB number. Without one the node
    itself must be the same: same device number, inode and creation time.
    """
    if old.by_id is not None:
        if new.by_id != old.by_id:
            return f"{old.path} is no longer {old.by_id} (now {new.by_id or 'no by-id name'})"
    else:
        for what, a, b in (("path", old.path, new.path), ("device number", old.rdev, new.rdev),
                           ("inode", old.ino, new.ino), ("creation time", old.ctime_ns, new.ctime_ns)):
            if a != b:
                return f"its {what} changed ({a} → {b})"
    if old.firmware and new.firmware and old.firmware != new.firmware:
        return f"the firmware answers {new.firmware!r}, not {old.firmware!r}"
    return None


def with_firmware(ident: DeviceIdentity, firmware: str) -> DeviceIdentity:
    return replace(ident, firmware=firmware)


def open_serial(path: str, baud: int, field: str = "drive.port") -> serial.Serial:
    """pyserial port opened exclusively, non-blocking; raises :class:`DeviceError` naming ``field``."""
    try:
        st = os.stat(path)
    except FileNotFoundError:
        raise DeviceError(field, f"{path} does not exist",
                          "connect and power the board before starting robotd, or set it to the board's device "
                          "(ls /dev/serial/by-id/)") from None
    except OSError as e:
        raise DeviceError(field, f"{path}: {e.strerror}", "set it to the board's serial device") from None
    if not stat.S_ISCHR(st.st_mode):
        kind = "a directory" if stat.S_ISDIR(st.st_mode) else "a regular file" if stat.S_ISREG(st.st_mode) \
            else "not a character device"
        raise DeviceError(field, f"{path} is not a serial port (it is {kind})",
                          "set it to the board's tty, e.g. /dev/ttyUSB0 or /dev/serial/by-id/…")
    try:
        return serial.Serial(path, baud, timeout=0, write_timeout=0, exclusive=True)
    except (serial.SerialException, OSError) as e:
        raise _open_error(path, field, e) from None


def _open_error(path: str, field: str, e: Exception) -> DeviceError:
    code = getattr(e, "errno", None)
    ctx = e.__context__
    if code is None and isinstance(ctx, termios.error) and ctx.args:
        code = ctx.args[0]  # pyserial wraps termios failures without an errno
    if code == errno.ENOTTY:
        return DeviceError(field, f"{path} is not a tty (no serial line settings)",
                           "set it to the board's serial device, e.g. /dev/ttyUSB0")
    if code in (errno.EAGAIN, errno.EBUSY):
        return DeviceError(field, f"{path} is in use by another process",
                           f"stop it (see `fuser -v {path}`: another robotd, a serial console, ModemManager)",
                           usage=False)
    if code == errno.EACCES:
        return DeviceError(field, f"{path}: permission denied",
                           "add the user to the port's group (usually dialout) and log in again")
    return DeviceError(field, f"cannot open {path}: {e}", "check the device and its cable", usage=False)
