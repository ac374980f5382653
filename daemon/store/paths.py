"""Can a command write where it was told? Checked before any work, so that a long export, a
set of figures or a run does not fail at its end (or with a traceback) on a bad output path.

The check is a real one: a probe file is created and removed in the nearest folder that
exists, which catches what permission bits do not tell (a read-only mount, ``/proc``, a full
inode table, root's rights).
"""

from __future__ import annotations

import contextlib
import os
import tempfile
from pathlib import Path

from daemon.errors import InputError

__all__ = ["check_new_file", "check_output", "unwritable"]


def unwritable(path: Path, *, folder: bool) -> str | None:
    """Why ``path`` cannot be written, or None when it can.

    Parameters
    ----------
    path
        A file to write (``folder=False``) or a folder to create or fill (``folder=True``);
        missing parent folders are taken to be created by the writer.
    folder
        Whether ``path`` is a folder.
    """
    if folder:
        if path.exists() and not path.is_dir():
            return "it exists and is not a folder"
        target = path
    else:
        if path.is_dir():
            return "it is a folder; give a file name"
        target = path.parent
    probe = target
    while not probe.exists() and probe != probe.parent:
        probe = probe.parent
    if not probe.is_dir():
        return f"{probe} is not a folder"
    try:
        fd, name = tempfile.mkstemp(prefix=".rths-probe-", dir=probe)
    except OSError as exc:
        why = exc.strerror or str(exc)
        if probe == target:
            return f"the folder {probe} does not take a file ({why})"
        return f"{target} cannot be created: {probe} does not take a file ({why})"
    os.close(fd)
    with contextlib.suppress(OSError):
        os.unlink(name)
    return None


def check_output(path: Path, option: str, *, folder: bool = False) -> None:
    """Raise an :class:`InputError` naming ``option`` and ``path`` if ``path`` cannot be
    written (:func:`unwritable`)."""
    problem = unwritable(path, folder=folder)
    if problem is not None:
        raise InputError(f"{option} {path}: {problem}")


def check_new_file(target: Path, overwrite: bool) -> None:
    """Raise an :class:`InputError` unless ``target`` is a file an export may create now: its
    folder exists, it is not a folder, and it does not exist unless ``overwrite``."""
    if not target.parent.is_dir():
        raise InputError(f"cannot write {target}: folder {target.parent} does not exist")
    if target.is_dir():
        raise InputError(f"cannot write {target}: it is a folder")
    if target.exists() and not overwrite:
        raise InputError(f"{target} exists; choose another name or use --force")
