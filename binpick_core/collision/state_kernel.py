"""The exact filter's :func:`~binpick_core.collision.kernels.check_packed` as a C function OMPL's C++ calls directly
(binpick_core/collision/compiled_check.py installs it): a numba ``@cfunc`` over the packed arrays as raw
pointers. Returns 0 (free: no pair left for coal), 1 (colliding; the kernel alone never proves a collision, so it
does not occur today) or 2 (pairs flagged or certificate cells unknown: ``out`` = (flagged, unknown), the Python
finish decides with coal).

A module of its own: a cfunc compiles (or loads from numba's disk cache) when it is defined, i.e. on import,
which :func:`~binpick_core.collision.exact_filter.prepare` does on the driver so that workers only load it."""

from numba import carray, types

from .kernel_cache import KERNELS
from .kernels import check_packed

_P8, _PI, _PB, _N = types.CPointer(types.float64), types.CPointer(types.int64), types.CPointer(types.int8), types.int64
# q, then F, LF, I, LI, S, LS, SI, LSI, tables (FilteredChecker._pack's arrays) each with its length, then out[2]
SIGNATURE = types.int32(_P8, _N, _P8, _N, _PI, _N, _PI, _N, _PI, _N, _P8, _N, _PI, _N, _PI, _N, _PI, _N, _PB, _N, _PI)
ARRAYS = ("F", "LF", "I", "LI", "S", "LS", "SI", "LSI", "tables")


@KERNELS.cfunc(SIGNATURE, nopython=True)
def check_state(q, nq, F, nF, LF, nLF, I, nI, LI, nLI, S, nS, LS, nLS, SI, nSI, LSI, nLSI, T, nT, out):
    nf, nu = check_packed(carray(q, nq), carray(F, nF), carray(LF, nLF), carray(I, nI), carray(LI, nLI),
                          carray(S, nS), carray(LS, nLS), carray(SI, nSI), carray(LSI, nLSI), carray(T, nT), True)
    if nf == 0 and nu == 0:
        return 0
    o = carray(out, 2)
    o[0], o[1] = nf, nu
    return 2
