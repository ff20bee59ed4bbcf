"""The engine's command, ``texmorph fit`` (entry-point group ``texmorph.commands``): a cheap
record, so that ``texmorph --help`` lists it without importing the engine's modules."""

from __future__ import annotations

from texmorph.cli.plugins import CommandSpec

__all__ = ["FIT"]

#: it parses its own arguments (``texmorph fit --help``)
FIT = CommandSpec(
    help="fit 3D Gaussians to one capture, report held-out PSNR/SSIM, write a 3DGS PLY",
    run="texmorph_gaussians.cli:fit_command",
)
