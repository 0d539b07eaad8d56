"""Human segment parameters from body height and mass.

Fractions from Winter, *Biomechanics and Motor Control of Human Movement* (4th ed., 2009),
Table 4.1 (mass fraction, centre of mass and radius of gyration about it, after Dempster 1955)
and Fig. 4.1 (segment lengths as fractions of height, after Drillis & Contini 1966). The same
fractions appear in Winter's earlier editions and in Dempster's original data as tabulated there;
see `models/README.md` for how each enters the model.
"""

from __future__ import annotations

import dataclasses


@dataclasses.dataclass(frozen=True)
class Subject:
    """The person in the exoskeleton."""

    height: float = 1.755  # m, the paper's subject
    mass: float = 74.2  # kg, the paper's subject


def default_subject() -> Subject:
    return Subject()


@dataclasses.dataclass(frozen=True)
class Segment:
    """A rigid body segment in the sagittal plane.

    Attributes:
        mass: kg.
        length: m, proximal joint to distal end (for the foot: heel to toe).
        com: m, from the proximal end along the segment.
        inertia: kg m^2, about the centre of mass, for rotation in the sagittal plane.
    """

    mass: float
    length: float
    com: float
    inertia: float


# Winter Table 4.1: (mass / body mass, com / length from proximal, radius of gyration / length).
_MASS_COM_GYRATION = {
    "thigh": (0.100, 0.433, 0.323),
    "shank": (0.0465, 0.433, 0.302),
    "foot": (0.0145, 0.50, 0.475),
}
# Winter Fig. 4.1: segment length / height. Thigh: hip (0.530 H) to knee (0.285 H); shank: knee to
# ankle (0.039 H); foot: heel to toe.
_LENGTH = {"thigh": 0.245, "shank": 0.246, "foot": 0.152}
HAT_MASS_FRACTION = 0.678  # head, arms and trunk (Winter Table 4.1)
ANKLE_HEIGHT_FRACTION = 0.039  # lateral malleolus above the floor (Winter Fig. 4.1)


def segment(subject: Subject, name: str) -> Segment:
    """One leg segment ("thigh", "shank" or "foot") scaled to the subject."""
    mass_fraction, com_fraction, gyration_fraction = _MASS_COM_GYRATION[name]
    length = _LENGTH[name] * subject.height
    mass = mass_fraction * subject.mass
    return Segment(
        mass=mass,
        length=length,
        com=com_fraction * length,
        inertia=mass * (gyration_fraction * length) ** 2,
    )


def hat_mass(subject: Subject) -> float:
    return HAT_MASS_FRACTION * subject.mass


def ankle_height(subject: Subject) -> float:
    return ANKLE_HEIGHT_FRACTION * subject.height


# The subjects exojax supports: Winter's fractions and the model's joint ranges, actuator limits
# and Z-N settings are checked (tests/test_zn.py runs Z-N at both corners) from the smallest to
# the largest. It spans the fit ranges of FDA-cleared exoskeletons' labelling: ReWalk 1.60-1.90 m
# up to 100 kg, HAL 1.50-1.90 m and 40-100 kg, others up to 1.92 m and 120 kg or 2.0 m (table
# "Reported size and weight restrictions for users", https://orthexo.de/en/fda-approval, 2023).
HEIGHT_RANGE = (1.50, 1.95)  # m
MASS_RANGE = (45.0, 110.0)  # kg
# Body-mass index, kg/m^2: below 16 is WHO's severe thinness (WHO Technical Report Series 854,
# 1995), from 40 its obese class III (TRS 894, 2000); Dempster's cadaver fractions, which
# Winter tabulates, describe neither build.
BMI_RANGE = (16.0, 40.0)


def bmi(subject: Subject) -> float:
    """Body-mass index, kg/m^2."""
    return subject.mass / subject.height**2


def unsupported(subject: Subject) -> str | None:
    """Why `subject` lies outside the supported range, in one line; None if it lies inside."""
    (h_lo, h_hi), (m_lo, m_hi), (b_lo, b_hi) = HEIGHT_RANGE, MASS_RANGE, BMI_RANGE
    if not h_lo <= subject.height <= h_hi:
        return (
            f"subject.height {subject.height} m is outside the supported range "
            f"{h_lo:.2f}-{h_hi:.2f} m"
        )
    if not m_lo <= subject.mass <= m_hi:
        return f"subject.mass {subject.mass} kg is outside the supported range {m_lo:g}-{m_hi:g} kg"
    if not b_lo <= bmi(subject) <= b_hi:
        return (
            f"subject BMI {bmi(subject):.1f} kg/m^2 ({subject.mass} kg at {subject.height} m) "
            f"is outside the supported range {b_lo:g}-{b_hi:g} kg/m^2"
        )
    return None
