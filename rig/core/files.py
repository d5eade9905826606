"""Writing user-facing output files: checked first, atomically, never over a file unasked.

Every command that writes checks *all* its outputs with :func:`check_outputs` before it writes
any (so a bad second output never leaves the first one behind), then writes each through a
temporary file in the same folder and a rename (:func:`replace_atomically`, the one atomic
writer of the tree; :func:`write_text_atomic` for text), so an output is either whole or absent.
:func:`json_safe` maps what JSON cannot hold (NaN, inf, numpy scalars and arrays).
"""

from __future__ import annotations

import contextlib
import math
import os
import tempfile
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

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


def replace_atomically(path: str | os.PathLike[str], write: Callable[[Path], object]) -> Path:
    """Write ``path`` whole or not at all: ``write(tmp)`` fills a temporary file beside it.

    The temporary file (same folder, so the rename is atomic) replaces ``path`` only once
    ``write`` returned; whatever happens, it never survives. An OSError becomes an
    :class:`InputError` naming ``path``; any other exception of ``write`` propagates.
    Existence checks are the caller's (:func:`check_output`).
    """
    p = Path(path)
    tmp_name = ""
    try:
        fd, tmp_name = tempfile.mkstemp(prefix=".rig-", suffix=".tmp", dir=p.parent)
        os.fchmod(fd, 0o644)
        os.close(fd)
        write(Path(tmp_name))
        os.replace(tmp_name, p)
        tmp_name = ""
    except OSError as err:
        raise InputError(f"{p}: cannot be written ({err.strerror or err})") from None
    finally:
        if tmp_name:
            with contextlib.suppress(OSError):
                os.unlink(tmp_name)
    return p


def write_text_atomic(path: str | os.PathLike[str], text: str, force: bool = False) -> Path:
    """Write ``text`` to ``path`` through a temporary file and a rename (never half-written).

    An existing file is refused unless ``force``, a folder always; errors name the file
    (:class:`InputError`) and leave no temporary file behind.
    """
    p = check_output(path, "output", force=force)
    return replace_atomically(p, lambda tmp: tmp.write_text(text, encoding="utf-8"))


def json_safe(obj: Any) -> Any:
    """A document JSON can hold: NaN and inf become null, numpy scalars and arrays plain values.

    Mapping keys become strings, tuples lists, anything else its ``str``.
    """
    if isinstance(obj, bool) or obj is None or isinstance(obj, str):
        return obj
    if isinstance(obj, np.bool_):
        return bool(obj)
    if isinstance(obj, int | np.integer):
        return int(obj)
    if isinstance(obj, float | np.floating):
        f = float(obj)
        return f if math.isfinite(f) else None
    if isinstance(obj, dict):
        return {str(k): json_safe(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [json_safe(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return [json_safe(v) for v in obj.tolist()]
    return str(obj)
