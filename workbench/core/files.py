"""Files: atomic writes (a reader never sees half a file) and the package data's folders."""

from __future__ import annotations

import os
import tempfile
from importlib.resources import files
from pathlib import Path


def package_dir(package: str) -> Path:
    """The folder of a package's data (importlib.resources): a real path, as pyopencl's -I and
    the session loader need; the wheel installs every package as a plain folder."""
    return Path(str(files(package)))


SESSIONS_DIR = package_dir("workbench.sessions")  # the shipped sessions (top-level sessions/ in the tree)
DATA_DIR = package_dir("workbench") / "data"  # the α table


def file_mode() -> int:
    """0666 less the umask: the mode a plain open() gives a new file."""
    mask = os.umask(0)
    os.umask(mask)
    return 0o666 & ~mask


def write_atomic(path: Path, data: bytes) -> None:
    """Write to a temp file beside `path`, then rename: readers never see half a file."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
        os.chmod(tmp, file_mode())  # mkstemp makes 0600; the result gets the mode open() would give
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
