"""Errors the command line reports as one line with exit code 2."""


class CliError(Exception):
    """A user error (bad argument, bad file): printed as one line, exit code 2."""
