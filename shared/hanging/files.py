"""Atomic file writes: a file that matters is either the old version, absent, or complete."""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path


def _fsync_dir(path: Path) -> None:
    fd = os.open(path, os.O_DIRECTORY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def write_atomic(path: str | os.PathLike, data: bytes) -> None:
    """Write to a temporary sibling, fsync, rename over ``path``, fsync the directory."""
    path = Path(path)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    with open(tmp, "wb") as f:
        f.write(data)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)
    _fsync_dir(path.parent)


def write_json_atomic(path: str | os.PathLike, obj) -> None:
    write_atomic(path, json.dumps(obj, indent=2, sort_keys=True).encode())


def publish_dir_atomic(staging: str | os.PathLike, final: str | os.PathLike) -> None:
    """Move a fully written staging directory to its final name in one rename.

    Readers look only for final names, so a half-written directory is never visible.
    """
    staging, final = Path(staging), Path(final)
    for f in staging.rglob("*"):
        if f.is_file():
            with open(f, "rb") as fh:
                os.fsync(fh.fileno())
    if final.exists():
        raise FileExistsError(f"{final} already exists; versions are never overwritten")
    os.rename(staging, final)
    _fsync_dir(final.parent)


def remove_tree(path: str | os.PathLike) -> None:
    shutil.rmtree(path, ignore_errors=True)
