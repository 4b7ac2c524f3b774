"""A design kind of a user's own (issue 37): one call, then ``design = "NAME"`` in a file
that names the plugin, with n_points and design_seed as for the built-in sampled kinds."""

import re
import textwrap
import uuid

import numpy as np
import pandas as pd
import pytest
from inprocess import cli_here
from scipy.stats import qmc

from ipcjax.errors import BadInput
from ipcjax.sweep import design as design_lib
from ipcjax.sweep.design import SweepDesign, register_design_kind
from ipcjax.uncertain import Uncertain

_MODULE = """
import ipcjax
from scipy.stats import qmc

def halton(n_points, d, seed):
    return qmc.Halton(d=d, scramble=True, seed=seed).random(n_points)

ipcjax.register_design_kind("{name}", halton)
"""


@pytest.fixture
def kind():
    """A fresh kind name per test, removed afterwards."""
    name = f"halton-{uuid.uuid4().hex[:8]}"
    yield name
    design_lib.SAMPLERS.pop(name, None)


def test_a_plugin_kind_named_in_a_design_file_draws_its_points(tmp_path, kind):
    module = f"kinds_{kind.replace('-', '_')}"
    (tmp_path / f"{module}.py").write_text(_MODULE.format(name=kind))
    (tmp_path / "d.toml").write_text(
        textwrap.dedent(
            f"""\
            plugins = ["{module}"]
            design = "{kind}"
            n_points = 8
            design_seed = 3
            controllers = ["hnftsm"]
            T = 0.05
            [axes.mass_scale]
            low = 0.5
            high = 2.0
            log = true
            [axes.shock_amplitude]
            low = 0.0
            high = 10.0
            """
        )
    )
    r = cli_here("sweep", "d.toml", "--out", "o", "-q", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    rows = pd.read_parquet(tmp_path / "o" / "rollouts.parquet")
    unit = qmc.Halton(d=2, scramble=True, seed=3).random(8)  # what the kind says, by hand
    np.testing.assert_allclose(rows.mass_scale, 0.5 * 4.0 ** unit[:, 0], rtol=1e-12)
    np.testing.assert_allclose(rows.shock_amplitude, 10.0 * unit[:, 1], rtol=1e-12)


def test_a_plugin_kind_takes_the_sampled_keys_and_grid_keys_are_refused(kind):
    register_design_kind(kind, lambda n, d, seed: np.full((n, d), 0.5))
    axis = Uncertain("mass_scale", 1.0, 3.0)
    design = SweepDesign(axes=(axis,), kind=kind, n_points=4, controllers=("hsmc",), seeds=1)
    assert design.n_design_points() == 4
    assert list(design.points().mass_scale) == [2.0] * 4
    with pytest.raises(BadInput, match="needs the number of its points"):
        SweepDesign(axes=(axis,), kind=kind, controllers=("hsmc",))


@pytest.mark.parametrize(
    "sample, fragment",
    [
        (lambda n, d, seed: np.zeros((n + 1, d)), "returned shape (5, 1), not (4, 1)"),
        (lambda n, d, seed: np.ones((n, d)), "points outside [0, 1)"),
        (lambda n, d, seed: np.full((n, d), np.nan), "points outside [0, 1)"),
    ],
)
def test_a_plugin_kind_s_bad_points_are_named_as_the_kind_s(kind, sample, fragment):
    register_design_kind(kind, sample)
    axis = Uncertain("mass_scale", 1.0, 3.0)
    design = SweepDesign(axes=(axis,), kind=kind, n_points=4, controllers=("hsmc",), seeds=1)
    with pytest.raises(BadInput, match=re.escape(f"design kind '{kind}'")) as info:
        design.points()
    assert fragment in str(info.value)


def test_a_kind_is_registered_once_under_a_new_name(kind):
    with pytest.raises(BadInput, match="must be a new, non-empty name"):
        register_design_kind("lhs", lambda n, d, seed: None)
    with pytest.raises(BadInput, match="must be callable"):
        register_design_kind(kind, "halton")
    with pytest.raises(BadInput, match="design = 'halton-x': must be one of grid, zip, random"):
        design_lib.check_kind("halton-x")
