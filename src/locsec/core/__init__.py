"""The numerical core: NumPy only, no world objects (FIM and sensor models, the posterior
recursion, linear algebra, resampling, random streams, the batched QP)."""
