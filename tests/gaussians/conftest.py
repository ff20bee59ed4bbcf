"""One intra-op thread for these tests: CI shares its cores with the rest of the suite, and
OpenMP worker threads waiting for a busy core make small tensor ops many times slower."""

import pytest
import torch


@pytest.fixture(autouse=True)
def _one_thread():
    n = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(n)
