"""How the stages tell the user something without stopping: Python warnings,
which the command line prints as one line each (``silo-uq: warning: ...``,
``silo-uq: note: ...``) and a notebook shows as it shows any warning."""


class Note(UserWarning):
    """Something the user should know that is not a problem (e.g. a stored
    chain of another study set aside)."""
