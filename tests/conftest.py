import os

import jax
import pytest

import ipcjax  # noqa: F401  (enables x64)

# Silent dtype promotion (float32 meeting float64, int meeting float) is an error here.
jax.config.update("jax_numpy_dtype_promotion", "strict")


def pytest_addoption(parser):
    parser.addoption("--runslow", action="store_true", default=False, help="run slow tests")


def pytest_collection_modifyitems(config, items):
    if config.getoption("--runslow") or os.environ.get("IPCJAX_SLOW") == "1":
        return
    skip = pytest.mark.skip(reason="slow: use --runslow or IPCJAX_SLOW=1")
    for item in items:
        if "slow" in item.keywords:
            item.add_marker(skip)


@pytest.fixture(autouse=True)
def _close_figures():
    """A test that makes pyplot figures and does not close them would otherwise leave
    them open for the rest of the session (matplotlib warns from 20 on)."""
    yield
    import matplotlib.pyplot as plt

    plt.close("all")
