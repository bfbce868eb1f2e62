"""Bad input gets a ValueError naming the argument."""

from __future__ import annotations

import numpy as np
import pytest

from tasks.solve import bearing, mttr


def _ok():
    t = np.zeros((8, 9), bool)
    t[3, 4] = True
    return t, (np.zeros((8, 9)), np.zeros((8, 9)))


def _call(**over):
    t, flow = _ok()
    kw = dict(target=t, flow=flow, spacing=1.0, control=1.0, horizon=10.0)
    kw.update(over)
    target = kw.pop("target")
    flow = kw.pop("flow")
    return mttr(target, flow, **kw)


def test_valid_call_works():
    V = _call()
    assert V[3, 4] == 0 and np.isfinite(V).all() and V.max() > 4.0


@pytest.mark.parametrize("bad, match", [
    (np.nan, "flow u"), (np.inf, "flow u"),
])
def test_nonfinite_flow(bad, match):
    t, (u, v) = _ok()
    u[2, 2] = bad
    with pytest.raises(ValueError, match=match):
        _call(flow=(u, v))
    v[1, 1] = bad
    with pytest.raises(ValueError, match="flow"):
        _call(flow=(np.zeros_like(u), v))


def test_shape_mismatch():
    t, (u, v) = _ok()
    with pytest.raises(ValueError, match="flow v has shape"):
        _call(flow=(u, v[:, :-1]))
    with pytest.raises(ValueError, match="avoid has shape"):
        _call(avoid=np.zeros((3, 3), bool))
    with pytest.raises(ValueError, match="flow must be a pair"):
        _call(flow=u)


def test_empty_target():
    with pytest.raises(ValueError, match="target is empty"):
        _call(target=np.zeros((8, 9), bool))


@pytest.mark.parametrize("spacing", [0.0, -1.0, (1.0, 0.0), (1.0, -2.0), np.nan, (1.0, 2.0, 3.0)])
def test_bad_spacing(spacing):
    with pytest.raises(ValueError, match="spacing"):
        _call(spacing=spacing)


@pytest.mark.parametrize("horizon", [0.0, -5.0, np.inf, np.nan])
def test_bad_horizon(horizon):
    with pytest.raises(ValueError, match="horizon"):
        _call(horizon=horizon)


@pytest.mark.parametrize("b", [1.0, 1.5])
def test_disturbance_not_below_control(b):
    with pytest.raises(ValueError, match="disturbance"):
        _call(disturbance=b)


def test_bad_control_accuracy_and_masks():
    with pytest.raises(ValueError, match="control"):
        _call(control=0.0)
    with pytest.raises(ValueError, match="disturbance"):
        _call(disturbance=-0.1)
    with pytest.raises(ValueError, match="accuracy"):
        _call(accuracy="ultra")
    with pytest.raises(ValueError, match="target must be a boolean"):
        _call(target=np.full((8, 9), 0.5))
    with pytest.raises(ValueError, match="target must be a 2-D"):
        _call(target=np.ones(5, bool))
    with pytest.raises(ValueError, match="V must be a 2-D"):
        bearing(np.zeros(4), 1.0)
    with pytest.raises(ValueError, match="spacing"):
        bearing(np.zeros((4, 4)), -1.0)


def test_progress_is_silent_without_a_tty(capfd):
    _call(progress=True)
    out, err = capfd.readouterr()
    assert out == "" and err == ""
