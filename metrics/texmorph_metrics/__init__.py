"""texmorph's built-in metrics: MSE-SSIM, Delta-E, EI and the companions that keep them honest.

The records live in :mod:`texmorph_metrics.specs` (imports only ``texmorph``); each
family's implementation module is imported when scoring. Definitions: docs/metrics.md.
"""
