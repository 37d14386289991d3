"""Errors a user can act on. The CLI prints them as one line and exits with code 2."""


class InputError(ValueError):
    """Bad input from the user: a missing or malformed file, an invalid argument, a refused overwrite."""
