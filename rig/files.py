"""Writing user-facing output files: atomically, and never over an existing file unasked."""

from __future__ import annotations

import os
from pathlib import Path

from rig.errors import InputError


def write_text_atomic(path: str | os.PathLike[str], text: str, force: bool = False) -> Path:
    """Write ``text`` to ``path`` through a temporary file and a rename (never half-written).

    An existing file is refused unless ``force``; errors name the file (:class:`InputError`).
    """
    p = Path(path)
    if p.exists() and not force:
        raise InputError(f"{p}: already exists (use --force to overwrite)")
    tmp = p.with_name(p.name + ".tmp")
    try:
        tmp.write_text(text, encoding="utf-8")
        os.replace(tmp, p)
    except OSError as err:
        raise InputError(f"{p}: cannot be written ({err.strerror})") from None
    return p
