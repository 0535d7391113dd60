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


# -- behaviour the mutation run (make mutants) found untested ---------------------------------------------------


def test_normalize_mapping_matches_values_by_name_whatever_their_order():
    n = QuantileNormalizer(NAMES, np.arange(14.0), np.arange(14.0) + 2.0)
    x = np.linspace(-3, 20, 14)
    by_name = {name: int(v) if i % 2 else float(v) for i, (name, v) in reversed(list(enumerate(zip(NAMES, x))))}
    expected = n.normalize(np.array([by_name[name] for name in NAMES], dtype=np.float64))
    np.testing.assert_array_equal(n.normalize_mapping(by_name), expected)
    assert n.normalize_mapping(by_name).dtype == np.float64


def test_from_stats_keeps_the_eps_it_is_given():
    q01, q99 = np.zeros(14), np.ones(14)
    stats = KeyStats(NAMES, q01, q99, np.zeros(14), np.zeros(14), q01, q99, 10)
    n = QuantileNormalizer.from_stats(stats, eps=1e-3)
    assert n.eps == 1e-3
    np.testing.assert_array_equal(n.normalize(np.ones(14)), 2.0 / (1.0 + 1e-3) - 1.0)


def test_the_coordinate_system_is_a_read_only_float64_copy():
    q01 = np.zeros(14, dtype=np.float32) + np.float32(0.1)
    q99 = np.ones(14, dtype=np.float32)
    n = QuantileNormalizer(list(NAMES), q01, q99)
    assert n.names == NAMES
    for field in (n.q01, n.q99):
        assert field.dtype == np.float64 and not field.flags.writeable
        with pytest.raises(ValueError, match="read-only"):
            field[0] = 5.0
    assert n.q01[0] == float(np.float32(0.1))  # the float32 value, exactly, in float64
    q01[0] = 0.5  # the caller's array is not the normalizer's
    assert n.q01[0] == float(np.float32(0.1))
    ints = n.normalize(np.zeros(14, dtype=np.int64))
    assert ints.dtype == np.float64 and ints[1] == 2.0 * (0 - n.q01[1]) / (n.q99[1] - n.q01[1] + n.eps) - 1.0


def test_saturation_of_one_row_of_a_vector_and_of_nothing():
    n = QuantileNormalizer(NAMES, np.zeros(14), np.ones(14))
    one = np.zeros(14)
    one[0] = 2.0
    np.testing.assert_array_equal(n.saturation(one), np.eye(14)[0])
    np.testing.assert_array_equal(n.saturation(one[None, :]), np.eye(14)[0])
    empty = n.saturation(np.zeros((0, 14)))
    assert empty.shape == (14,) and not empty.any()


def test_errors_name_the_operation_the_dims_and_the_bad_dims_only():
    n = QuantileNormalizer(NAMES, np.zeros(14), np.ones(14))
    for call, what in ((n.normalize, "normalize input"), (n.denormalize, "denormalize input"),
                       (n.saturation, "saturation input")):
        with pytest.raises(DimensionError, match=rf"^{what}: expected shape \(\.\.\., 14\) for dims d0..d13, got \(13,\)$"):
            call(np.zeros(13))
        bad = np.zeros(14)
        bad[9] = np.nan
        with pytest.raises(NonFiniteError, match=rf"^{what}: non-finite value nan in dimension 'd9'$"):
            call(bad)
    for field in ("q01", "q99"):
        args = {"q01": np.zeros(14), "q99": np.ones(14), field: np.zeros(13)}
        with pytest.raises(DimensionError, match=rf"^normalizer {field}: expected shape \(14,\), got \(13,\)$"):
            QuantileNormalizer(NAMES, args["q01"], args["q99"])
        args[field] = np.full(14, np.inf)
        with pytest.raises(NonFiniteError, match=rf"^normalizer {field}: non-finite value inf in dimension 'd0'$"):
            QuantileNormalizer(NAMES, args["q01"], args["q99"])
    q01, q99 = np.zeros(14), np.zeros(14)  # equal ends are allowed (a constant dim), only q01 > q99 is not
    q01[1] = 1.0
    with pytest.raises(DimensionError, match=r"^normalizer: q01 > q99 for \['d1'\]$"):
        QuantileNormalizer(NAMES, q01, q99)
