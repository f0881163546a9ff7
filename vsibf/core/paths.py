"""Paths confined to a root: the one check for every path read or written under a root.

Used by the runner (its output root) and the report (the run's root): a path is refused
when it is absolute, leaves the root with ``..``, crosses a symbolic link in any component
under the root, or resolves outside it.  Messages name the path, never what a file holds.
"""

from __future__ import annotations

from pathlib import Path


def confined(
    root: str | Path,
    rel: str | Path,
    *,
    what: str = "path",
    error: type[Exception] = ValueError,
    why: str = "",
) -> Path:
    """``root / rel``, refused unless it stays inside ``root`` and crosses no symbolic link.

    Parameters
    ----------
    root : path
        The folder every path must stay in.
    rel : str or path
        A relative path (from a run log, a manifest, a user).
    what : str
        What the path is, for the message (e.g. ``"run log entry"``).
    error : exception class
        Raised when the path is refused (default ``ValueError``).
    why : str
        Appended to the message (e.g. ``" (the report reads nothing outside it)"``).
    """
    base = Path(root).resolve()
    text = str(rel)
    path = Path(text)
    if (
        not text
        or path.is_absolute()
        or text.startswith(("/", "\\"))
        or ":" in path.parts[0]
        or ".." in path.parts
    ):
        raise error(
            f"{what} {text!r} is not a path inside {base} (a relative path without '..'); "
            f"refused{why}"
        )
    cur = base
    for part in path.parts:
        cur = cur / part
        if cur.is_symlink():
            raise error(
                f"{what} {path.as_posix()}: {cur.relative_to(base).as_posix()} is a symbolic "
                f"link; refused{why}"
            )
    if not cur.resolve().is_relative_to(base):
        raise error(f"{what} {path.as_posix()} resolves outside {base}; refused{why}")
    return cur
