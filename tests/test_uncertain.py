"""One uncertain-parameter type: values, a range (linear or log, declared) or a
distribution, with its maps to the unit cube and to standard-normal space."""

import math

import numpy as np
import pytest
from scipy import stats

from ipcjax.figures.ticks import is_scale
from ipcjax.sensitivity.inputs import Input
from ipcjax.sweep.design import Axis, SweepDesign, design_from_dict
from ipcjax.uncertain import Uncertain, from_table
from ipcjax.worstcase.box import Box, box_from_dict

U = np.array([1e-6, 0.025, 0.3, 0.5, 0.9, 0.975, 1 - 1e-6])


@pytest.mark.parametrize(
    "kw",
    [
        {"name": "shock_amplitude", "low": -2.0, "high": 6.0},
        {"name": "mass_scale", "low": 0.25, "high": 4.0, "log": True},
        {"name": "mass_scale", "dist": "loguniform", "low": 0.25, "high": 4.0},
        {"name": "shock_amplitude", "dist": "normal", "mu": 1.0, "sigma": 2.0},
        {"name": "mass_scale", "dist": "lognormal", "mu": 0.1, "sigma": 0.3},
        {"name": "mass_scale", "dist": "truncnormal", "mu": 1, "sigma": 0.5, "low": 0.2, "high": 3},
    ],
)
def test_unit_and_normal_maps_invert_each_other(kw):
    p = Uncertain(**kw)
    v = p.from_unit(U)
    assert np.all(np.diff(v) > 0)  # monotone
    np.testing.assert_allclose(p.to_unit(v), U, rtol=1e-9, atol=1e-12)
    z = np.array([-5.0, -1.0, 0.0, 2.0, 5.0])
    np.testing.assert_allclose(p.to_normal(p.from_normal(z)), z, rtol=1e-7, atol=1e-7)
    if p.bounded:
        assert p.low <= v.min() and v.max() <= p.high


def test_the_distributions_are_the_textbook_ones():
    n = Uncertain("shock_amplitude", dist="normal", mu=1.0, sigma=2.0)
    assert n.from_unit(0.975) == pytest.approx(1.0 + 2.0 * 1.959963984540054)
    assert n.from_normal(-9.0) == -17.0  # exact in the tail: no CDF on the way
    ln = Uncertain("mass_scale", dist="lognormal", mu=0.1, sigma=0.3)
    assert ln.from_normal(1.0) == pytest.approx(math.exp(0.4))
    assert ln.from_unit(0.5) == pytest.approx(math.exp(0.1))  # the median
    lu = Uncertain("mass_scale", 0.25, 4.0, log=True)
    assert lu.from_unit(0.5) == pytest.approx(1.0)  # the geometric midpoint
    tn = Uncertain("mass_scale", dist="truncnormal", mu=1.0, sigma=0.5, low=0.2, high=3.0)
    ref = stats.truncnorm((0.2 - 1) / 0.5, (3 - 1) / 0.5, loc=1.0, scale=0.5)
    np.testing.assert_allclose(tn.from_unit(U), ref.ppf(U))


@pytest.mark.parametrize(
    "kw,fragment",
    [
        ({"name": "mass_scale", "dist": "normal", "mu": 1.0, "sigma": 0.2}, "use lognormal"),
        ({"name": "mass_scale", "dist": "truncnormal", "mu": 1.0, "sigma": 0.2}, "needs high, low"),
        ({"name": "mass_scale", "dist": "lognormal", "mu": 0.0, "sigma": 0.0}, "sigma = 0"),
        ({"name": "mass_scale", "dist": "weibull", "mu": 0.0, "sigma": 1.0}, "must be one of"),
        ({"name": "mass_scale", "dist": "uniform", "low": 1.0, "high": 2.0, "mu": 1.0}, "not take"),
        ({"name": "mass_scale", "low": 0.0, "high": 2.0, "log": True}, "must be > 0"),
        ({"name": "mass_scale", "values": (1.0,), "low": 0.5}, "give one of them"),
        ({"name": "wind", "low": 0.0, "high": 1.0}, "'wind': unknown"),
    ],
)
def test_impossible_declarations_are_one_line_errors(kw, fragment):
    with pytest.raises(ValueError, match=fragment.replace("(", r"\(")):
        Uncertain(**kw)


def test_axes_inputs_and_boxes_are_the_one_type():
    for p in (Axis("mass_scale", 0.5, 2.0, num=3), Input("mass_scale", 0.5, 2.0)):
        assert isinstance(p, Uncertain)
    box = Box((Input("mass_scale", 0.5, 2.0, log=True),))
    assert isinstance(box.dims[0], Uncertain)
    with pytest.raises(ValueError, match="each dimension is a range"):
        Box((Uncertain("shock_amplitude", dist="normal", mu=0.0, sigma=1.0),))
    with pytest.raises(ValueError, match="unknown key 'dist'"):
        box_from_dict({"mass_scale": {"low": 0.5, "high": 2.0, "dist": "uniform"}})
    with pytest.raises(ValueError, match="input shock_amplitude: needs a range"):
        Input("shock_amplitude", dist="normal", mu=0.0, sigma=1.0)


def test_a_design_samples_a_distribution_axis_and_grids_its_quantiles():
    d = design_from_dict(
        {
            "design": "random",
            "n_points": 4000,
            "controllers": ["hnftsm"],
            "axes": {"mass_scale": {"dist": "lognormal", "mu": 0.2, "sigma": 0.3}},
        }
    )
    logs = np.log(d.points().mass_scale.to_numpy())
    # mean and deviation of log(mass_scale) within 5 standard errors of mu and sigma
    assert abs(logs.mean() - 0.2) < 5 * 0.3 / math.sqrt(4000)
    assert abs(logs.std() - 0.3) < 5 * 0.3 / math.sqrt(2 * 4000)
    grid = Axis("mass_scale", num=4, dist="lognormal", mu=0.0, sigma=0.3).grid()
    np.testing.assert_allclose(np.log(grid), 0.3 * stats.norm.ppf([0.125, 0.375, 0.625, 0.875]))
    # a manifest of a design without distributions is what it was before they existed
    plain = SweepDesign(axes=(Axis("mass_scale", 0.5, 2.0, num=3),)).to_dict()["axes"][0]
    assert set(plain) == {"name", "low", "high", "num", "values", "log"}


def test_toml_tables_name_their_file_and_key():
    with pytest.raises(ValueError, match="axis mass_scale: unknown key 'mean'"):
        from_table("mass_scale", {"mean": 1.0}, "axis")
    p = from_table("shock_amplitude", {"dist": "normal", "mu": 0.0, "sigma": 2.0}, "inputs")
    assert p.dist == "normal" and p.sigma == 2.0


def test_log_scale_is_declared_with_the_name_not_guessed():
    assert is_scale("mass_scale") and is_scale("length_scale") and is_scale("cart_mass_scale")
    assert not is_scale("shock_amplitude") and not is_scale("gains.k1")
