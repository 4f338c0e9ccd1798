"""locsec: location secrecy by trajectory control."""

from locsec.version import __version__

__all__ = ["__version__"]
