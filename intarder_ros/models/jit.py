"""numba's njit, or a pass-through when INTARDER_NO_NUMBA=1 (debugging, coverage).

Compiled with numpy's error model: a float division by zero gives inf or NaN (which the
run reports as `nan_detected`) instead of raising, so the compiled code needs no zero
test before every division; every other result is the same IEEE arithmetic.
"""
import os

if os.environ.get("INTARDER_NO_NUMBA") == "1":
    def njit(*args, **kwargs):
        if args and callable(args[0]):
            return args[0]
        return lambda f: f
else:
    from numba import njit as _njit

    def njit(*args, **kwargs):
        kwargs.setdefault("error_model", "numpy")
        return _njit(*args, **kwargs)
