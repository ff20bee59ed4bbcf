"""Example texmorph plugin (see docs/methods.md)."""
