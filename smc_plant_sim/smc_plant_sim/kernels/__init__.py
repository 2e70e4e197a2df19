"""The plants' compiled kernels (numba), one module per plant, and what they share.

* :mod:`.common`: the numba options of every kernel of the project (:data:`~.common.JIT`, the
  :func:`~.common.borrowed` decorator) and the scalar helpers ``sign`` and ``clip``;
* :mod:`.sensor`: the position sensor's quantizer and delay line;
* :mod:`.egr`, :mod:`.sea`, :mod:`.spherical`: each plant's step, on its state vector in place, with its constants
  vector (layouts ``E_*`` / ``C_*``, built by the plant class).

A kernel is a pure function (state, input, constants) -> new state: the plant object, the offline simulator's
compiled closed loops (:mod:`smc_control.closed_loop`), the batch loops (one row per scenario) and the nodes all
call the same function. numba compiles each kernel on first use and caches the machine code on disk
(``cache=True``: a second process pays no compile); ``NUMBA_DISABLE_JIT=1`` runs the very same functions as plain
Python, for debugging (tests/test_kernels.py checks that both give the same run).
"""
