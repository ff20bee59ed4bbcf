"""One intra-op thread for these tests (see texmorph_testing.one_torch_thread)."""

from texmorph_testing import one_torch_thread  # noqa: F401  (an autouse fixture)
