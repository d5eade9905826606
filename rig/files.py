"""Writing user-facing output files: checked first, atomically, never over a file unasked.

Every command that writes checks *all* its outputs with :func:`check_outputs` before it writes
any (so a bad second output never leaves the first one behind), then writes each through a
temporary file in the same folder and a rename (:func:`write_text_atomic`), so an output is
either whole or absent.
"""

from __future__ import annotations

import contextlib
import os
import tempfile
from collections.abc import Sequence
from pathlib import Path

from rig.core.errors import InputError

__all__ = ["check_output", "check_outputs", "write_text_atomic"]


def _name_max(folder: Path) -> int:
    try:
        return int(os.pathconf(folder, "PC_NAME_MAX"))
    except (OSError, ValueError):
        return 255


def check_output(path: str | os.PathLike[str], what: str = "output", *, force: bool = False,
                 folder: bool = False) -> Path:
    """Refuse an output that cannot be written (:class:`InputError` naming ``what`` and path).

    That is: a file name too long for its file system, a missing or non-folder
    parent, an existing file without ``force``, a folder where a file is wanted (or a file where
    a folder is wanted), a parent that is not writable. Nothing is created.
    """
    p = Path(path)
    name = p.name
    if not name and not folder:
        raise InputError(f"{what} {p}: names no file")
    parent = p.parent
    # every component must fit the file system (ENAMETOOLONG otherwise)
    for part in p.parts:
        if len(os.fsencode(part)) > _name_max(parent if parent.is_dir() else Path(".")):
            raise InputError(f"{what} {str(p)[:60]}...: a file or folder name of "
                             f"{len(part)} characters is longer than the file system allows "
                             f"({_name_max(parent if parent.is_dir() else Path('.'))})")
    probe = parent
    while not probe.exists() and probe != probe.parent:
        probe = probe.parent
    if probe.exists() and not probe.is_dir():
        raise InputError(f"{what} {p}: {probe} is a file, not a folder")
    if folder:
        if p.exists() and not p.is_dir():
            raise InputError(f"{what} {p}: exists and is not a folder")
        if not os.access(probe, os.W_OK):
            raise InputError(f"{what} {p}: folder {probe} is not writable")
        return p
    if not parent.is_dir():
        raise InputError(f"{what} {p}: folder {parent} does not exist")
    if p.is_dir():
        raise InputError(f"{what} {p}: is a folder; expected a file name")
    if p.exists() and not force:
        raise InputError(f"{what} {p}: already exists (use --force to overwrite)")
    if not os.access(parent, os.W_OK):
        raise InputError(f"{what} {p}: folder {parent} is not writable")
    return p


def check_outputs(outputs: Sequence[tuple[str, str | os.PathLike[str] | None]], *,
                  force: bool = False) -> None:
    """:func:`check_output` for every ``(option, path)``; refuse two naming the same file.

    A ``None`` path is an output not asked for.
    """
    seen: dict[Path, str] = {}
    for what, path in outputs:
        if path is None:
            continue
        p = check_output(path, what, force=force)
        key = Path(os.path.abspath(p))
        if key in seen:
            raise InputError(f"{what} {p}: the same file as {seen[key]}; give each output "
                             "its own file")
        seen[key] = what


def write_text_atomic(path: str | os.PathLike[str], text: str, force: bool = False) -> Path:
    """Write ``text`` to ``path`` through a temporary file and a rename (never half-written).

    An existing file is refused unless ``force``, a folder always; errors name the file
    (:class:`InputError`) and leave no temporary file behind.
    """
    p = check_output(path, "output", force=force)
    fd, tmp_name = -1, ""
    try:
        fd, tmp_name = tempfile.mkstemp(prefix=".rig-", suffix=".tmp", dir=p.parent)
        os.fchmod(fd, 0o644)
        with os.fdopen(fd, "w", encoding="utf-8") as fh:
            fd = -1
            fh.write(text)
        os.replace(tmp_name, p)
        tmp_name = ""
    except OSError as err:
        raise InputError(f"{p}: cannot be written ({err.strerror or err})") from None
    finally:
        if fd >= 0:
            os.close(fd)
        if tmp_name:
            with contextlib.suppress(OSError):
                os.unlink(tmp_name)
    return p
