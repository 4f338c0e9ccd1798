"""Bridges between locsec and other estimation libraries.

- :mod:`locsec.interop.stonesoup`: a locsec network and double integrator as Stone Soup
  measurement, transition and control models, a Stone Soup particle filter behind locsec's
  adversary interface (:class:`~locsec.interop.stonesoup.StoneSoupAdversary`, for
  :func:`locsec.sim.rollout.observe`), and Stone Soup's PCRB along a rollout's true paths. Needs
  the optional ``stonesoup`` package (``pip install 'locsec[bench]'``); importing this package
  does not import it.
"""

__all__: list[str] = []
