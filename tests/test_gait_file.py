"""Tests of gait files (exojax.gait_file) and `[gait] file` in a configuration: every check is
one line naming the file and the line or column, the example file loads, and the traces' qref
is the file's cycle interpolated at the sample times."""

import pathlib

import numpy as np
import pytest
from scipy.interpolate import CubicSpline

from exojax import cli, config
from exojax.body import addresses, gait_file, model, trajectory
from exojax.body.gait_file import GaitError
from exojax.engines.mujoco import rollout as rollout_mujoco

ROOT = pathlib.Path(__file__).resolve().parents[1]
EXAMPLE = ROOT / "experiments" / "example_gait.csv"
OWN_GAIT = ROOT / "experiments" / "own-gait.toml"
HEADER = "phase,hip,knee,ankle"
# A small valid cycle: eight rows, degrees well inside the model's ranges. Its rows are 1/8 of
# the cycle apart, more than `gait_file.MAX_GAP`: a config that plays it says so (NO_GAP_CHECK).
NO_GAP_CHECK = "check_coverage = false\n"
ROWS = [
    (0.000, 20.0, 5.0, 0.0),
    (0.125, 15.0, 15.0, -5.0),
    (0.250, 5.0, 10.0, 5.0),
    (0.375, -5.0, 5.0, 10.0),
    (0.500, -10.0, 20.0, -10.0),
    (0.625, 0.0, 55.0, -5.0),
    (0.750, 15.0, 40.0, 2.0),
    (0.875, 22.0, 10.0, 1.0),
]


def _csv(rows, header=HEADER):
    lines = [header] + [
        ",".join(f"{v:g}" if not isinstance(v, str) else v for v in r) for r in rows
    ]
    return "\n".join(lines) + "\n"


@pytest.fixture
def write(tmp_path):
    def write(text, name="gait.csv"):
        path = tmp_path / name
        path.write_text(text)
        return path

    return write


@pytest.fixture(scope="module")
def ranges():
    mj_model = model.load_model()
    return mj_model.jnt_range[addresses.addresses(mj_model).joint]


def _refused(path, match, ranges=None):
    with pytest.raises(GaitError, match=match) as err:
        gait_file.read_cycle(path, ranges)
    message = str(err.value)
    assert "\n" not in message and str(path) in message
    return message


def test_a_valid_file_reads_in_radians(write):
    """A phase file's rows become the cycle, in radians, symmetric without right columns."""
    cycle = gait_file.read_cycle(write(_csv(ROWS)))
    table = np.array(ROWS)
    np.testing.assert_allclose(cycle.phase, table[:, 0])
    np.testing.assert_allclose(cycle.left, np.radians(table[:, 1:]))
    assert cycle.symmetric


def test_a_byte_order_mark_before_the_header_is_ignored(tmp_path):
    """A spreadsheet's UTF-8 CSV export (a byte-order mark first) reads as the same cycle."""
    path = tmp_path / "excel.csv"
    path.write_bytes(b"\xef\xbb\xbf" + _csv(ROWS).encode())
    cycle = gait_file.read_cycle(path)
    np.testing.assert_allclose(cycle.phase, np.array(ROWS)[:, 0])


def test_comments_and_blank_lines_are_skipped_and_columns_may_come_in_any_order(write):
    """Lines starting with # and blank lines are ignored; columns are found by name."""
    rows = [(r[3], r[1], r[0], r[2]) for r in ROWS]
    text = "# a comment\n\n" + _csv(rows, "ankle,hip,phase,knee")
    cycle = gait_file.read_cycle(write(text))
    np.testing.assert_allclose(cycle.left, np.radians(np.array(ROWS)[:, 1:]))


def test_a_closing_row_is_optional_and_dropped(write):
    """A last row at phase 1 equal to the first gives the same cycle as no closing row."""
    open_cycle = gait_file.read_cycle(write(_csv(ROWS), "open.csv"))
    closed = ROWS + [(1.0, *ROWS[0][1:])]
    closed_cycle = gait_file.read_cycle(write(_csv(closed), "closed.csv"))
    np.testing.assert_array_equal(closed_cycle.phase, open_cycle.phase)
    np.testing.assert_array_equal(closed_cycle.left, open_cycle.left)


def test_a_time_column_is_rescaled_to_the_cycle(write):
    """Times 0 .. 1.1 s (last row closing the cycle) give the phases 0 .. 1 of the same cycle."""
    closed = ROWS + [(1.0, *ROWS[0][1:])]
    timed = [(1.1 * r[0], *r[1:]) for r in closed]
    by_time = gait_file.read_cycle(write(_csv(timed, "time,hip,knee,ankle")))
    np.testing.assert_allclose(by_time.phase, np.array(ROWS)[:, 0], atol=1e-12)
    np.testing.assert_allclose(by_time.left, np.radians(np.array(ROWS)[:, 1:]))


def test_example_file_is_an_asymmetric_gait_inside_the_model_ranges(ranges):
    """The shipped example reads with its right leg's own angles, a weaker right knee."""
    cycle = gait_file.read_cycle(EXAMPLE, ranges)
    assert not cycle.symmetric
    assert np.degrees(cycle.right[:, 1].max()) < 0.75 * np.degrees(cycle.left[:, 1].max())


def test_builtin_normative_cycle_is_inside_the_model_ranges(ranges):
    """The normative cycle passes every check, joint ranges included."""
    cycle = gait_file.cycle_for(trajectory.default_gait_config(), ranges)
    assert len(cycle.phase) == 50 and cycle.symmetric


@pytest.mark.parametrize(
    "header, match",
    [
        ("phase,hip,knee", r"line 1: missing column 'ankle'"),
        ("hip,knee,ankle", r"line 1: needs exactly one of the columns 'phase' or 'time'"),
        ("phase,time,hip,knee,ankle", r"needs exactly one"),
        ("phase,hip,knee,ankle,hip_r,knee_r", r"missing column 'ankle_r'"),
        ("phase,hip,knee,ankel", r"unknown column 'ankel'"),
        ("phase,hip,hip,ankle", r"column 'hip' appears twice"),
    ],
)
def test_a_bad_header_is_refused(write, header, match):
    """A missing, unknown, duplicated or incomplete column is named, with the header's line."""
    n = len(header.split(","))
    _refused(write(_csv([r[:n] for r in ROWS] if n <= 4 else ROWS, header)), match)


def test_text_in_a_number_column_is_refused_with_line_and_column(write):
    """'abc' in the knee column of the third row is refused as line 4, column knee."""
    rows = list(ROWS)
    rows[2] = (0.25, 5.0, "abc", 5.0)
    _refused(write(_csv(rows)), r"line 4, column knee: 'abc' is not a number")


def test_an_empty_cell_is_refused(write):
    """An empty cell is not a number."""
    rows = list(ROWS)
    rows[1] = (0.125, 15.0, "", -5.0)
    _refused(write(_csv(rows)), r"line 3, column knee: '' is not a number")


@pytest.mark.parametrize("bad", ["nan", "inf", "-inf"])
def test_non_finite_values_are_refused(write, bad):
    """NaN and infinities parse as floats but are refused."""
    rows = list(ROWS)
    rows[5] = (0.625, 0.0, 55.0, bad)
    _refused(write(_csv(rows)), rf"line 7, column ankle: '{bad}' is not finite")


def test_a_row_of_the_wrong_length_is_refused(write):
    """A row with fewer values than the header is named."""
    text = _csv(ROWS).replace("0.25,5,10,5\n", "0.25,5,10\n")
    _refused(write(text), r"line 4: 3 values, the header has 4")


@pytest.mark.parametrize("repeat", [True, False])
def test_a_phase_that_does_not_increase_is_refused(write, repeat):
    """A phase equal to or below the one before is named with its line."""
    rows = list(ROWS)
    rows[4] = (0.375 if repeat else 0.3, *rows[4][1:])
    _refused(write(_csv(rows)), r"line 6: phase 0.3\d* does not increase")


def test_a_time_that_goes_back_is_refused(write):
    """A time column must increase too."""
    timed = [(r[0], *r[1:]) for r in ROWS]
    timed[3] = (0.1, *timed[3][1:])
    _refused(write(_csv(timed, "time,hip,knee,ankle")), r"line 5: time 0.1 does not increase")


def test_a_phase_beyond_one_cycle_is_refused(write):
    """Phases lie in [0, 1]: 1.2 is named."""
    rows = ROWS + [(1.2, *ROWS[0][1:])]
    _refused(write(_csv(rows)), r"line 10: phase 1.2 is beyond 1")


def test_a_closing_row_beyond_the_tolerance_is_refused(write):
    """A phase-1 row 2 deg away from the first row (tolerance 0.5 deg) is refused, naming the
    column; 0.4 deg away it is accepted."""
    far = ROWS + [(1.0, ROWS[0][1], ROWS[0][2] + 2.0, ROWS[0][3])]
    message = _refused(write(_csv(far)), r"line 10: the closing row must repeat the first")
    assert "column knee differs by 2 deg" in message and "0.5 deg" in message
    near = ROWS + [(1.0, ROWS[0][1], ROWS[0][2] + 0.4, ROWS[0][3])]
    gait_file.read_cycle(write(_csv(near), "near.csv"))


def test_a_time_file_whose_last_row_does_not_close_is_refused(write):
    """With a time column the last row ends the cycle, so it must repeat the first row."""
    timed = [(1.1 * r[0], *r[1:]) for r in ROWS]  # no closing row: the last row is at 0.9625 s
    message = _refused(write(_csv(timed, "time,hip,knee,ankle")), r"line 9: the last row ends")
    assert "column knee differs by 5 deg" in message


def test_too_few_rows_are_refused(write):
    """Three rows in the cycle are too few for the spline (four needed)."""
    _refused(write(_csv(ROWS[:3])), r"3 rows in the cycle, a spline through it needs at least 4")
    # Four rows plus a closing row: the closing row does not count, and four are enough.
    gait_file.read_cycle(write(_csv(ROWS[:4]), "four.csv"))


def test_a_file_without_rows_is_refused(write):
    """Only comments: no header; a header alone: no rows."""
    _refused(write("# nothing here\n"), r"no header row")
    _refused(write(HEADER + "\n", "header.csv"), r"0 rows in the cycle")


def test_a_missing_file_is_refused(tmp_path):
    """A path that does not exist is one line naming it."""
    _refused(tmp_path / "absent.csv", r"gait file not found")


def test_an_angle_outside_the_joint_range_is_refused(write, ranges):
    """An ankle at 35 deg of dorsiflexion (the model stops at 29.8) is named by line and column;
    the same file passes when no ranges are given."""
    rows = list(ROWS)
    rows[3] = (0.375, -5.0, 5.0, 35.0)
    path = write(_csv(rows))
    message = _refused(path, r"line 5, column ankle: 35 deg is outside", ranges)
    assert "ankle_l range [-40.1, 29.8] deg" in message
    gait_file.read_cycle(path)


def test_a_right_leg_outside_its_range_is_named_by_its_column(write, ranges):
    """An asymmetric file's right knee beyond its stop is named as knee_r."""
    rows = [(*r, r[1], min(r[2], 40.0), r[3]) for r in ROWS]
    rows[5] = (*rows[5][:5], 125.0, rows[5][6])
    header = "phase,hip,knee,ankle,hip_r,knee_r,ankle_r"
    _refused(write(_csv(rows, header)), r"line 7, column knee_r: 125 deg is outside", ranges)


def test_a_symmetric_gait_is_checked_against_the_right_legs_own_ranges(write, ranges):
    """Without right columns the right leg plays the left's angles: a right knee whose range is
    narrower than the file's knee flexion (55 deg) is refused, naming knee_r."""
    narrow = np.array(ranges, dtype=float)
    narrow[4, 1] = np.radians(50.0)
    path = write(_csv(ROWS))
    message = _refused(path, "knee_r range", narrow)
    assert "column knee" in message


def test_an_overshoot_between_rows_is_refused(write, ranges):
    """Rows inside the range whose spline leaves it between rows are refused, naming the phase."""
    # Two rows at -40 (the stop is -40.1) between rows at +20: the spline dips below between them.
    rows = [
        (p, 0.0, 10.0, a)
        for p, a in zip(np.arange(8) / 8, [-40, -40, 20, 20, 20, 20, 20, 20], strict=True)
    ]
    _refused(write(_csv(rows)), r"column ankle: the interpolated cycle reaches .* at phase", ranges)


# --- [gait] file in a configuration ----------------------------------------------------------


def test_a_relative_gait_file_is_taken_from_the_config_folder(tmp_path, write):
    """`file = "gaits/mine.csv"` in runs/x.toml reads runs/gaits/mine.csv, made absolute."""
    (tmp_path / "gaits").mkdir()
    write(_csv(ROWS), "gaits/mine.csv")
    (tmp_path / "x.toml").write_text('[gait]\nfile = "gaits/mine.csv"\n' + NO_GAP_CHECK)
    loaded = config.load(tmp_path / "x.toml")
    assert loaded.gait.file == str((tmp_path / "gaits" / "mine.csv").resolve())
    # The resolved path reads again from anywhere (a run's config.json holds it).
    assert config.resolve_gait_file(loaded, "/") == loaded


def test_an_absolute_gait_file_stays_as_it_is(tmp_path, write):
    path = write(_csv(ROWS))
    (tmp_path / "sub").mkdir()
    (tmp_path / "sub" / "x.toml").write_text(f'[gait]\nfile = "{path}"\n' + NO_GAP_CHECK)
    assert config.load(tmp_path / "sub" / "x.toml").gait.file == str(path)


def test_a_config_naming_a_missing_gait_file_is_refused(tmp_path):
    """A config whose gait file does not exist is a ConfigError naming the resolved path."""
    (tmp_path / "x.toml").write_text('[gait]\nfile = "nope.csv"\n')
    with pytest.raises(config.ConfigError, match=r"gait.file not found: .*nope.csv"):
        config.load(tmp_path / "x.toml")


def test_qref_is_the_files_cycle_interpolated_at_the_sample_times(tmp_path):
    """The traces' qref is the example file's cycle, interpolated by a periodic cubic spline
    through its rows at t_k = k dt over the period, left and right leg as the file gives them."""
    loaded = config.override(config.load(OWN_GAIT), steps=600)
    trace = rollout_mujoco.traces(config.build_task(loaded), np.array([[400.0, 50.0, 20.0]] * 3))
    table = np.loadtxt(EXAMPLE, delimiter=",", comments="#", skiprows=9)
    phase, degrees = table[:, 0], table[:, 1:]
    assert phase[-1] == 1.0 and np.array_equal(degrees[-1], degrees[0])  # closed by the file
    spline = CubicSpline(phase, np.radians(degrees), bc_type="periodic")
    t = np.arange(600) * 0.002
    np.testing.assert_allclose(trace["t"], t)
    np.testing.assert_allclose(
        trace["qref"], spline(np.mod(t / loaded.gait.period, 1.0)), atol=1e-12
    )


def test_the_default_qref_is_the_normative_table_interpolated(tmp_path):
    """Without a file, qref is the normative table's spline; the right leg half a cycle later."""
    task = config.build_task(config.override(config.default_config(), steps=50))
    table = np.loadtxt(gait_file.NORMATIVE_PATH, delimiter=",", comments="#", skiprows=11)
    knots = np.append(table[:, 0], 1.0)
    values = np.radians(np.vstack([table[:, 1:], table[:1, 1:]]))
    spline = CubicSpline(knots, values, bc_type="periodic")
    phase = np.arange(50) * task.dt / 2.0
    np.testing.assert_allclose(task.qref[:, :3], spline(phase), atol=1e-12)
    np.testing.assert_allclose(task.qref[:, 3:], spline(np.mod(phase + 0.5, 1.0)), atol=1e-12)


def test_cli_refuses_a_bad_gait_file_in_one_line_before_writing(tmp_path, capsys):
    """exojax tune on a config whose gait file has text in a number column exits 2 with one
    line on stderr naming the file and line, and writes no run directory."""
    bad = tmp_path / "bad.csv"
    bad.write_text(_csv([*ROWS[:2], (0.25, "ten", 10.0, 5.0), *ROWS[3:]]))
    (tmp_path / "x.toml").write_text('[gait]\nfile = "bad.csv"\n')
    out = tmp_path / "run"
    assert cli.main(["tune", "--config", str(tmp_path / "x.toml"), "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "bad.csv line 4, column hip: 'ten'" in err
    assert not out.exists()


def test_cli_refuses_a_gait_outside_the_joint_range_before_writing(tmp_path, capsys):
    """A gait whose ankle exceeds the model's range is refused by exojax tune with exit 2, and
    nothing is written."""
    rows = list(ROWS)
    rows[3] = (0.375, -5.0, 5.0, 35.0)
    (tmp_path / "far.csv").write_text(_csv(rows))
    (tmp_path / "x.toml").write_text('[gait]\nfile = "far.csv"\n' + NO_GAP_CHECK)
    out = tmp_path / "run"
    assert cli.main(["tune", "--config", str(tmp_path / "x.toml"), "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "far.csv line 5, column ankle: 35 deg is outside" in err
    assert not out.exists()


def test_a_resume_refuses_a_gait_file_changed_since_the_run_started(tmp_path, capsys):
    """config.json names the gait file by path; its content is recorded too, so a kill, an edit of
    the file and --resume is one line and exit 2 (the run untouched), and the restored file
    resumes."""
    from exojax import tuning

    gait = tmp_path / "gait.csv"
    original = (ROOT / "experiments" / "example_gait.csv").read_text()
    gait.write_text(original)
    toml = tmp_path / "run.toml"
    toml.write_text(
        '[run]\nsteps = 30\nbackend = "mujoco"\n[gait]\nfile = "gait.csv"\n'
        "[swarm]\nparticles = 2\niterations = 3\n"
    )
    out = tmp_path / "run"
    assert tuning.run(config.load(toml), out, stop_after=1) == {}
    gait.write_text(original + "# edited\n")
    argv = ["tune", "--config", str(toml), "--out", str(out), "--resume"]
    assert cli.main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "has changed since the run" in err[0], err
    gait.write_text(original)
    assert cli.main(argv) == 0
