"""The cohort's own inputs refused in one line before any write: patient ids that are not plain
folder names, unknown CSV columns and extra values, a byte-order mark accepted, a malformed or
overflowing schedule.json, and `cohort predict --out` aimed at a run's own files."""

import json
import warnings

import numpy as np
import pytest

from exojax import cli
from exojax.cohort import patients as cohort_patients
from exojax.cohort import pipeline as cohort
from exojax.cohort import schedule as cohort_schedule
from exojax.cohort.patients import CohortError

HEADER = "id,height,mass\n"


def _config(folder, csv_text):
    """A cohort config on a patients CSV; a holdout file gives the split without a draw."""
    (folder / "p.csv").write_text(csv_text)
    (folder / "h.csv").write_text("id,height,mass\nzz,1.70,66\n")
    path = folder / "c.toml"
    path.write_text("[cohort]\nfile = 'p.csv'\nholdout_file = 'h.csv'\nmodes = ['per_patient']\n")
    return path


@pytest.mark.parametrize(
    "patient_id",
    [
        "../x",
        "a/b",
        "..",
        ".",
        "/tmp/x",
        "a\\b",
        "a b",
        ".hidden",
        "a\x00b",
        "a\x07b",
        "é",
        "x" * 65,
    ],
)
def test_an_id_that_is_no_plain_folder_name_is_refused(patient_id):
    """An id names the patient's folder: anything but one plain file-name component (a path,
    '.' or '..', a backslash, a space, a control or non-ASCII character, a long name) is one
    line naming the CSV's line and the id."""
    text = f'{HEADER}ok,1.7,70\n"{patient_id}",1.7,70\n'
    with pytest.raises(CohortError, match="line 3") as err:
        cohort_patients.read_csv(text, "p.csv")
    message = str(err.value)
    assert "\n" not in message and message.startswith("p.csv line 3: ")
    assert repr(patient_id) in message


def test_plain_ids_and_the_sampled_ones_are_accepted():
    """Letters, digits, '-', '_' and '.' (not first) pass, and so does every id `sample`
    gives."""
    ids = ["P-01", "clinic_a.7", "x" * 64, "9"]
    text = HEADER + "".join(f"{i},1.7,70\n" for i in ids)
    assert [p.id for p in cohort_patients.read_csv(text)] == ids
    sampled = cohort_patients.sample(cohort_patients.CohortConfig(n=12))
    assert [cohort_patients.id_problem(p.id) for p in sampled] == [None] * 12
    assert sampled[0].id == "p01"


def test_ids_that_differ_by_letter_case_alone_are_duplicates():
    """On a case-insensitive file system "A" and "a" would share one folder."""
    with pytest.raises(CohortError, match="line 3: duplicate id 'A'"):
        cohort_patients.read_csv(f"{HEADER}a,1.7,70\nA,1.8,80\n")
    with pytest.raises(CohortError, match="reserved"):
        cohort_patients.read_csv(f"{HEADER}Default,1.7,70\n")
    patients = cohort_patients.read_csv(f"{HEADER}a,1.7,70\nb,1.8,80\n")
    held = cohort_patients.read_csv(f"{HEADER}B,1.75,75\n")
    with pytest.raises(CohortError, match="patient B is both"):
        cohort_patients.split(patients, cohort_patients.CohortConfig(), held)


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("id,height,mass,perod\na,1.7,70,2.2\n", "unknown column 'perod'"),
        ("id,height,mass,age\na,1.7,70,40\n", "unknown column 'age'"),
        ("id,height,mass,mass\na,1.7,70,71\n", "column mass appears twice"),
        (f"{HEADER}a,1.7,70\nb,1.8,80,2.0\n", "line 3: more values than the header's 3"),
        # A blank line is skipped but counted: the message names the file's own line.
        (f"{HEADER}a,1.7,70\n\nb,1.8,x\n", "line 4: mass must be a number"),
    ],
)
def test_unknown_columns_and_extra_values_are_refused(text, message):
    with pytest.raises(CohortError, match=message) as err:
        cohort_patients.read_csv(text, "p.csv")
    if "unknown" in message:
        assert str(err.value).endswith("(known: id, height, mass, period, sides)")


def test_a_byte_order_mark_is_read_past(tmp_path):
    """A spreadsheet's "CSV UTF-8" export starts with a byte-order mark."""
    path = tmp_path / "bom.csv"
    path.write_bytes(b"\xef\xbb\xbfid,height,mass,period\na,1.7,70,2.2\n")
    assert cohort._read(str(path)) == [cohort_patients.Patient("a", 1.7, 70.0, 2.2)]


def test_an_unsafe_id_on_the_command_line_writes_nothing(tmp_path, capsys):
    """An absolute id (the folder of another run, say) is one line and exit 2; neither --out
    nor the folder it names is created."""
    victim = tmp_path / "victim"
    path = _config(tmp_path, f"{HEADER}a,1.7,70\n{victim},1.8,80\n")
    out = tmp_path / "out"
    assert cli.main(["cohort", "--config", str(path), "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("exojax: error: ") and "\n" not in err
    assert "p.csv line 3" in err and str(victim) in err
    assert not out.exists() and not victim.exists()


def _schedule() -> dict:
    """A valid schedule.json's content: a fit to gains that follow a power law."""
    rng = np.random.default_rng(0)
    height, mass, period = (
        rng.uniform(1.6, 1.8, 6),
        rng.uniform(60, 80, 6),
        rng.uniform(1.8, 2.2, 6),
    )
    features = cohort_patients.FEATURES
    x = cohort_schedule.design(features, height, mass, period)
    gains = np.exp(np.einsum("nf,fkg->nkg", x, rng.normal(0, 0.3, (4, 3, 3)) + [[[4.0]]]))
    fitted = cohort_schedule.fit(features, height, mass, period, gains, 2.0)
    return json.loads(json.dumps(fitted))


def _coefficient(value):
    def change(s):
        s["coefficients"][0][0][0] = value

    return change


MALFORMED = {
    "features an int": (lambda s: s.update(features=5), "features must be a list of names"),
    "features a nested list": (
        lambda s: s.update(features=[["log_height"], "log_mass", "log_period"]),
        "features must be a list of names",
    ),
    "a feature twice": (
        lambda s: s.update(features=["log_mass", "log_mass", "log_period"]),
        "must not repeat",
    ),
    "an unknown feature": (
        lambda s: s.update(features=["log_weight", "log_mass", "log_period"]),
        "unknown schedule feature 'log_weight'",
    ),
    "a string coefficient": (_coefficient("x"), "array of numbers"),
    "a numeric string coefficient": (_coefficient("1.5"), "array of numbers"),
    "a bool coefficient": (_coefficient(True), "array of numbers"),
    "a null coefficient": (_coefficient(None), "array of numbers"),
    "ragged coefficients": (_coefficient([1.0]), "array of numbers|ragged"),
    "ragged rows": (lambda s: s["coefficients"][1].pop(), "ragged"),
    "coefficients a number": (lambda s: s.update(coefficients=1.0), "array of numbers"),
    "fit_range a list": (lambda s: s.update(fit_range=[1, 2]), "fit_range must map"),
    "fit_range without height": (lambda s: s["fit_range"].pop("height"), "lacks height"),
    "fit_range an unknown key": (
        lambda s: s["fit_range"].update(age=[20, 60]),
        "unknown key 'age'",
    ),
    "fit_range a string": (
        lambda s: s["fit_range"].update(height="abc"),
        r'height must be \[low, high\].*got "abc"',
    ),
    "fit_range reversed": (
        lambda s: s["fit_range"].update(height=[2.0, 1.5]),
        r"height must be \[low, high\] with 0 < low <= high",
    ),
    "fit_range three numbers": (
        lambda s: s["fit_range"].update(mass=[60, 70, 80]),
        "mass must be",
    ),
    "fit_range of bools": (
        lambda s: s["fit_range"].update(period=[True, True]),
        "period must be",
    ),
    "fit_range at 0": (lambda s: s["fit_range"].update(mass=[0, 80]), "mass must be"),
    "default_period true": (lambda s: s.update(default_period=True), "default_period"),
    "default_period 0": (lambda s: s.update(default_period=0), "default_period"),
    "default_period a string": (lambda s: s.update(default_period="2"), "default_period"),
    "selected a string": (lambda s: s.update(selected="x"), "selected"),
    "selected a nested list": (
        lambda s: s["selected"][0].__setitem__(0, [["log_mass"]]),
        "selected",
    ),
    "beyond_fit_range": (lambda s: s.update(beyond_fit_range="extrapolate"), "clamp"),
}


@pytest.mark.parametrize("case", list(MALFORMED))
def test_a_malformed_schedule_is_a_schedule_error(case):
    """Every value `predict` and `outside` use is checked for its type and shape."""
    change, message = MALFORMED[case]
    schedule = _schedule()
    cohort_schedule.from_json(json.loads(json.dumps(schedule)))  # valid before the change
    change(schedule)
    with pytest.raises(cohort_schedule.ScheduleError, match=message) as err:
        cohort_schedule.from_json(schedule)
    assert "\n" not in str(err.value)


def _predict(tmp_path, schedule, out=None, *extra):
    path = tmp_path / "schedule.json"
    path.write_text(json.dumps(schedule))
    out = out or tmp_path / "gains.json"
    argv = ["cohort", "predict", "--schedule", str(path), "--height", "1.7", "--mass", "70"]
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # a numpy RuntimeWarning would be a second stderr line
        return cli.main([*argv, "--out", str(out), *extra]), path, out


@pytest.mark.parametrize("case", ["features an int", "ragged coefficients", "fit_range a list"])
def test_predict_names_the_schedule_file(tmp_path, capsys, case):
    """A malformed schedule is one line naming the file, exit 2, and no gains file."""
    schedule = _schedule()
    MALFORMED[case][0](schedule)
    code, path, out = _predict(tmp_path, schedule)
    err = capsys.readouterr().err.strip()
    assert code == 2 and "\n" not in err
    assert err.startswith(f"exojax cohort predict: error: {path}: schedule ")
    assert not out.exists()


def test_overflowing_coefficients_are_one_line(tmp_path, capsys):
    """An intercept of 1000 (log units) gives gains beyond a float: one line saying the schedule
    gives non-finite gains, no numpy warning, no gains file."""
    schedule = _schedule()
    for row in schedule["coefficients"][0]:
        row[0] = 1000.0
    cohort_schedule.from_json(schedule)  # finite coefficients: the file itself reads
    code, path, out = _predict(tmp_path, schedule)
    err = capsys.readouterr().err.strip()
    assert code == 2 and "\n" not in err and "Warning" not in err
    assert f"{path}: the schedule gives non-finite gains" in err
    assert not out.exists()


def test_predict_does_not_replace_a_runs_files(tmp_path, capsys):
    """--out naming one of a tune's or a cohort's own files in their folder is one line, exit
    2, the file untouched; an ordinary gains file is replaced, as a second predict is."""
    tune, group = tmp_path / "tune", tmp_path / "cohort"
    for folder, names in ((tune, ("run.json", "result.json")), (group, ("cohort.json",))):
        folder.mkdir()
        for name in names:
            (folder / name).write_text('{"kept": true}\n')
    (group / "report.md").write_text("# kept\n")
    (group / "patients" / "a").mkdir(parents=True)
    (group / "patients" / "a" / "gains.yaml").write_text("kept\n")
    for target in (
        tune / "result.json",
        tune / "gains.yaml",  # not yet written: it would pose as the tune's own
        group / "cohort.json",
        group / "report.md",
        group / "patients" / "a" / "gains.yaml",
    ):
        before = target.read_bytes() if target.exists() else None
        code, _, _ = _predict(tmp_path, _schedule(), target)
        err = capsys.readouterr().err.strip()
        assert code == 2 and "\n" not in err and f"--out {target} is a file of the" in err
        assert (target.read_bytes() if target.exists() else None) == before
    ordinary = group / "gains.json"
    ordinary.write_text("old\n")
    for _ in range(2):
        assert _predict(tmp_path, _schedule(), ordinary)[0] == 0
        assert "gains" in json.loads(ordinary.read_text())
