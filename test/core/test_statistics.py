import numpy as np
import pytest

from fan_ros.core import DimensionError, KeyStats, NonFiniteError, StreamingStats, compute_key_stats
from fan_ros.core.errors import ConfigurationError
from fan_ros.core.statistics import linear_quantile_ranks

NAMES = [f"d{i}" for i in range(14)]


def heavy_tailed(n, seed=0):
    rng = np.random.default_rng(seed)
    x = rng.standard_t(2.0, size=(n, 14))
    x[:, 3] *= 1e-3  # a narrow dimension
    x[:, 6] = rng.choice([0.0, 0.07], size=n)  # a gripper: two values
    return x


def test_exact_quantiles_match_numpy_default():
    x = heavy_tailed(20_001)
    stats = compute_key_stats(x, NAMES)
    np.testing.assert_array_equal(stats.q01, np.quantile(x, 0.01, axis=0))
    np.testing.assert_array_equal(stats.q99, np.quantile(x, 0.99, axis=0))
    np.testing.assert_allclose(stats.mean, x.mean(axis=0), rtol=0, atol=1e-12)
    np.testing.assert_allclose(stats.std, x.std(axis=0), rtol=1e-12)
    assert stats.count == 20_001
    np.testing.assert_array_equal(stats.min, x.min(axis=0))
    np.testing.assert_array_equal(stats.max, x.max(axis=0))


@pytest.mark.parametrize("n", [1, 2, 3, 101, 12_345])
def test_streaming_in_memory_and_selection_agree_with_numpy(n):
    x = heavy_tailed(n, seed=n)
    chunks = [x[i : i + 997] for i in range(0, n, 997)]
    in_memory = StreamingStats(NAMES).compute(lambda: iter(chunks))
    tiny = StreamingStats(NAMES, max_buffer_values=100)
    selected = tiny.compute(lambda: iter(chunks))
    # beyond the buffer: a histogram pass, then at least one pass resolving the ranks (more where a bin holds
    # more than the buffer's share per rank)
    assert (tiny.passes >= 3) if x.size > 100 else (tiny.passes == 1)
    for stats in (in_memory, selected):
        np.testing.assert_allclose(stats.q01, np.quantile(x, 0.01, axis=0), rtol=0, atol=1e-12)
        np.testing.assert_allclose(stats.q99, np.quantile(x, 0.99, axis=0), rtol=0, atol=1e-12)
        np.testing.assert_allclose(stats.mean, x.mean(axis=0), rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(stats.std, x.std(axis=0), rtol=1e-9, atol=1e-12)
        assert stats.count == n


def test_chan_merge_is_stable_for_offset_data():
    # Large offset, tiny variance: E[x^2]-E[x]^2 (the peers' formula) loses everything here; Chan's merge does not.
    rng = np.random.default_rng(3)
    x = 1e6 + rng.normal(0, 1e-3, size=(50_000, 14))
    stats = StreamingStats(NAMES).compute(lambda: (x[i : i + 1000] for i in range(0, len(x), 1000)))
    np.testing.assert_allclose(stats.std, x.std(axis=0), rtol=1e-6)


def test_linear_rank_definition():
    assert linear_quantile_ranks(101, 0.01) == (1, 2, pytest.approx(0.0))
    lo, hi, frac = linear_quantile_ranks(10, 0.99)
    assert (lo, hi) == (8, 9) and frac == pytest.approx(0.91)


def test_bad_samples_are_refused_with_names():
    x = heavy_tailed(10)
    x[4, 5] = np.nan
    with pytest.raises(NonFiniteError, match="sample 4 dimension 'd5'"):
        compute_key_stats(x, NAMES)
    with pytest.raises(DimensionError, match=r"\(n, 14\)"):
        compute_key_stats(np.zeros((5, 13)), NAMES)
    with pytest.raises(DimensionError, match="no samples"):
        compute_key_stats(np.zeros((0, 14)), NAMES)
    acc = StreamingStats(NAMES)
    with pytest.raises(DimensionError, match="no samples"):
        acc.finish()


def test_keystats_validates_and_is_read_only():
    good = compute_key_stats(heavy_tailed(100), NAMES)
    with pytest.raises(DimensionError, match="q01 > q99"):
        KeyStats(good.names, good.q99, good.q01, good.mean, good.std, good.min, good.max, good.count)
    with pytest.raises(DimensionError, match="expected shape"):
        KeyStats(good.names, good.q01[:13], good.q99, good.mean, good.std, good.min, good.max, good.count)
    with pytest.raises(ValueError):
        good.q01[0] = 1.0


def test_expanded_keeps_midpoint_and_scales_width():
    stats = compute_key_stats(heavy_tailed(1000), NAMES)
    wide = stats.expanded(2.5)
    np.testing.assert_allclose(0.5 * (wide.q01 + wide.q99), 0.5 * (stats.q01 + stats.q99), atol=1e-15)
    np.testing.assert_allclose(wide.width, 2.5 * stats.width, rtol=1e-12)


@pytest.mark.parametrize("n", [1, 2, 3, 4, 99, 100, 101, 199, 1000, 20_001, 65_537])
def test_exact_quantiles_equal_numpy_bit_for_bit(n):
    from fan_ros.core.statistics import exact_quantiles

    rng = np.random.default_rng(n)
    x = np.column_stack([rng.standard_t(1.5, n), rng.choice([0.0, 0.07], n), rng.normal(size=n), np.full(n, 0.25),
                         rng.integers(-3, 3, n).astype(float)])
    q01, q99 = exact_quantiles(np.ascontiguousarray(x.T))
    np.testing.assert_array_equal(q01, np.quantile(x, 0.01, axis=0))
    np.testing.assert_array_equal(q99, np.quantile(x, 0.99, axis=0))
    for q in (0.0, 0.5, 0.9, 1.0):
        (got,) = exact_quantiles(np.ascontiguousarray(x.T), (q,))
        np.testing.assert_array_equal(got, np.quantile(x, q, axis=0))


@pytest.mark.parametrize("kind", ["degenerate", "two_valued", "heavy_tailed", "sorted"])
def test_streaming_selection_stays_within_bounded_memory_and_exact(kind):
    """The bounded path holds the histogram and at most `max_buffer_values` samples, whatever the data: a
    dimension sitting on one value (the clamped left arm of single-arm data) or two (a gripper open or shut)
    once made it keep every sample of that value (121 MB for 45 MB of data); now such bins are split again or,
    holding one value, resolved with nothing kept."""
    import tracemalloc

    rng = np.random.default_rng(5)
    n = 400_000
    data = {
        "degenerate": lambda: np.concatenate([np.zeros((n, 7)), rng.normal(size=(n, 6)),
                                              rng.choice([0.0, 0.07], size=(n, 1))], axis=1),
        "two_valued": lambda: rng.choice([0.0, 1.0], size=(n, 14), p=[0.3, 0.7]),
        "heavy_tailed": lambda: rng.standard_cauchy(size=(n, 14)),
        "sorted": lambda: np.sort(rng.normal(size=(n, 14)), axis=0),
    }[kind]()
    chunks = [data[i:i + 16384] for i in range(0, n, 16384)]
    names = [f"d{i}" for i in range(14)]
    tracemalloc.start()
    try:
        stats = StreamingStats(names, max_buffer_values=100_000)  # 0.8 MB of samples for 45 MB of data
        result = stats.compute(lambda: iter(chunks))
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    q01, q99 = np.quantile(data, [0.01, 0.99], axis=0)
    assert np.array_equal(result.q01, q01) and np.array_equal(result.q99, q99)
    assert stats.passes >= 3
    # the fixed part: the 14 x 65,536 selection histogram and its cumulative sum (7.3 MB each)
    assert peak < 18e6, f"peak {peak / 1e6:.1f} MB"


# -- behaviour the mutation run (make mutants) found untested ---------------------------------------------------


def test_expanded_narrows_too_and_refuses_a_factor_that_is_not_positive():
    from fan_ros.core.errors import ConfigurationError

    stats = compute_key_stats(heavy_tailed(1000), NAMES)
    for factor in (0.5, 1.0):
        scaled = stats.expanded(factor)
        np.testing.assert_allclose(scaled.width, factor * stats.width, rtol=1e-12)
        np.testing.assert_allclose(scaled.q01 + scaled.q99, stats.q01 + stats.q99, atol=1e-15)
    for factor in (0.0, -2.5, float("nan")):
        with pytest.raises(ConfigurationError, match=f"expansion factor must be positive, got {factor}"):
            stats.expanded(factor)


def test_streaming_selection_when_the_wanted_rank_lies_in_the_first_sub_bin():
    """A bin too full to keep is split again; here both wanted ranks sit in the first of its sub-bins (a tight
    cluster at the bottom of a range stretched by a few outliers), where nothing lies below them, or in the
    second, with exactly one sample below."""
    rng = np.random.default_rng(3)
    n = 200_000
    data = np.column_stack([rng.uniform(0.0, 1e-3, n), rng.uniform(0.0, 1e-3, n)])
    data[rng.choice(n, 10, replace=False), 0] = 1e6  # one selection bin is 15 wide: the cluster fills bin 0
    data[rng.choice(n, 10, replace=False), 1] = -1e6  # and here the last one
    # and the second bin and second sub-bin: one sample lies below each (the minimum 0, and one just inside the
    # bin), the cluster just above it (bin width 1e6 / 65536, sub-bin width that / 4096)
    width = 1e6 / 65536
    sub = width / 4096
    c = rng.uniform(width + 1.2 * sub, width + 1.8 * sub, n)
    c[:12] = [0.0, width + 0.5 * sub] + [1e6] * 10
    data = np.column_stack([data, c])
    chunks = [data[i:i + 10_000] for i in range(0, n, 10_000)]
    stats = StreamingStats(["a", "b", "c"], max_buffer_values=1000)
    result = stats.compute(lambda: iter(chunks))
    assert stats.passes >= 4  # histogram, at least one refinement, then the kept samples
    np.testing.assert_array_equal(result.q01, np.quantile(data, 0.01, axis=0))
    np.testing.assert_array_equal(result.q99, np.quantile(data, 0.99, axis=0))


def test_the_buffer_counts_every_chunk_up_to_exactly_its_limit():
    rng = np.random.default_rng(4)
    chunks = [rng.normal(size=(10, 14)) for _ in range(8)]  # 140 values each, 1120 in all
    data = np.concatenate(chunks)
    for limit, overflowed in ((1120, False), (1119, True), (980, True)):
        stats = StreamingStats(NAMES, max_buffer_values=limit)
        for chunk in chunks:
            stats.add(chunk)
        assert stats.overflowed is overflowed, limit
        result = stats.finish(lambda: iter(chunks))
        assert (stats.passes > 1) is overflowed  # what did not fit is selected in further passes
        np.testing.assert_array_equal(result.q01, np.quantile(data, 0.01, axis=0))
        np.testing.assert_array_equal(result.q99, np.quantile(data, 0.99, axis=0))


def test_selection_takes_exactly_two_more_passes_when_every_wanted_bin_fits():
    rng = np.random.default_rng(6)
    data = rng.uniform(-1.0, 1.0, size=(50_000, 2))  # about one sample per selection bin
    chunks = [data[i:i + 5000] for i in range(0, len(data), 5000)]
    stats = StreamingStats(["a", "b"], max_buffer_values=5000)
    result = stats.compute(lambda: iter(chunks))
    assert stats.overflowed and stats.passes == 3  # the moments, the histogram, the kept samples
    np.testing.assert_array_equal(result.q99, np.quantile(data, 0.99, axis=0))


def test_a_constant_dimension_streams_without_numpy_warnings():
    import warnings

    data = np.column_stack([np.full(20_000, 0.25), np.random.default_rng(1).normal(size=20_000)])
    chunks = [data[i:i + 4000] for i in range(0, len(data), 4000)]
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # e.g. "invalid value encountered in divide" from a zero span
        result = StreamingStats(["c", "n"], max_buffer_values=1000).compute(lambda: iter(chunks))
    assert result.q01[0] == result.q99[0] == 0.25


def test_streaming_errors_name_what_is_being_computed():
    acc = StreamingStats(NAMES, what="left arm bag")
    with pytest.raises(DimensionError, match=r"^left arm bag: expected samples of shape \(n, 14\), got \(3, 13\)$"):
        acc.add(np.zeros((3, 13)))
    with pytest.raises(DimensionError, match="^left arm bag: no samples to compute statistics from$"):
        acc.finish()
    with pytest.raises(DimensionError, match="^samples: no samples"):
        StreamingStats(NAMES).finish()
    small = StreamingStats(NAMES, max_buffer_values=10, what="left arm bag")
    small.add(np.zeros((5, 14)))
    with pytest.raises(ConfigurationError, match="^left arm bag: 5 samples exceed the buffer; pass the source"):
        small.finish()
    changed = np.zeros((5, 14))
    changed[2, 3] = np.nan  # a source that changed since pass 1
    with pytest.raises(NonFiniteError, match="^left arm bag: 1 non-finite value.*sample 2 dimension 'd3'$"):
        small.finish(lambda: iter([changed]))


def test_a_bin_still_too_full_after_the_last_refinement_keeps_its_samples_and_stays_exact():
    """Distinct values packed closer than 2 / (65536 x 4096^8) (here within 1e-200 of zero, in a range of 2) are
    never split apart: after MAX_REFINEMENTS the bin's samples are kept whatever their number."""
    rng = np.random.default_rng(8)
    n = 50_000
    data = rng.uniform(0.0, 1e-200, (n, 1))
    data[:5, 0], data[5:10, 0] = -1.0, 1.0
    chunks = [data[i:i + 5000] for i in range(0, n, 5000)]
    stats = StreamingStats(["tiny"], max_buffer_values=100)
    result = stats.compute(lambda: iter(chunks))
    assert stats.passes == 2 + StreamingStats.MAX_REFINEMENTS + 1
    np.testing.assert_array_equal(result.q01, np.quantile(data, 0.01, axis=0))
    np.testing.assert_array_equal(result.q99, np.quantile(data, 0.99, axis=0))
