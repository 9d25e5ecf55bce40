"""Trajectory: metrics on hand-made trajectories, CSV/NPZ round trips, DataFrame, bad input."""

import math

import numpy as np
import pytest

from gpsafe.sim import Trajectory

NAN = math.nan


def _hand():
    # t:       0     1     2     3     4
    return Trajectory(
        {
            "t": [0.0, 1.0, 2.0, 3.0, 4.0],
            "x.p": [3.0, 2.0, 0.5, 0.05, 0.02],
            "x.v": [0.0, -1.0, -1.0, -0.01, 0.0],
            "u_cmd.f": [1.0, 2.0, -1.0, 0.0, NAN],
            "u.f": [1.0, 1.0, -1.0, 0.5, NAN],
            "diag.beta_0": [1.0, -0.5, -2.0, 0.5, NAN],
            "diag.obstacle.beta_1": [2.0, 1.0, 0.5, 0.25, NAN],
            "diag.u_ref[0]": [0.0, 0.0, 1.0, 0.0, NAN],
            "diag.feasible": [1.0, 0.0, 0.0, 1.0, NAN],
            "diag.fallback": [0.0, 2.0, 2.0, 1.0, NAN],
            "diag.slack": [0.0, 0.1, 0.2, 0.0, NAN],
            "true.h": [1.0, 0.0, -1.0, 1.0, 3.0],
        },
        {"note": "hand-made", "nested": {"a": [1, 2]}},
    )


def test_min_beta_and_violations_by_hand():
    tr = _hand()
    assert tr.beta_columns() == ["diag.beta_0", "diag.obstacle.beta_1"]
    assert tr.min_beta() == {"diag.beta_0": -2.0, "diag.obstacle.beta_1": 0.25}
    v = tr.violation("diag.beta_0")
    assert v.violated and v.first_time == 1.0 and v.duration == 2.0 and v.depth == 2.0
    h = tr.violation("true.h")  # zero is not a violation; only row t = 2 is below
    assert h.first_time == 2.0 and h.duration == 1.0 and h.depth == 1.0
    ok = tr.violation("diag.obstacle.beta_1")
    assert not ok.violated and ok.duration == 0.0 and ok.depth == 0.0
    assert set(tr.violations()) == {"diag.beta_0", "diag.obstacle.beta_1", "true.h"}


def test_time_to_target_by_hand():
    tr = _hand()
    assert tr.time_to_target([0.0, 0.0], tol=0.1) == 3.0
    assert tr.time_to_target(0.0, tol=0.6, states=["p"]) == 2.0
    assert math.isnan(tr.time_to_target([0.0, 0.0], tol=0.001))
    # p within 2.5 at t = 1, 2, 3, 4 but not 0: stays from 1
    assert tr.time_to_target(0.0, tol=2.5, states=["p"], stay=True) == 1.0
    tr2 = Trajectory({"t": [0, 1, 2, 3], "x.p": [0.0, 1.0, 0.0, 0.0]})
    assert tr2.time_to_target(0.0, tol=0.5, stay=False) == 0.0
    assert tr2.time_to_target(0.0, tol=0.5, stay=True) == 2.0


def test_mean_margin_and_input_deviation_by_hand():
    tr = _hand()
    # default: the true.* monitor; trapezoid of [1, 0, -1, 1, 3] over [0, 4] = (0.5 - 0.5 + 0 + 2) / 4
    assert tr.mean_margin() == pytest.approx(2.0 / 4.0)
    # beta_0 has NaN at the end: trapezoid over [0, 3] of [1, -.5, -2, .5] = (.25 - 1.25 - .75) / 3
    assert tr.mean_margin("diag.beta_0") == pytest.approx(-1.75 / 3.0)
    # ∫‖u_cmd − u_ref‖: |1-0| + |2-0| + |-1-1| + |0-0| (each 1 s)
    assert tr.input_deviation() == pytest.approx(5.0)
    assert tr.input_deviation(which="applied") == pytest.approx(1.0 + 1.0 + 2.0 + 0.5)
    assert tr.input_deviation(u_ref=lambda t: [1.0]) == pytest.approx(0.0 + 1.0 + 2.0 + 1.0)
    assert tr.input_deviation(u_ref=np.zeros(1)) == pytest.approx(4.0)


def test_u_ref_is_held_over_rows_without_a_computation():
    """Rows where no computation was issued (NaN u_ref, e.g. under a computation delay) hold the
    last u_ref above them, per input; leading NaN rows stay NaN (and make the integral refuse)."""
    from gpsafe.sim.trajectory import _forward_fill

    a = np.array([[np.nan, 1.0], [2.0, np.nan], [np.nan, np.nan], [5.0, 6.0]])
    out = _forward_fill(a)
    np.testing.assert_array_equal(out[1:], [[2.0, 1.0], [2.0, 1.0], [5.0, 6.0]])
    assert np.isnan(out[0, 0]) and out[0, 1] == 1.0
    np.testing.assert_array_equal(_forward_fill(np.array([1.0, np.nan, 3.0])), [1.0, 1.0, 3.0])
    tr = Trajectory(
        {"t": [0, 1, 2, 3], "u_cmd.f": [1.0, 2.0, 0.0, 0.0], "diag.u_ref": [0.0, np.nan, 1.0, 1.0]}
    )
    assert tr.input_deviation() == pytest.approx(1.0 + 2.0 + 1.0)  # the NaN row holds u_ref = 0
    tr0 = Trajectory({"t": [0, 1, 2], "u_cmd.f": [1.0, 2.0, 0.0], "diag.u_ref": [np.nan, 0.0, 0.0]})
    with pytest.raises(ValueError, match="NaN"):
        tr0.input_deviation()


def test_feasibility_counts_by_hand():
    tr = _hand()
    assert tr.infeasible_steps() == 2
    assert tr.fallbacks_used() == {1: 1, 2: 2}
    m = tr.metrics()
    assert m["infeasible_steps"] == 2.0 and m["fallback_steps"] == 3.0
    assert m["min[diag.beta_0]"] == -2.0 and m["violation_time[true.h]"] == 2.0
    assert m["input_deviation"] == pytest.approx(5.0) and m["duration"] == 4.0


def test_accessors():
    tr = _hand()
    assert tr.state_names == ["p", "v"] and tr.input_names == ["f"]
    assert tr.x.shape == (5, 2) and tr.u_cmd.shape == (5, 1)
    assert tr.diag("u_ref").shape == (5, 1) and tr.diag("slack").shape == (5,)
    with pytest.raises(KeyError, match="no diagnostics 'nope'"):
        tr.diag("nope")
    with pytest.raises(KeyError, match="no column"):
        tr["x.q"]


def _assert_same(a, b):
    assert a.names == b.names
    for c in a.names:
        np.testing.assert_array_equal(a[c], b[c])  # bit-exact, NaN included
    assert a.meta == b.meta


@pytest.mark.parametrize("suffix", ["csv", "npz"])
def test_save_load_round_trip(tmp_path, suffix):
    tr = _hand()
    tr.columns["x.p"][1] = 1.0 / 3.0  # a value that needs all 17 digits
    path = tr.save(tmp_path / f"run.{suffix}")
    assert path.exists() and not list(tmp_path.glob("*.part"))
    _assert_same(tr, Trajectory.load(path))


def test_single_row_round_trip(tmp_path):
    tr = Trajectory({"t": [0.5], "x.a": [1.0]}, {"k": 1})
    for suffix in ("csv", "npz"):
        _assert_same(tr, Trajectory.load(tr.save(tmp_path / f"one.{suffix}")))


def test_to_dataframe():
    df = _hand().to_dataframe()
    assert list(df.columns)[:3] == ["t", "x.p", "x.v"] and len(df) == 5
    assert df.attrs["meta"]["note"] == "hand-made"
    assert df["diag.beta_0"].min() == -2.0


@pytest.mark.parametrize(
    ("columns", "message"),
    [
        ({"x.a": [1.0]}, "needs a 't'"),
        ({"t": [0.0, 1.0], "x.a": [1.0]}, "1 rows, expected 2"),
        ({"t": [0.0, 0.0]}, "strictly increasing"),
        ({"t": [0.0, 1.0], "x,a": [1.0, 2.0]}, "without commas"),
    ],
)
def test_bad_trajectories(columns, message):
    with pytest.raises(ValueError, match=message):
        Trajectory(columns)


def test_bad_files(tmp_path):
    (tmp_path / "x.csv").write_text("a,b\n1,2\n")
    with pytest.raises(ValueError, match="not a gpsafe trajectory"):
        Trajectory.load(tmp_path / "x.csv")
    with pytest.raises(ValueError, match="format"):
        _hand().save(tmp_path / "x.json")
    np.savez(tmp_path / "y.npz", a=np.zeros(2))
    with pytest.raises(ValueError, match="not a gpsafe trajectory"):
        Trajectory.load(tmp_path / "y.npz")


def test_from_rows_fills_missing_with_nan():
    tr = Trajectory.from_rows([{"t": 0.0, "diag.a": 1.0}, {"t": 1.0, "diag.b": 2.0}])
    assert np.isnan(tr["diag.a"][1]) and np.isnan(tr["diag.b"][0])


def _rewrite_npz(src, dst, **changes):
    """A well-formed zip whose entries are those of ``src`` with some replaced (a silent edit)."""
    with np.load(src, allow_pickle=False) as z:
        entries = {k: z[k] for k in z.files}
    entries.update(changes)
    np.savez_compressed(dst, **entries)


def test_checksum_detects_edited_npz_data_and_metadata(tmp_path):
    path = _hand().save(tmp_path / "run.npz")
    with np.load(path) as z:
        data, meta = z["data"].copy(), str(z["meta"])
    data[2, 1] += 1e-12  # one value changed in its last digits
    _rewrite_npz(path, tmp_path / "data.npz", data=data)
    with pytest.raises(ValueError, match=r"data\.npz: checksum mismatch"):
        Trajectory.load(tmp_path / "data.npz")
    _rewrite_npz(path, tmp_path / "meta.npz", meta=np.array(meta.replace("hand-made", "hand-mode")))
    with pytest.raises(ValueError, match=r"meta\.npz: checksum mismatch"):
        Trajectory.load(tmp_path / "meta.npz")
    with np.load(path) as z:
        cols = z["columns"].copy()
    cols[[1, 2]] = cols[[2, 1]]  # two columns swapped
    _rewrite_npz(path, tmp_path / "cols.npz", columns=cols)
    with pytest.raises(ValueError, match=r"cols\.npz: checksum mismatch"):
        Trajectory.load(tmp_path / "cols.npz")
    with np.load(path) as z:
        entries = {k: z[k] for k in z.files if k != "sha256"}
    np.savez_compressed(tmp_path / "nosum.npz", **entries)
    with pytest.raises(ValueError, match=r"nosum\.npz: the checksum is missing"):
        Trajectory.load(tmp_path / "nosum.npz")


def test_checksum_detects_edited_csv(tmp_path):
    path = _hand().save(tmp_path / "run.csv")
    lines = path.read_text().splitlines()
    assert lines[2].startswith("# sha256 ")
    row = lines[5].split(",")
    row[1] = repr(float(row[1]) + 0.5)
    edited = tmp_path / "edited.csv"
    edited.write_text("\n".join([*lines[:5], ",".join(row), *lines[6:]]) + "\n")
    with pytest.raises(ValueError, match=r"edited\.csv: checksum mismatch"):
        Trajectory.load(edited)


@pytest.mark.parametrize("cut", [0.3, 0.7, 0.95])
def test_truncated_npz_names_the_file(tmp_path, cut):
    raw = _hand().save(tmp_path / "run.npz").read_bytes()
    (tmp_path / "short.npz").write_bytes(raw[: int(len(raw) * cut)])
    with pytest.raises(ValueError, match=r"short\.npz"):
        Trajectory.load(tmp_path / "short.npz")


def test_flipped_bytes_in_any_member_name_the_file(tmp_path):
    import zipfile

    path = _hand().save(tmp_path / "run.npz")
    raw = path.read_bytes()
    with zipfile.ZipFile(path) as zf:
        members = [(i.filename, i.header_offset, i.compress_size) for i in zf.infolist()]
    for name, offset, size in members:  # one byte in the middle of each member's compressed data
        flipped = bytearray(raw)
        flipped[offset + 30 + len(name) + size // 2] ^= 0xFF
        bad = tmp_path / f"flip_{name}.npz"
        bad.write_bytes(bytes(flipped))
        with pytest.raises(ValueError, match=rf"flip_{name}\.npz"):
            Trajectory.load(bad)


def test_every_load_error_names_the_file(tmp_path):
    with pytest.raises(FileNotFoundError, match=r"missing\.npz"):
        Trajectory.load(tmp_path / "missing.npz")
    (tmp_path / "x.csv").write_text("a,b\n1,2\n")
    with pytest.raises(ValueError, match=r"x\.csv: not a gpsafe trajectory"):
        Trajectory.load(tmp_path / "x.csv")
    np.savez(tmp_path / "y.npz", a=np.zeros(2))
    with pytest.raises(ValueError, match=r"y\.npz: not a gpsafe trajectory"):
        Trajectory.load(tmp_path / "y.npz")
    (tmp_path / "z.npz").write_text("plain text")
    with pytest.raises(ValueError, match=r"z\.npz: cannot read"):
        Trajectory.load(tmp_path / "z.npz")
    path = _hand().save(tmp_path / "ok.csv")
    lines = path.read_text().splitlines()
    (tmp_path / "short.csv").write_text("\n".join(lines[:-1])[:-3] + "\n")  # last row cut mid-number
    with pytest.raises(ValueError, match=r"short\.csv"):
        Trajectory.load(tmp_path / "short.csv")
    with pytest.raises(ValueError, match=r"ok\.json"):
        Trajectory.load(tmp_path / "ok.json")


def test_interrupted_save_leaves_nothing_under_the_final_name(tmp_path, monkeypatch):
    def boom(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(np, "savez_compressed", boom)
    with pytest.raises(KeyboardInterrupt):
        _hand().save(tmp_path / "run.npz")
    assert list(tmp_path.iterdir()) == []


def test_a_csv_whose_rows_are_not_numbers_says_so(tmp_path):
    """numpy.loadtxt's own message (with its `usecols` advice) was passed through."""
    lines = _hand().save(tmp_path / "ok.csv").read_text().splitlines()
    ragged = [*lines[:-1], lines[-1] + ",5"]
    (tmp_path / "ragged.csv").write_text("\n".join(ragged) + "\n")
    with pytest.raises(ValueError, match=r"ragged\.csv: the data rows are not \d+ numbers each") as exc:
        Trajectory.load(tmp_path / "ragged.csv")
    assert "usecols" not in str(exc.value)
    word = [*lines[:-1], "abc" + lines[-1][1:]]
    (tmp_path / "word.csv").write_text("\n".join(word) + "\n")
    with pytest.raises(ValueError, match=r"word\.csv: the data rows are not \d+ numbers each .*'abc'"):
        Trajectory.load(tmp_path / "word.csv")
