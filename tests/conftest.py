import pytest
import torch


@pytest.fixture
def one_thread():
    """One intra-op thread: a training run takes the same path on every machine, and tiny tensors
    gain nothing from threads that spin on a shared CPU."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)
