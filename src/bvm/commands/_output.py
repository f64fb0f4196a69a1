"""Checks of a command's output file, done before any work starts."""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

__all__ = ["check_output_file"]


def check_output_file(path: Path, option: str = "--out") -> Path:
    """Refuse ``path`` now if the file could not be written later (a folder, a missing or
    read-only folder, a read-only file), with a message naming ``option`` and the path."""
    if path.is_dir():
        raise IsADirectoryError(f"{option} {path} is a folder; give a file name, e.g. {path / 'model.npz'}")
    parent = path.parent
    if not parent.is_dir():
        raise FileNotFoundError(f"{option} {path}: the folder {parent} does not exist")
    if path.exists() and not os.access(path, os.W_OK):
        raise PermissionError(f"{option} {path} exists and is read-only")
    try:
        fd, probe = tempfile.mkstemp(prefix=".bvm-write-test.", dir=parent)
        os.close(fd)
        os.remove(probe)
    except OSError as exc:
        raise PermissionError(f"{option} {path}: cannot write in {parent}: {exc.strerror or exc}") from None
    return path
