"""The one error type of `intarder compare`: bad input, one line naming the file, the signal and the rule."""


class CompareError(ValueError):
    """Two runs cannot be compared as given (a missing signal, a unit mismatch, a bad tolerances file,
    runs of different scenarios or lengths); str(err) names the file, the signal and the rule. The
    `intarder compare` command prints it as `intarder: error: ...` and exits 2."""
