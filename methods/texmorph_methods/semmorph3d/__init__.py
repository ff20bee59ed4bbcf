"""SemMorph3D (Li et al.), reconstructed on texmorph's Gaussian engine, with its ablations
and the NeuroMorph recipe as config variants.

``spec`` holds the cheap method records (registered as entry points); ``method`` the
implementation; ``scaffold``, ``binding``, ``networks``, ``losses``, ``train`` and
``appearance`` its parts. docs/semmorph3d.md describes the method and every choice.
"""
