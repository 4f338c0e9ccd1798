"""The numerical core: NumPy only (the QP's optional numba kernel aside), no world objects (FIM
and sensor models, the posterior recursion, linear algebra, resampling, random streams, the
batched QP)."""
