"""The FMI side's bad-input error: one line naming the file (the FMU, the mapping) and what is wrong."""
from __future__ import annotations


class FmuError(ValueError):
    """A file that is not an FMU we can run, a mapping that does not fit its FMU, a model that cannot be
    built: `intarder` prints the one line and exits 2 (cli.INPUT_ERRORS)."""
