"""SweepError: a sweep file, argument or folder is wrong (one line naming the key and the valid range).

Its own module so that every sweep module can raise it without importing another's code."""


class SweepError(ValueError):
    """A sweep file is wrong; the message names the key and the valid range."""
