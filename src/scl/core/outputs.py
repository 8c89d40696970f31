"""Outputs of the command lines, checked before any work starts, and written so that a failure
never leaves a partial file.

A command declares what each output option is (:class:`Output`: a file or a folder, an
expected suffix); :func:`check_outputs` then refuses, in one line, a path that cannot be
written — a file where a folder is wanted or the reverse, a parent that is a file, a folder
without write permission, a pseudo file system like ``/proc`` — by creating and removing one
probe file in the nearest existing folder. It creates nothing that stays.
"""

from __future__ import annotations

import argparse
import os
import tempfile
from dataclasses import dataclass
from pathlib import Path

from scl.core.errors import SclError

#: suffixes that say a user meant a file where the command writes a folder
_FILE_SUFFIXES = (".json", ".jsonl", ".html", ".txt", ".safetensors")


class OutputError(SclError):
    """An output path that cannot be written (one-line message naming the option)."""


@dataclass(frozen=True)
class Output:
    """What an output option names: ``kind`` ``"file"`` (created or replaced) or ``"folder"``
    (created, or reused when the command resumes), and the suffix a file must have."""

    kind: str = "file"
    suffix: str | None = None


def _nearest_existing(path: Path) -> Path:
    for candidate in (path, *path.parents):
        if candidate.exists():
            return candidate
    return Path(".")


def _probe(folder: Path) -> str | None:
    """Why no file can be created in ``folder``, or ``None`` (the probe is removed)."""
    try:
        fd, name = tempfile.mkstemp(prefix=".scl-write-test-", dir=folder)
    except OSError as exc:
        return exc.strerror or str(exc)
    os.close(fd)
    os.unlink(name)
    return None


def output_problem(path: Path, spec: Output) -> str | None:
    """Why ``path`` cannot be written as ``spec`` says, or ``None``."""
    if spec.kind == "file":
        if path.is_dir():
            return f"{path}: is a folder; give a file path"
        if spec.suffix is not None and path.suffix != spec.suffix:
            return f"{path}: must end in {spec.suffix}"
    elif path.exists() and not path.is_dir():
        return f"{path}: exists and is not a folder"
    elif not path.exists() and path.suffix in _FILE_SUFFIXES:
        return f"{path}: names a folder to create, not a {path.suffix} file; drop the suffix"
    existing = _nearest_existing(path.parent if spec.kind == "file" else path)
    if not existing.is_dir():
        return f"{path}: {existing} is a file, not a folder"
    reason = _probe(existing)
    if reason is not None:
        return f"{path}: cannot write in {existing} ({reason})"
    return None


def check_outputs(args: argparse.Namespace) -> None:
    """Check every output the parsed command declared (``args.outputs``: option dest →
    :class:`Output`); raises :class:`OutputError` with the first problem."""
    for dest, spec in getattr(args, "outputs", {}).items():
        value = getattr(args, dest, None)
        if value is None:
            continue
        problem = output_problem(Path(value), spec)
        if problem is not None:
            raise OutputError(f"--{dest.replace('_', '-')} {problem}")


def write_text_atomic(path: str | Path, text: str) -> Path:
    """Write ``text`` to ``path`` through a temporary file in the same folder and a rename: a
    reader sees the old file or the new one, and a failure leaves neither a partial file nor
    the temporary one. Creates missing parent folders."""
    return write_bytes_atomic(path, text.encode("utf-8"))


def write_bytes_atomic(path: str | Path, data: bytes) -> Path:
    """Write ``data`` to ``path`` as :func:`write_text_atomic` writes text (a temporary file
    in the same folder, then a rename): never a partial file. Creates missing parent folders."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    try:
        tmp.write_bytes(data)
        tmp.replace(path)
    finally:
        tmp.unlink(missing_ok=True)
    return path
