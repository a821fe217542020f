"""Disks that fill and folders that are read-only, for the write-failure probes
(``tests/test_store_errors.py``, ``tests/test_outputs.py``): real mounts, since root
ignores permission bits; a probe skips, saying why, where this process may not mount."""
from __future__ import annotations

import contextlib
import os
import subprocess
from collections.abc import Iterator
from pathlib import Path

import pytest


@contextlib.contextmanager
def mounted(where: Path, *steps: list[str]) -> Iterator[Path]:
    """Run the ``mount`` commands ``steps`` on ``where`` (skip if mounting is not
    allowed here), and unmount it at the end."""
    where.mkdir(parents=True, exist_ok=True)
    done = 0
    try:
        for step in steps:
            p = subprocess.run(["mount", *step, str(where)], capture_output=True, text=True)
            if p.returncode:
                pytest.skip(f"cannot mount here (mount {' '.join(step)}: {p.stderr.strip()}): "
                            "the probe needs root and the right to mount")
            done = 1
        yield where
    finally:
        if done:
            if subprocess.run(["umount", str(where)], capture_output=True).returncode:
                subprocess.run(["umount", "-l", str(where)], capture_output=True)


def fill(folder: Path, leave: int) -> Path:
    """Fill the disk of ``folder`` until ``leave`` bytes are free."""
    filler = folder / "filler"
    st = os.statvfs(folder)
    todo = st.f_bavail * st.f_frsize - leave
    with open(filler, "wb") as fh:
        chunk = b"\0" * 4096
        while todo > 0:
            try:
                fh.write(chunk[: min(todo, len(chunk))])
                fh.flush()
            except OSError:
                break
            todo -= len(chunk)
    return filler


def small_disk(where: Path, size: str = "8M") -> contextlib.AbstractContextManager[Path]:
    return mounted(where, ["-t", "tmpfs", "-o", f"size={size}", "tmpfs"])


def read_only_folder(where: Path) -> contextlib.AbstractContextManager[Path]:
    """``where`` as a read-only bind mount of itself."""
    return mounted(where, ["--bind", str(where)], ["-o", "remount,bind,ro"])
