"""Phantoms: the bundled measured map, CSV round trip and malformed files, the paper's GP
draws (statistics against the SE kernel), random inclusion phantoms, bilinear lookup."""
from importlib import resources

import numpy as np
import pytest
from scipy.interpolate import RegularGridInterpolator

from palpation.errors import PhantomError
from palpation.phantom import STIFFNESS_SCALE, Phantom


def write_csv(path, rows, header="x_mm,y_mm,stiffness"):
    path.write_text(header + "\n" + "\n".join(",".join(str(v) for v in r) for r in rows) + "\n")
    return path


def grid_rows(nx=4, ny=3, dx=2.0, dy=1.5, f=lambda x, y: 1.0 + x + 10 * y):
    return [[ix * dx, iy * dy, f(ix * dx, iy * dy)] for iy in range(ny) for ix in range(nx)]


# -- bundled -----------------------------------------------------------------------------

def test_load_2tumors():
    ph = Phantom.load("2tumors")
    assert ph.values.shape == (51, 51)
    assert ph.extent == pytest.approx((0.0782, 0.0842), abs=1e-4)
    assert ph.name == "2tumors"
    assert ph.values.min() >= 0 and 4.0 < ph.values.max() < 4.6     # inclusions about 4.3
    # same numbers as an independent read of the bundled file
    ref = resources.files("palpation") / "data" / "phantom_2tumors" / "stiffness_map.csv"
    raw = np.loadtxt(ref.open(), delimiter=",", skiprows=1)
    raw = raw[np.lexsort((raw[:, 0], raw[:, 1]))]                  # y slow, x fast
    np.testing.assert_array_equal(ph.values.ravel(), raw[:, 2])
    np.testing.assert_allclose(ph.grid.x, np.unique(raw[:, 0]) / 1000, atol=1e-9)  # file: 1e-6 mm
    np.testing.assert_allclose(ph.grid.y, np.unique(raw[:, 1]) / 1000, atol=1e-9)


def test_bundled_licence_notice_ships():
    readme = resources.files("palpation") / "data" / "phantom_2tumors" / "README.md"
    assert "MIT License" in readme.read_text()


def test_load_unknown_name():
    with pytest.raises(PhantomError, match="2tumors"):
        Phantom.load("3tumors")


# -- CSV ---------------------------------------------------------------------------------

def test_csv_round_trip_any_row_order(tmp_path):
    rng = np.random.default_rng(0)
    values = rng.uniform(0.1, 5.0, (7, 9))                       # (ny, nx)
    ph = Phantom.from_array(values, (0.08, 0.06))
    rows = [[1000 * x, 1000 * y, values[iy, ix]]
            for iy, y in enumerate(ph.grid.y) for ix, x in enumerate(ph.grid.x)]
    rows = [rows[i] for i in rng.permutation(len(rows))]
    back = Phantom.from_csv(write_csv(tmp_path / "map.csv", [[repr(float(v)) for v in r] for r in rows]))
    np.testing.assert_array_equal(back.values, values)
    assert back.extent == pytest.approx((0.08, 0.06), rel=1e-12)
    np.testing.assert_allclose(back.grid.x, ph.grid.x, rtol=1e-12)
    assert back.name == "map"


@pytest.mark.parametrize("case, key", [
    ("not_a_grid", "grid"),
    ("missing_cell", "missing"),
    ("duplicate_cell", "grid"),
    ("uneven", "evenly spaced"),
    ("offset", "evenly spaced from 0"),
    ("nan", "NaN"),
    ("empty_cell", "NaN"),
    ("negative", "negative"),
    ("missing_column", "stiffness"),
    ("not_a_number", "not a number"),
])
def test_malformed_csv(tmp_path, case, key):
    rows = grid_rows()
    header = "x_mm,y_mm,stiffness"
    if case == "not_a_grid":
        rows = [[float(x), float(y), 1.0] for x, y in np.random.default_rng(1).uniform(0, 10, (12, 2))]
    elif case == "missing_cell":
        del rows[5]
    elif case == "duplicate_cell":
        rows.append(rows[3])
    elif case == "uneven":
        rows = [r for r in grid_rows(nx=5) if r[0] != 6.0]      # x = 0, 2, 4, 8
    elif case == "offset":
        rows = [[r[0] + 1.0, r[1], r[2]] for r in rows]
    elif case == "nan":
        rows[4][2] = "nan"
    elif case == "empty_cell":
        rows[4][2] = ""
    elif case == "negative":
        rows[7][2] = -0.5
    elif case == "missing_column":
        header = "x_mm,y_mm,force"
    elif case == "not_a_number":
        rows[2][0] = "abc"
    with pytest.raises(PhantomError, match=key):
        Phantom.from_csv(write_csv(tmp_path / f"{case}.csv", rows, header))


def test_missing_file(tmp_path):
    with pytest.raises(PhantomError, match="cannot read"):
        Phantom.from_csv(tmp_path / "nope.csv")


def test_malformed_csv_messages_locate_the_cell(tmp_path):
    rows = grid_rows()
    rows[5][2] = "nan"                                       # x = 2, y = 1.5
    with pytest.raises(PhantomError, match=r"x_mm=2.*y_mm=1.5"):
        Phantom.from_csv(write_csv(tmp_path / "m.csv", rows))


def mm_rows():
    """A 60 x 30 mm map of 4 x 3 cells, stiffness 1-6.7 (plausible units)."""
    return grid_rows(dx=20.0, dy=15.0, f=lambda x, y: 1.0 + 0.05 * x + 0.09 * y)


def test_csv_with_a_utf8_byte_order_mark_reads_like_without(tmp_path):
    rows = mm_rows()
    plain = Phantom.from_csv(write_csv(tmp_path / "plain.csv", rows))
    bom = tmp_path / "bom.csv"
    bom.write_bytes(b"\xef\xbb\xbf" + (tmp_path / "plain.csv").read_bytes())  # as Excel saves "CSV UTF-8"
    back = Phantom.from_csv(bom)
    np.testing.assert_array_equal(back.values, plain.values)
    assert back.extent == plain.extent


@pytest.mark.parametrize("scale, key", [(1e-3, "millimetres"), (1e3, "millimetres")])
def test_csv_coordinates_in_metres_or_micrometres_are_refused(tmp_path, scale, key):
    """The bundled map written in metres (78 mm -> 0.078) or micrometres: the side is
    outside 5-1000 mm, so the message says the columns are millimetres."""
    ph = Phantom.load("2tumors")
    rows = [[1000 * x * scale, 1000 * y * scale, ph.values[iy, ix]]
            for iy, y in enumerate(ph.grid.y) for ix, x in enumerate(ph.grid.x)]
    f = write_csv(tmp_path / "m.csv", [[repr(float(v)) for v in r] for r in rows])
    with pytest.raises(PhantomError, match=key) as e:
        Phantom.from_csv(f)
    assert str(f) in str(e.value) and "Phantom.from_csv(path, check_units=False)" in str(e.value)
    assert Phantom.from_csv(f, check_units=False).extent == pytest.approx(
        tuple(scale * np.array(ph.extent)), rel=1e-9)


@pytest.mark.parametrize("factor, key", [(STIFFNESS_SCALE, "N/m"), (1e6, "N/m"), (1e-4, "host tissue")])
def test_csv_stiffness_in_the_wrong_unit_is_refused_at_its_largest_cell(tmp_path, factor, key):
    rows = mm_rows()
    rows[5][2] = 40.0                                       # now the largest, on line 7
    f = write_csv(tmp_path / "k.csv", [[x, y, k * factor] for x, y, k in rows])
    with pytest.raises(PhantomError, match=key) as e:
        Phantom.from_csv(f)
    msg = str(e.value)
    assert msg.startswith(f"{f}:7: ") and f"{40.0 * factor:g}" in msg and "check_units=False" in msg
    np.testing.assert_allclose(Phantom.from_csv(f, check_units=False).values.max(), 40.0 * factor)


@pytest.mark.parametrize("value, key", [(-0.5, "negative"), ("inf", "infinite"), ("-inf", "infinite"),
                                        ("nan", "NaN"), ("", "missing")])
def test_csv_bad_stiffness_names_the_file_line_and_position_in_mm(tmp_path, value, key):
    rows = grid_rows()
    rows[6][2] = value                                      # x = 4 mm, y = 1.5 mm, file line 8
    f = write_csv(tmp_path / "bad.csv", rows)
    with pytest.raises(PhantomError, match=key) as e:
        Phantom.from_csv(f)
    msg = str(e.value)
    assert msg.startswith(f"{f}:8: ") and "x_mm=4, y_mm=1.5" in msg and "int64" not in msg


def test_array_messages_give_the_cell_in_mm_not_numpy_reprs():
    v = np.ones((3, 4))
    v[2, 1] = -2.0
    with pytest.raises(PhantomError, match="negative") as e:
        Phantom.from_array(v, (0.03, 0.02))                # x step 10 mm, y step 10 mm
    assert "(iy=2, ix=1), x=10 mm, y=20 mm" in str(e.value) and "int64" not in str(e.value)


def test_array_extent_in_mm_is_refused_unless_told():
    with pytest.raises(PhantomError, match="metres") as e:
        Phantom.from_array(np.ones((3, 3)), (78.0, 84.0))
    assert "check_units=False" in str(e.value)
    assert Phantom.from_array(np.ones((3, 3)), (78.0, 84.0), check_units=False).extent == (78.0, 84.0)


def test_unit_bounds_accept_every_phantom_the_project_makes():
    """The bundled map, the paper's GP draws and random inclusions pass the unit check
    (extent and largest value), so the bounds only catch unit mix-ups."""
    phantoms = [Phantom.load("2tumors")] + [Phantom.random(s) for s in range(3)] + \
        [Phantom.random_inclusions(s) for s in range(10)]
    for ph in phantoms:
        Phantom.from_array(ph.values, ph.extent)


@pytest.mark.parametrize("values, extent, key", [
    (np.ones(5), (0.1, 0.1), "2-D"),
    (np.ones((1, 5)), (0.1, 0.1), "2 x 2"),
    (np.ones((3, 3)), (0.1, -0.1), "extent"),
    (np.array([[1.0, np.nan], [1.0, 1.0]]), (0.1, 0.1), "NaN"),
    (np.array([[1.0, 1.0], [-1.0, 1.0]]), (0.1, 0.1), "negative"),
])
def test_from_array_bad_input(values, extent, key):
    with pytest.raises(PhantomError, match=key):
        Phantom.from_array(values, extent)


# -- the paper's GP draws ------------------------------------------------------------------

def test_random_protocol_shape_range_reproducible():
    a, b, c = Phantom.random(3), Phantom.random(3), Phantom.random(4)
    np.testing.assert_array_equal(a.values, b.values)
    assert not np.array_equal(a.values, c.values)
    assert a.values.shape == (50, 50)
    assert a.extent == pytest.approx((0.15, 0.15))
    np.testing.assert_allclose(np.diff(a.grid.x), 0.15 / 49)
    for seed in range(10):
        v = Phantom.random(seed).values
        assert v.max() == pytest.approx(5.0, abs=1e-12) and v.min() >= 0.0
        assert (v == 0).any()                                # clipped at 0
    g = np.random.default_rng(7)
    np.testing.assert_array_equal(Phantom.random(g).values, Phantom.random(np.random.default_rng(7)).values)


def test_random_max_is_exactly_peak():
    assert all(Phantom.random(seed).values.max() == 5.0 for seed in range(20))


def test_random_draw_has_se_correlation_of_30_mm():
    """Clipping and rescaling keep the sign of the GP draw, so the sign indicators of
    200 draws must follow P(f(x) > 0, f(x + h) > 0) = 1/4 + arcsin(rho(h)) / (2 pi)
    with rho(h) = exp(-h^2 / (2 * 0.03^2)) (bivariate normal orthant probability)."""
    draws = np.array([Phantom.random(seed).values > 0 for seed in range(200)], dtype=float)
    step = 0.15 / 49
    assert draws.mean() == pytest.approx(0.5, abs=0.04)
    for lag in (3, 7, 10, 15):
        rho = np.exp(-(lag * step) ** 2 / (2 * 0.03 ** 2))
        ref = 0.25 + np.arcsin(rho) / (2 * np.pi)
        along_x = (draws[:, :, :-lag] * draws[:, :, lag:]).mean()
        along_y = (draws[:, :-lag, :] * draws[:, lag:, :]).mean()
        assert along_x == pytest.approx(ref, abs=0.03), f"lag {lag} cells along x"
        assert along_y == pytest.approx(ref, abs=0.03), f"lag {lag} cells along y"
    # a wrong length-scale would be far off at 30 mm: 15 mm gives 0.27, 60 mm 0.42
    lag = 10
    assert abs((draws[:, :, :-lag] * draws[:, :, lag:]).mean() - 0.351) < 0.03


# -- random inclusions ----------------------------------------------------------------------

def test_random_inclusions_reproducible_and_contrast():
    a, b = Phantom.random_inclusions(5), Phantom.random_inclusions(5)
    np.testing.assert_array_equal(a.values, b.values)
    assert not np.array_equal(a.values, Phantom.random_inclusions(6).values)
    assert a.values.shape == (51, 51)
    assert a.extent == pytest.approx((0.08, 0.085))
    for seed in range(20):
        v = Phantom.random_inclusions(seed).values
        assert v.min() > 0
        # host within +-10 % of its level, inclusions 2-10x (arteries 2-6x) of it
        assert 1.5 < v.max() / v.min() < 10 * 1.1 / 0.9 + 1e-9


def test_random_inclusions_without_inclusions_is_host_only():
    for seed in range(5):
        v = Phantom.random_inclusions(seed, n_inclusions=0, arteries=0).values
        assert v.max() / v.min() <= 1.1 / 0.9 + 1e-9
        assert 0.5 * 0.9 - 1e-9 <= v.min() and v.max() <= 1.1 + 1e-9


def test_random_inclusions_add_stiff_area():
    for seed in range(5):
        host = Phantom.random_inclusions(seed, n_inclusions=0, arteries=0).values
        one = Phantom.random_inclusions(seed, n_inclusions=1, arteries=0).values
        four = Phantom.random_inclusions(seed, n_inclusions=4, arteries=0).values
        assert np.all(one >= host - 1e-12)                    # inclusions only stiffen
        assert (one > 1.5 * host).sum() > 5
        assert (four > 1.5 * host).sum() >= (one > 1.5 * host).sum()


# -- lookup ------------------------------------------------------------------------------

def test_value_at_is_bilinear_and_clamped():
    rng = np.random.default_rng(2)
    values = rng.uniform(0, 3, (6, 8))
    ph = Phantom.from_array(values, (0.07, 0.05))
    interp = RegularGridInterpolator((ph.grid.y, ph.grid.x), values, method="linear")
    uv = rng.uniform(0, 1, (200, 2)) * [0.07, 0.05]
    np.testing.assert_allclose(ph.value_at(uv), interp(uv[:, ::-1]), rtol=1e-12)
    # nodes on the last row / column carry the 1e-9 cell-fraction clamp of value_at
    np.testing.assert_allclose(ph.value_at(ph.grid.points), values.ravel(), rtol=1e-8)
    outside = np.array([[-0.01, 0.02], [0.08, 0.06]])
    np.testing.assert_allclose(ph.value_at(outside), interp(np.clip(outside, 0, [0.07, 0.05])[:, ::-1]))
    np.testing.assert_allclose(ph.stiffness_at(uv), STIFFNESS_SCALE * ph.value_at(uv))
