"""User-facing errors: one line naming the file and the field, exit code 2, nothing written."""

from __future__ import annotations

import re


class WorkbenchError(Exception):
    """Bad input a user can fix. `str()` is the whole one-line message."""

    def __init__(self, message: str, *, file: object = None, field: str | None = None) -> None:
        where = ""
        if file is not None:
            where = f"{file}"
            if field:
                where += f": field '{field}'"
            where += ": "
        elif field:
            where = f"field '{field}': "
        super().__init__(where + message)


def build_error_line(log: str, source_name: str = "") -> str:
    """The first line of a build log that reports an error (else its first line), with the
    compiler's temporary file named `source_name`."""
    every = [ln.strip() for ln in log.splitlines() if ln.strip()]
    lines = [ln for ln in every if not ln.startswith(("Build on <", "clBuildProgram failed", "(options:",
                                                       "(source saved"))]
    line = next((ln for ln in lines if "error" in ln.lower()), lines[0] if lines else every[0] if every else "")
    if source_name:
        line = re.sub(r"\S*tempfile_\w+\.cl", source_name, line)
    return line or "no build log"
