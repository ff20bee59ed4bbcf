"""One intra-op thread, as in the Gaussian tests (see texmorph_testing.one_torch_thread)."""

from texmorph_testing import one_torch_thread  # noqa: F401  (an autouse fixture)
