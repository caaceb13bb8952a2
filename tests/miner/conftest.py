import pytest

from miner.params import load_params


@pytest.fixture(scope="session")
def par():
    return load_params()
