"""SemMorph3D (Li et al.), reconstructed on texmorph's Gaussian engine, with its ablations
and the NeuroMorph recipe as config variants.

``spec`` holds the cheap method records (registered as entry points); ``method`` the
implementation; ``scaffold``, ``binding``, ``networks``, ``losses``, ``train`` and
``appearance`` its parts; ``parts`` the base mesh of several pieces (``semmorph3d-hybrid-graph``);
``points`` the point-based morph of ``semmorph3d-no-mesh`` (no mesh, no networks).
docs/semmorph3d.md describes the method and every choice.
"""
