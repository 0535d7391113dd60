import warnings

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from fan_ros.core import DegenerateDimensionWarning, DimensionError, MissingKeyError, NonFiniteError, QuantileNormalizer
from fan_ros.core.statistics import KeyStats

NAMES = tuple(f"d{i}" for i in range(14))
finite = st.floats(min_value=-1e3, max_value=1e3, allow_nan=False, allow_infinity=False)


@st.composite
def normalizers(draw):
    q01 = draw(hnp.arrays(np.float64, 14, elements=finite))
    width = draw(hnp.arrays(np.float64, 14, elements=st.floats(min_value=0.0, max_value=1e3)))
    return QuantileNormalizer(NAMES, q01, q01 + width)


@settings(max_examples=300, deadline=None)
@given(normalizers(), hnp.arrays(np.float64, st.tuples(st.integers(0, 5), st.just(14)), elements=finite))
def test_denormalize_inverts_normalize(normalizer, x):
    roundtrip = normalizer.denormalize(normalizer.normalize(x))
    np.testing.assert_allclose(roundtrip, x, rtol=0, atol=1e-9)


def test_equation_2_and_3_exactly():
    n = QuantileNormalizer(NAMES, np.full(14, -0.5), np.full(14, 1.5), eps=1e-6)
    x = np.linspace(-1, 2, 14)
    expected = 2 * (x + 0.5) / (2.0 + 1e-6) - 1
    np.testing.assert_array_equal(n.normalize(x), expected)
    assert n.normalize(np.full(14, -0.5))[0] == -1.0
    np.testing.assert_allclose(n.normalize(np.full(14, 1.5)), 1.0, atol=1e-6)


def test_vectorised_over_leading_axes():
    n = QuantileNormalizer(NAMES, np.zeros(14), np.ones(14))
    x = np.random.default_rng(0).random((3, 4, 14))
    assert n.normalize(x).shape == (3, 4, 14)
    np.testing.assert_allclose(n.normalize(x)[2, 1], n.normalize(x[2, 1]))


def test_wrong_dimension_nan_and_missing_key_are_errors():
    n = QuantileNormalizer(NAMES, np.zeros(14), np.ones(14))
    with pytest.raises(DimensionError, match=r"\(\.\.\., 14\)"):
        n.normalize(np.zeros(13))
    with pytest.raises(DimensionError):
        n.denormalize(np.zeros((2, 15)))
    bad = np.zeros(14)
    bad[9] = np.nan
    with pytest.raises(NonFiniteError, match="'d9'"):
        n.normalize(bad)
    bad[9] = np.inf
    with pytest.raises(NonFiniteError, match="'d9'"):
        n.denormalize(bad)
    values = {name: 0.0 for name in NAMES}
    del values["d3"]
    with pytest.raises(MissingKeyError, match="d3"):
        n.normalize_mapping(values)
    values["d3"] = 0.0
    values["extra"] = 1.0
    with pytest.raises(DimensionError, match="extra"):
        n.normalize_mapping(values)


def test_near_constant_dimensions_are_reported():
    q01 = np.zeros(14)
    q99 = np.ones(14)
    q99[:7] = 0.0  # the clamped left arm of single-arm data
    stats = KeyStats(NAMES, q01, q99, np.zeros(14), np.zeros(14), q01, q99, 10)
    with pytest.warns(DegenerateDimensionWarning, match="d0"):
        n = QuantileNormalizer.from_stats(stats)
    assert n.degenerate_names == NAMES[:7]
    # a zero delta stays exactly representable, and the explosion of a small change is visible
    assert n.normalize(np.zeros(14))[0] == -1.0
    assert n.normalize(np.full(14, 1e-4))[0] > 100
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        QuantileNormalizer.from_stats(stats, warn=False)


def test_saturation_share_per_dim():
    n = QuantileNormalizer(NAMES, np.zeros(14), np.ones(14), eps=1e-12)
    y = np.zeros((4, 14))
    y[0, 2] = 1.5
    y[1, 2] = -2.0
    y[3, 5] = 1.0  # on the boundary: inside
    share = n.saturation(y)
    assert share[2] == 0.5 and share[5] == 0.0 and share.sum() == 0.5


def test_invalid_parameters():
    with pytest.raises(DimensionError, match="q01 > q99"):
        QuantileNormalizer(NAMES, np.ones(14), np.zeros(14))
    with pytest.raises(ValueError, match="eps"):
        QuantileNormalizer(NAMES, np.zeros(14), np.ones(14), eps=0.0)
    with pytest.raises(NonFiniteError):
        QuantileNormalizer(NAMES, np.full(14, np.nan), np.ones(14))
