"""locsec: location secrecy by trajectory control."""

__version__ = "0.4.0"
