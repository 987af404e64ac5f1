"""One exception type for problems the user can act on; the CLI prints its message alone."""


class ClearlaneError(Exception):
    """A one-line, actionable error: what was wrong, with which file, and what to do."""
