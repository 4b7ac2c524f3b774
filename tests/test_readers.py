"""One check of a file's keys (issue 37): every kind of file names the first unknown key
and the allowed ones in the same words."""

import json

import pytest

from ipcjax.errors import BadInput

CASES = {
    "design": ("d.toml", 'controllers = ["hsmc"]\ncolour = 1\n', "colour"),
    "reliability model": (
        "m.toml",
        'controller = "hsmc"\nlimti = "failure"\n[inputs.mass_scale]\ndist = "lognormal"\n'
        "mu = 0.0\nsigma = 0.1\n",
        "limti",
    ),
    "correlation": (
        "c.toml",
        'controller = "hsmc"\n[inputs.mass_scale]\ndist = "lognormal"\nmu = 0.0\nsigma = 0.1\n'
        '[inputs.shock_amplitude]\ndist = "normal"\nmu = 0.0\nsigma = 1.0\n'
        '[[correlation]]\nbetween = ["mass_scale", "shock_amplitude"]\nr = 0.5\n',
        "r",
    ),
    "tuning file": ("t.toml", 'controller = "hsmc"\nstpes = 3\n', "stpes"),
    "axis table": ("a.toml", '[axes.mass_scale]\nlow = 0.5\nhigh = 2.0\nnmu = 3\n', "nmu"),
    "gains file": ("g.json", json.dumps({"controller": "hsmc", "gains": {}, "gain": {}}), "gain"),
}


def _read(kind, path):
    from ipcjax.gainsfile import read_gains
    from ipcjax.reliability import load_model
    from ipcjax.sweep.design import load_design
    from ipcjax.tuning.config import load_config

    if kind in ("design", "axis table"):
        return load_design(path)
    if kind in ("reliability model", "correlation"):
        return load_model(path)
    if kind == "tuning file":
        return load_config(path)
    return read_gains(path)


@pytest.mark.parametrize("kind", sorted(CASES))
def test_every_reader_names_the_unknown_key_and_the_allowed_ones(tmp_path, kind):
    name, text, key = CASES[kind]
    (tmp_path / name).write_text(text)
    with pytest.raises(BadInput) as info:
        _read(kind, tmp_path / name)
    message = str(info.value)
    assert f"unknown key {key!r}: allowed keys are " in message, message
    assert "\n" not in message
