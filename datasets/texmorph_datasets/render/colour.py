"""sRGB transfer functions; they live in the core (``texmorph.srgb``), shared with the methods."""

from texmorph.srgb import linear_to_srgb, srgb_to_linear

__all__ = ["linear_to_srgb", "srgb_to_linear"]
