"""A cohort's patients: read from a CSV or sampled, checked, and split into training and held out.

Pure: `read_csv` takes the file's text, nothing here writes. Every refusal is a `CohortError`
with one line for the user.

Sampling draws height and body-mass index jointly (uniform in each, mass = BMI x height^2),
keeping the draws within the mass limit and exojax's supported subjects, as device labelling
states fit ranges: about 1.60-1.90 m and up to 100 kg for one FDA-cleared exoskeleton, 1.50-1.90 m
and 40-100 kg for another (table "Reported size and weight restrictions for users",
https://orthexo.de/en/fda-approval, 2023). Gait periods are drawn uniformly: exoskeleton users
walk far below healthy speeds (about 0.26 m/s on average, Louie et al. 2015, J. NeuroEng.
Rehabil. 12:82), here 1.6-2.6 s a cycle around the paper's 2 s on parallel bars. A patient's
period, read or drawn, is within `PERIOD_RANGE` (0.8-4.0 s; `exojax.config.schema` says why).
"""

from __future__ import annotations

import csv
import dataclasses
import hashlib
import io
import math
import re

import numpy as np

from exojax.body import anthropometry
from exojax.config.checks import cohort_checks as checks  # noqa: F401  (re-exported)
from exojax.config.schema import (  # noqa: F401  (re-exported)
    FEATURES,
    MODES,
    PERIOD_RANGE,
    CohortConfig,
)
from exojax.core import gainset

# The cohort's schema (`CohortConfig`, its `MODES` and `FEATURES`) and its checks are part of the
# run's configuration (`[cohort]`, `exojax.config`), the layer below; they stay reachable here.

REQUIRED_COLUMNS = ("id", "height", "mass")
OPTIONAL_COLUMNS = ("period", "sides")
COLUMNS = (*REQUIRED_COLUMNS, *OPTIONAL_COLUMNS)
# A patient's id names its folder (patients/<id>/): one plain file-name component, so that no id
# reaches outside the run (a slash, "..", an absolute path) or needs quoting in a shell (a space).
ID_PATTERN = re.compile(r"[A-Za-z0-9_-][A-Za-z0-9._-]*")
ID_MAX_LENGTH = 64
# The default subject's scenario: its tuned gains are the comparison every clinic has today.
DEFAULT_ID = "default"


class CohortError(ValueError):
    """A cohort that cannot be run; one line for the user."""


@dataclasses.dataclass(frozen=True)
class Patient:
    """One patient: an id, a body, and a gait period (None: the config's)."""

    id: str
    height: float
    mass: float
    period: float | None = None
    sides: str | None = None

    def subject(self) -> anthropometry.Subject:
        return anthropometry.Subject(height=self.height, mass=self.mass)


def _number(where: str, text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise CohortError(f"{where} must be a number, got {text!r}") from None
    if not math.isfinite(value) or value <= 0:
        raise CohortError(f"{where} must be a positive number, got {text!r}")
    return value


def id_problem(patient_id: str) -> str | None:
    """Why `patient_id` cannot name a patient's folder, in a few words; None if it can.

    An id is one file-name component of letters, digits, '-', '_' and '.', not starting with
    '.' (so neither '.' nor '..'), at most `ID_MAX_LENGTH` characters.
    """
    if not patient_id:
        return "empty id"
    if len(patient_id) > ID_MAX_LENGTH:
        return f"id longer than {ID_MAX_LENGTH} characters"
    if not ID_PATTERN.fullmatch(patient_id):
        return (
            "an id names the patient's folder: letters, digits, '-', '_' and '.' only "
            "(no space, no slash, not starting with '.')"
        )
    return None


def read_csv(text: str, where: str = "patients") -> list[Patient]:
    """The patients of a CSV's text: columns id, height (m), mass (kg); optional period (s) and
    sides ("shared" or "separate"); each checked against exojax's supported subjects.

    Raises:
        CohortError: a missing, unknown or repeated column, a row with more values than the
            header, an id that cannot name a folder (`id_problem`), a duplicate id (letter case
            aside: a case-insensitive file system would give both one folder), a value that is
            not a positive number, a subject outside the supported range, a blank period in a
            file with a period column, a period outside `PERIOD_RANGE`, unknown sides, no rows.
    """
    reader = csv.DictReader(io.StringIO(text))
    columns = [c.strip() for c in reader.fieldnames or []]
    missing = [c for c in REQUIRED_COLUMNS if c not in columns]
    if missing:
        raise CohortError(f"{where}: missing column {missing[0]} (columns: id, height, mass)")
    unknown = [c for c in columns if c not in COLUMNS]
    if unknown:
        raise CohortError(f"{where}: unknown column {unknown[0]!r} (known: {', '.join(COLUMNS)})")
    repeated = [c for i, c in enumerate(columns) if c in columns[:i]]
    if repeated:
        raise CohortError(f"{where}: column {repeated[0]} appears twice")
    patients, seen = [], set()
    for raw in reader:
        # The line the row ends on (a blank line before it or a quoted line break counts).
        at = f"{where} line {reader.line_num}"
        if None in raw:
            raise CohortError(f"{at}: more values than the header's {len(columns)} columns")
        row = {k.strip(): (v or "").strip() for k, v in raw.items()}
        why = id_problem(row["id"])
        if why is not None:
            raise CohortError(f"{at}: {why}" + (f": {row['id']!r}" if row["id"] else ""))
        key = row["id"].casefold()
        if key in seen or key == DEFAULT_ID:
            taken = "duplicate" if key in seen else "reserved (the default subject's)"
            raise CohortError(f"{at}: {taken} id {row['id']!r}")
        seen.add(key)
        period = row.get("period")
        if period == "":
            raise CohortError(
                f"{at}: period is blank: give this patient's gait period (s), or leave the "
                "period column out to give every patient [gait] period"
            )
        sides = row.get("sides") or None
        if sides is not None and sides not in gainset.SIDES:
            raise CohortError(f"{at}: sides must be one of {', '.join(gainset.SIDES)}")
        patient = Patient(
            id=row["id"],
            height=_number(f"{at}: height", row["height"]),
            mass=_number(f"{at}: mass", row["mass"]),
            period=None if period is None else _number(f"{at}: period", period),
            sides=sides,
        )
        if patient.period is not None and not (
            PERIOD_RANGE[0] <= patient.period <= PERIOD_RANGE[1]
        ):
            raise CohortError(
                f"{at}: patient {patient.id}: period {patient.period:g} s is outside the "
                f"supported {PERIOD_RANGE[0]:g}-{PERIOD_RANGE[1]:g} s a gait cycle"
            )
        why = anthropometry.unsupported(patient.subject())
        if why is not None:
            raise CohortError(f"{at}: patient {patient.id}: {why.removeprefix('subject ')}")
        patients.append(patient)
    if not patients:
        raise CohortError(f"{where}: no patients")
    return patients


def sample(cohort: CohortConfig) -> list[Patient]:
    """`cohort.n` patients drawn with `cohort.seed` (see the module's docstring), ids p01, p02..

    Raises:
        CohortError: ranges that leave no supported subject to draw.
    """
    rng = np.random.default_rng(cohort.seed)
    patients: list[Patient] = []
    width = len(str(cohort.n))
    for _ in range(1000 * cohort.n):
        if len(patients) == cohort.n:
            break
        height = float(rng.uniform(*cohort.height_range))
        mass = float(rng.uniform(*cohort.bmi_range)) * height**2
        period = float(rng.uniform(*cohort.period_range))
        subject = anthropometry.Subject(round(height, 3), round(mass, 1))
        if subject.mass > cohort.mass_max or anthropometry.unsupported(subject) is not None:
            continue
        patients.append(
            Patient(
                f"p{len(patients) + 1:0{width}d}", subject.height, subject.mass, round(period, 2)
            )
        )
    if len(patients) < cohort.n:
        raise CohortError(
            "cohort.height_range, bmi_range and mass_max leave (almost) no supported subject "
            f"to sample (supported {anthropometry.HEIGHT_RANGE[0]}-{anthropometry.HEIGHT_RANGE[1]}"
            f" m, {anthropometry.MASS_RANGE[0]:g}-{anthropometry.MASS_RANGE[1]:g} kg)"
        )
    return patients


def split(
    patients: list[Patient], cohort: CohortConfig, held_out: list[Patient] | None = None
) -> tuple[list[Patient], list[Patient]]:
    """(training, held out): the second file's patients where given, else a seeded draw of
    round(holdout x n) patients (at least one where holdout > 0), each list in id order.

    Raises:
        CohortError: no one left to train on, or an id in both files.
    """
    if held_out is not None:
        # Letter case aside, as `read_csv` compares ids: each names a folder.
        first = {p.id.casefold() for p in patients}
        both = sorted(p.id for p in held_out if p.id.casefold() in first)
        if both:
            raise CohortError(f"patient {both[0]} is both in cohort.file and cohort.holdout_file")
        train, test = list(patients), list(held_out)
    else:
        count = round(cohort.holdout * len(patients))
        count = max(count, 1) if cohort.holdout > 0 else 0
        order = sorted(patients, key=lambda p: p.id)
        # A stream of its own, so that the split does not shift with the sampling's draws.
        chosen = set(np.random.default_rng([cohort.seed, 1]).permutation(len(order))[:count])
        test = [p for i, p in enumerate(order) if i in chosen]
        train = [p for i, p in enumerate(order) if i not in chosen]
    if not train:
        raise CohortError(
            f"cohort.holdout leaves no patient to train on ({len(test)} of "
            f"{len(train) + len(test)} held out)"
        )
    return sorted(train, key=lambda p: p.id), sorted(test, key=lambda p: p.id)


def sides_of(patients: list[Patient], default: str) -> str:
    """The cohort's one gain layout: the patients' sides where they give them, else `default`.

    Raises:
        CohortError: patients that ask for both layouts (one batch tunes one layout).
    """
    given = {p.sides for p in patients if p.sides is not None}
    if len(given) > 1:
        raise CohortError(
            "patients ask for both shared and separate sides: one cohort tunes one layout"
        )
    return given.pop() if given else default


def patient_seed(seed: int, patient_id: str) -> int:
    """A patient's own seed, from the run's seed and its id alone (so not from who else is in
    the cohort); the default subject keeps the run's seed, as `exojax tune` would."""
    if patient_id == DEFAULT_ID:
        return seed
    digest = hashlib.sha256(f"{seed}:{patient_id}".encode()).digest()
    return int.from_bytes(digest[:4], "little") & 0x7FFFFFFF
