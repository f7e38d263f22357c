"""The spread-weighted RTS smoother (pipeline/track/rts_smoother.py) on synthetic trajectories."""

from __future__ import annotations

import numpy as np
import pytest

from pipeline.core.errors import InputError
from pipeline.track.rts_smoother import robust_acceleration, rts_smooth


def _swing(n=90, amp=1.2, period=20.0):
    t = np.arange(n)
    return np.stack([amp * np.sin(2 * np.pi * t / period), 0.02 * t], axis=1)  # a fast swing, a drift


def test_smoothing_reduces_noise_and_keeps_a_fast_swing():
    truth = _swing()
    rng = np.random.default_rng(0)
    spread = np.full_like(truth, 0.05)
    noisy = truth + rng.normal(size=truth.shape) * spread
    out = rts_smooth(noisy, spread)
    raw_err = np.sqrt(np.mean((noisy - truth) ** 2))
    err = np.sqrt(np.mean((out - truth) ** 2))
    assert err < 0.7 * raw_err, (err, raw_err)
    # not over-smoothed: the swing keeps its amplitude (a 20-frame period at 1.2 rad)
    assert np.ptp(out[10:-10, 0]) > 0.95 * np.ptp(truth[10:-10, 0])


def test_a_lost_frame_with_a_wide_spread_is_filled_from_its_neighbours():
    truth = _swing()
    spread = np.full_like(truth, 0.01)
    noisy = truth.copy()
    noisy[40] += 0.8  # the tracker lost the performer for a frame...
    spread[40] = 0.5  # ...and its particles say so
    out = rts_smooth(noisy, spread)
    assert np.abs(out[40] - truth[40]).max() < 0.05
    # a confident frame is kept: the same jump with a narrow spread is believed much more
    believed = rts_smooth(noisy, np.full_like(truth, 0.01))
    assert np.abs(believed[40] - truth[40]).max() > 5 * np.abs(out[40] - truth[40]).max()


def test_periodic_dofs_are_unwrapped_and_put_back_on_their_branch():
    t = np.arange(40)
    angle = np.pi - 0.3 + 0.02 * t  # crosses +pi
    wrapped = (angle + np.pi) % (2 * np.pi) - np.pi
    spread = np.full((40, 1), 0.01)
    out = rts_smooth(wrapped[:, None], spread, periodic=np.array([True]))
    np.testing.assert_allclose(out[:, 0], wrapped, atol=1e-3)
    # without unwrapping the jump of 2 pi would be smoothed over
    assert np.abs(rts_smooth(wrapped[:, None], spread)[:, 0] - wrapped).max() > 0.1


def test_exact_data_is_a_fixed_point_and_bad_input_is_named():
    line = np.stack([np.linspace(0, 1, 20), np.linspace(2, -1, 20)], axis=1)  # constant velocity
    np.testing.assert_allclose(rts_smooth(line, np.full_like(line, 0.1)), line, atol=1e-6)
    assert robust_acceleration(line).tolist() == [1e-4, 1e-4]
    with pytest.raises(InputError, match="spread"):
        rts_smooth(line, np.full((19, 2), 0.1))
    with pytest.raises(InputError, match="spread"):
        rts_smooth(line, np.full((20, 2), -0.1))
