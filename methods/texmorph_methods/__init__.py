"""Built-in texmorph methods.

Each method is a light spec module (imports only ``texmorph``) registered under the
``texmorph.methods`` entry-point group, exactly as third-party methods are; the
implementation module named in the spec is imported only when the method runs.
"""
