"""numba's njit, or a pass-through when INTARDER_NO_NUMBA=1 (debugging, coverage).

Compiled with numpy's error model: a float division by zero gives inf or NaN (which the
run reports as `nan_detected`) instead of raising, so the compiled code needs no zero
test before every division; every other result is the same IEEE arithmetic.

Start-up: the first compile or cache load in a process makes numba load its numpy
implementations, and one of them (numba.np.arraymath) imports scipy's BLAS there to decide
whether a 1-D float np.dot may call it: 0.41 CPU-s a process here, paid by every node process,
for code that uses no linear algebra (test_jit: no model function calls BLAS). `_no_blas_probe`
lets that one check find no BLAS; scipy itself stays whole for whoever imports it later.
"""
import os
import sys


def _no_blas_probe() -> None:
    """Load numba's numpy implementations with its BLAS probe answering "none": np.dot of two 1-D
    arrays then compiles to numba's own loop (a model calls no BLAS); matrix routines still look
    for scipy when they are compiled (numba.np.linalg.ensure_blas, left as it is)."""
    import numba.np.linalg as linalg

    if "numba.np.arraymath" in sys.modules:
        return
    probe = linalg.ensure_blas

    def no_blas():
        raise ImportError("BLAS not probed at start-up (intarder_ros.models.jit)")

    linalg.ensure_blas = no_blas
    try:
        import numba.np.arraymath  # noqa: F401  (_HAVE_BLAS is decided on this import)
    finally:
        linalg.ensure_blas = probe


if os.environ.get("INTARDER_NO_NUMBA") == "1":
    def njit(*args, **kwargs):
        if args and callable(args[0]):
            return args[0]
        return lambda f: f
else:
    from numba import njit as _njit

    _no_blas_probe()

    def njit(*args, **kwargs):
        kwargs.setdefault("error_model", "numpy")
        return _njit(*args, **kwargs)
