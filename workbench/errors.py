"""User-facing errors: one line naming the file and the field, exit code 2, nothing written."""

from __future__ import annotations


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
