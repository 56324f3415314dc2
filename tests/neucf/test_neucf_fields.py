"""Field elements: kernels, circular convolution, selection dynamics, pause field."""
from __future__ import annotations

import numpy as np
import pytest

from neucf_hw.neucf import DynamicField, FieldParams, NeuCFParams
from neucf_hw.neucf.architecture import NeuCFFields, TargetCue
from neucf_hw.neucf.fields import circulant, gauss_norm, sigmoid
from neucf_hw.neucf.policy import relative_desirability


def test_kernel_shape_matches_reference_numbers() -> None:
    k = NeuCFParams().reach.kernel()  # c_exc 18, c_inh 30, g 0.8
    assert k.size == 181 and k[90] == pytest.approx(0.33, abs=0.01)
    assert k[90 + 10] == pytest.approx(-0.90, abs=0.01)
    assert k[90 + 20] == pytest.approx(-1.07, abs=0.01)
    assert np.all(k[90 + 4:] < 0)
    assert gauss_norm(181, 5.0).sum() == pytest.approx(1.0)


def test_circulant_is_circular_convolution() -> None:
    rng = np.random.default_rng(0)
    k, v = rng.normal(size=181), rng.normal(size=181)
    direct = np.array([sum(k[(i - j + 90) % 181] * v[j] for j in range(181)) for i in range(181)])
    np.testing.assert_allclose(circulant(k) @ v, direct, atol=1e-10)
    # wrap-around: an impulse at neuron 0 spreads to neuron 180
    imp = np.zeros(181)
    imp[0] = 1.0
    out = circulant(gauss_norm(181, 5.0)) @ imp
    assert out[180] == pytest.approx(out[1])


def test_single_input_forms_bump_at_stimulus() -> None:
    f = DynamicField("reach", NeuCFParams().reach, np.random.default_rng(1))
    stim = 8.0 * np.exp(-0.5 * ((np.arange(181) - 68) / 5.0) ** 2)
    for _ in range(60):
        f.step(stim)
    out = f.output
    assert out.max() > 0.9 and abs(int(np.argmax(out)) - 68) <= 1
    assert out[(np.arange(181) < 40) | (np.arange(181) > 100)].max() < 0.05


def test_two_inputs_winner_take_all() -> None:
    p = NeuCFParams()
    fields = NeuCFFields(p, np.random.default_rng(3))
    cues = [TargetCue(neuron=67.5, value=1.0), TargetCue(neuron=112.5, value=1.0)]
    for _ in range(400):
        fields.step(cues, stop_present=False, costs=None)
    out = fields.reach.output
    left, right = out[:90].max(), out[91:].max()
    assert max(left, right) > 0.9 and min(left, right) < p.active_threshold


def test_pause_field_suppresses_reach_field() -> None:
    p = NeuCFParams()
    fields = NeuCFFields(p, np.random.default_rng(2))
    cues = [TargetCue(neuron=88.0, value=1.0)]
    for _ in range(60):
        fields.step(cues, stop_present=False, costs=None)
    assert fields.reach.output.max() > 0.9 and fields.pause_level < 0.05
    for _ in range(10):
        fields.step(cues, stop_present=True, costs=None)
    assert fields.pause_level > p.pause_threshold
    assert fields.reach.output.max() < p.active_threshold
    for _ in range(80):  # stop removed: pause decays, reach recovers
        fields.step(cues, stop_present=False, costs=None)
    assert fields.pause_level < 0.05 and fields.reach.output.max() > 0.9


def test_relative_desirability_normalises_active_set() -> None:
    f = np.zeros(181)
    f[10:13] = [0.5, 1.0, 0.5]
    f[100] = 0.1  # below the active threshold
    nu = relative_desirability(f, 0.2)
    assert nu.sum() == pytest.approx(1.0) and nu[100] == 0 and nu[11] == pytest.approx(0.5)
    assert relative_desirability(np.zeros(181), 0.2).sum() == 0


def test_sigmoid_and_validation() -> None:
    assert sigmoid(np.array([0.0]), 1.0)[0] == pytest.approx(0.5)
    with pytest.raises(ValueError, match="tau"):
        DynamicField("x", FieldParams(tau=0.5), np.random.default_rng(0))
