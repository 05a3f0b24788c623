"""The layout of the arrays the compiled loop shares with the integrator and
the controllers: indices of ``state`` and ``ctrl``, and the loop's fixed
numbers. Here, apart from ``kernels``, so that ``control`` (which fills
``ctrl``) and ``kernels`` (which generates the loop from the controllers)
need not import each other."""

# state indices
S_T, S_H, S_FSAL, S_STEPS, S_REJECTED, S_CALLS, S_SAMPLE_K, S_HCUR, S_ERR = range(9)
N_STATE = 9
# ctrl indices
C_RTOL, C_ATOL, C_SAFETY, C_FAC_MIN, C_FAC_MAX, C_H_MIN, C_H_MAX, C_H_FIXED, \
    C_ERR_ORDER, C_HAS_DENSE, C_MAX_STEPS, C_ORDER, C_ERR_SMALL = range(13)
N_CTRL = 13
#: fixed-step integration halves a failing step at most this many times
MAX_HALVINGS = 10
#: a step shorter than this fraction of the time is treated as no step (s)
TIME_EPS = 1e-12
#: rows of the ``work`` scratch array given to the loop (each of length n)
WORK_ROWS = 8
