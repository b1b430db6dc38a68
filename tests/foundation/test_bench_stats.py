"""The benchmarks' one definition of p50 and p95 (benchmarks/stats.py)."""
from benchmarks.stats import p50, p95, percentile, percentile_ms, summary


def test_p50_is_the_median_and_p95_interpolates_between_ranks():
    xs = [5.0, 1.0, 4.0, 2.0, 3.0]
    assert p50(xs) == 3.0
    assert p50([1.0, 2.0, 3.0, 10.0]) == 2.5
    # 20 samples 1..20: rank 0.95 * 19 = 18.05 lies between 19 and 20
    assert abs(p95([float(i) for i in range(1, 21)]) - 19.05) < 1e-12


def test_no_sample_gives_none_not_a_number():
    assert percentile([], 50) is None
    assert percentile_ms([], 95) is None
    assert summary([]) == {"median": None, "p95": None, "n": 0}


def test_summary_and_milliseconds_round_as_asked():
    assert summary([0.1234, 0.5678], 2) == {"median": 0.35, "p95": 0.55, "n": 2}
    assert percentile_ms([0.0012345], 50, 2) == 1.23
