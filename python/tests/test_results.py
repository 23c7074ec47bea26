"""The pure-Python layer the analysis scripts share: revdmp.stats (median,
nearest-rank quantile, mean) and the CSV loaders of revdmp.results (rows,
arrays and DataFrames of one file hold the same doubles)."""

import math

import numpy as np
import pytest

from revdmp import results, stats

NAN, INF = float("nan"), float("inf")


def test_median_definition():
    assert stats.median([3.0, 1.0, 2.0]) == 2.0
    assert stats.median([4.0, 1.0, 3.0, 2.0]) == 2.5
    assert stats.median([1, 2, 3, 4]) == 2.5  # ints are numbers too
    assert stats.median([NAN, None, 5.0]) == 5.0  # missing values skipped
    assert stats.median([1.0, INF, INF]) == INF  # infinities are values
    assert math.isnan(stats.median([])) and math.isnan(stats.median([NAN, None]))


def test_median_and_quantile_equal_numpy_on_random_data():
    rng = np.random.default_rng(7)
    for n in (1, 2, 7, 37, 200):
        v = rng.lognormal(size=n)
        assert stats.median(v) == np.median(v)
        assert stats.median(list(v)) == np.median(v)
        for q in (0.05, 0.25, 0.5, 0.9, 0.99):
            # numpy's inverted_cdf is the nearest-rank definition
            assert stats.quantile(v, q) == np.quantile(v, q, method="inverted_cdf"), (n, q)


def test_quantile_is_the_nearest_rank():
    # the ceil(q n)-th smallest: at least q n values are <= it, fewer are < it
    v = [float(x) for x in (9, 1, 7, 3, 5, 2, 8, 4, 6, 10, 11)]
    n = len(v)
    for q in np.linspace(0.0, 1.0, 41):
        x = stats.quantile(v, q)
        assert x in v
        assert sum(1 for y in v if y <= x) >= q * n - 1e-12
        assert sum(1 for y in v if y < x) < max(q * n, 1)
    assert stats.quantile(v, 0.0) == 1.0 and stats.quantile(v, 1.0) == 11.0
    assert stats.quantile([2.0, NAN, INF, None], 0.9) == INF
    assert math.isnan(stats.quantile([], 0.5))
    with pytest.raises(ValueError, match="q = 1.5"):
        stats.quantile(v, 1.5)


def test_mean_of_the_finite_values():
    assert stats.mean([1.0, 2.0, NAN, INF, -INF, None, 6.0]) == 3.0
    assert math.isnan(stats.mean([INF, NAN]))
    assert stats.finite([1.0, INF, NAN, 2]) == [1.0, 2]


@pytest.mark.parametrize("fn", [stats.median, stats.mean, lambda v: stats.quantile(v, 0.5)])
def test_non_numbers_raise(fn):
    with pytest.raises(TypeError, match="'ok' is not a number"):
        fn([1.0, "ok"])
    with pytest.raises(TypeError, match="True is not a number"):
        fn([1.0, True])


def test_loaders_agree(tmp_path):
    p = tmp_path / "m.csv"
    p.write_text("demo,model,rmse_pct,recovery_T,status\n"
                 "lasa/Angle.mat#0,rdmp_two,0.123457,inf,ok\n"
                 "lasa/Angle.mat#1,sd,1e-07,nan,failed: escape\n"
                 "data/x.csv#0,dmp,3.33333,-inf,ok\n")
    rows = results.read_rows(str(p))
    assert rows[0] == {"demo": "lasa/Angle.mat#0", "model": "rdmp_two", "rmse_pct": 0.123457, "recovery_T": INF,
                       "status": "ok"}
    assert math.isnan(rows[1]["recovery_T"]) and rows[2]["recovery_T"] == -INF
    arr = results.table_arrays(str(p))
    df = results.read_table(str(p))
    for col in ("rmse_pct", "recovery_T"):
        assert arr[col].dtype == float
        np.testing.assert_array_equal(arr[col], [r[col] for r in rows])
        np.testing.assert_array_equal(df[col].to_numpy(), arr[col])
    assert list(arr["status"]) == ["ok", "failed: escape", "ok"]
    assert results.parse_cell("x1") == "x1" and results.parse_cell(None) is None


def test_short_row_cells_are_none(tmp_path):
    p = tmp_path / "short.csv"
    p.write_text("a,b\n1,2\n3\n")
    rows = results.read_rows(str(p))
    assert rows[1] == {"a": 3.0, "b": None}
    assert results.table_arrays(str(p))["b"].dtype.kind == "U"
