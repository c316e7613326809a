"""Errors every command shares."""


class UserError(Exception):
    """Bad input: printed as one line naming the file and field, exit status 2, nothing written."""
