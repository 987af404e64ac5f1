"""One exception type for problems the user can act on; the CLI prints its message alone."""

import errno


class ClearlaneError(Exception):
    """A one-line, actionable error: what was wrong, with which file, and what to do."""


class WriteError(ClearlaneError):
    """An output could not be written (a full disk, a read-only folder): unlike a frame
    that fails to decode, the outputs so far cannot be kept, since the file is cut."""


class CutShort(ClearlaneError):
    """An input that ended early (a truncated file, a cut log, a frame that stopped the
    reading): its outputs hold what was read, and ``summary`` is the run's summary of
    them (None where none was written)."""

    def __init__(self, message: str, summary: dict | None = None) -> None:
        super().__init__(message)
        self.summary = summary


#: errnos only a write (or a folder being made) raises: the CLI names them as write errors
WRITE_ERRNOS = frozenset(
    getattr(errno, n) for n in ("ENOSPC", "EDQUOT", "EROFS", "ENOTDIR", "EEXIST", "EISDIR")
)


def write_error(path, error: OSError) -> WriteError:
    """A failed write as one line naming the file and what to do about it.

    Args:
        path: the file (or folder) being written.
        error: the OSError raised (a full disk, a read-only or forbidden folder).
    """
    hint = {
        errno.ENOSPC: "the disk is full: free some space or write elsewhere with -o",
        errno.EDQUOT: "the disk quota is used up: free some space or write elsewhere with -o",
        errno.EROFS: "the file system is read-only: choose another output folder with -o",
        errno.EACCES: "no permission to write there: choose another output folder with -o",
        errno.EPERM: "no permission to write there: choose another output folder with -o",
        errno.ENOTDIR: "part of that path is a file, not a folder: choose another path",
        errno.EEXIST: "a file of that name is in the way of a folder: choose another path",
        errno.EISDIR: "that is a folder: give a file path",
    }.get(error.errno, "check the output folder, or choose another with -o")
    reason = error.strerror or str(error) or type(error).__name__
    return WriteError(f"{path}: {reason}; {hint}")
