import os

import jax
import pytest

import ipcjax  # noqa: F401  (enables x64)

# Silent dtype promotion (float32 meeting float64, int meeting float) is an error here.
jax.config.update("jax_numpy_dtype_promotion", "strict")


def pytest_addoption(parser):
    parser.addoption("--runslow", action="store_true", default=False, help="run slow tests")
    parser.addoption(
        "--runheavy", action="store_true", default=False, help="run heavy tests (not in CI)"
    )


def pytest_xdist_auto_num_workers(config):
    """``-n auto``: one worker per core, at most 4 (each worker's JAX makes one host device
    per core and holds its own compiled programs, about 1 GB)."""
    return max(1, min(os.cpu_count() or 1, 4))


def pytest_collection_modifyitems(config, items):
    """``slow``: minutes in all, CI runs them (``--runslow``). ``heavy``: more of the same
    kind that CI leaves out to stay under its 30 minutes on two cores (``--runheavy``): the
    rest of the reference matrix, the benchmark smoke runs, the larger studies; run them
    with ``pytest --runslow --runheavy`` before a change of the numbers lands."""
    run = {
        "slow": config.getoption("--runslow") or os.environ.get("IPCJAX_SLOW") == "1",
        "heavy": config.getoption("--runheavy") or os.environ.get("IPCJAX_HEAVY") == "1",
    }
    skip = {
        "slow": pytest.mark.skip(reason="slow: use --runslow or IPCJAX_SLOW=1"),
        "heavy": pytest.mark.skip(reason="heavy, not in CI: use --runheavy or IPCJAX_HEAVY=1"),
    }
    for item in items:
        for kind in ("heavy", "slow"):
            if kind in item.keywords and not run[kind]:
                item.add_marker(skip[kind])
                break


@pytest.fixture(autouse=True)
def _close_figures():
    """A test that makes pyplot figures and does not close them would otherwise leave
    them open for the rest of the session (matplotlib warns from 20 on)."""
    yield
    import matplotlib.pyplot as plt

    plt.close("all")
