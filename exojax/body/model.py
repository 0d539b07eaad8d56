"""The exoskeleton-and-human model: loading it, and building it for another subject.

`models/exo_human.xml` is the model for the paper's subject (74.2 kg, 175.5 cm). `build_spec`
rewrites every subject-dependent number of that file through `mujoco.MjSpec`, so a clinic can
tune for its own patient; for the default subject it reproduces the file (a test holds it to
that). Every constant here is cited or stated as an assumption in `models/README.md`.

Any model, the built-in one or a user's own MJCF (`exojax.body.user_model`), is driven through six
joint roles, `exojax.JOINT_NAMES` (hip_l knee_l ankle_l hip_r knee_r ankle_r):
`exojax.body.addresses` maps them to the model's joints and actuators, and everything
downstream works in role order.
"""

from __future__ import annotations

import dataclasses
import pathlib

import mujoco
import numpy as np

from exojax.body import anthropometry
from exojax.core import pid_kernel

# Package data (`models/` at the top of the repository is a link to it), so that an installed
# wheel loads the same file.
MODEL_PATH = pathlib.Path(__file__).resolve().parents[1] / "models" / "exo_human.xml"
GRAVITY = 9.81
SIDES = ("l", "r")
# The harness's spring (`ExoFrame.harness_stiffness`): a fixed tendon of the trunk's height.
SUPPORT_SPRING = "support_spring"
# What holds the trunk up (ExoFrame.support).
SUPPORTS = ("bars", "harness")


@dataclasses.dataclass(frozen=True)
class ExoFrame:
    """The built-in exoskeleton's link masses and feet (a config's `[exo]` section).

    Assumptions: an aluminium frame with harmonic-drive motors. These defaults are the numbers
    of `models/exo_human.xml`; `build_spec` writes other values into the model.
    """

    waist_mass: float = 7.0  # frame 4 kg + two hip motors of 1.5 kg
    femur_bar_mass: float = 1.2  # uniform bar along the thigh
    knee_motor_mass: float = 1.3  # at the femur's distal end
    tibia_bar_mass: float = 1.0
    ankle_motor_mass: float = 0.8  # at the tibia's distal end
    foot_plate_mass: float = 0.6  # uniform plate, heel to toe
    heel_fraction: float = 0.25  # heel behind the ankle axis, as a fraction of foot length
    contact_radius: float = 0.02  # heel and toe spheres, m
    # What holds the trunk up (models/README.md, "Trunk support"): "bars", the arms on the bars as
    # a stiff spring at straight-leg height (the feet bear almost no weight; earlier runs' support);
    # "harness", a body-weight-support harness: a constant upward force of support_fraction of the
    # model's weight on the trunk, light vertical damping, no spring, so the legs carry the rest.
    support: str = "bars"
    support_drop: float = 0.0  # "bars": trunk rests this far below straight-leg height, m
    support_stiffness: float = 1.0e4  # "bars": the arms on the bars, N/m
    support_fraction: float = 0.3  # "harness": the share of the model's weight it carries
    support_damping: float = 100.0  # "harness": vertical damping on the trunk, N s/m
    # "harness": a vertical spring on the trunk about the reference's mean waist height, N/m, beside
    # the constant force: the arms on the parallel bars (or a harness on a spring) carry more as the
    # waist sinks and less as it rises; 0: the constant force alone. Its rest height is the gait's
    # (`exojax.body.task.support_spring_rest`), so it needs `[gait] close`.
    harness_stiffness: float = 0.0
    # "harness": the trunk pitches about the waist, held upright by the arms on the bars as a
    # torsional spring-damper, N m/rad and N m s/rad; 0 stiffness: it does not pitch (no joint)
    trunk_pitch_stiffness: float = 500.0
    trunk_pitch_damping: float = 100.0


def default_exo_frame() -> ExoFrame:
    return ExoFrame()


class ModelError(ValueError):
    """The model lacks something exojax needs (the six joints and their actuators)."""


@dataclasses.dataclass(frozen=True)
class ModelSource:
    """Which model a run drives (a config's `[model]` section).

    `file` empty: the built-in model (scaled by `[subject]` and `[exo]`). Otherwise a user's
    MJCF, used as written, whose joints (and, where their names differ, actuators) are mapped
    to exojax's six roles. Pairs (role, name) in role order keep the dataclass hashable.
    """

    file: str = ""
    joints: tuple[tuple[str, str], ...] = ()  # all six roles, or none: the roles' own names
    actuators: tuple[tuple[str, str], ...] = ()  # only where the default rule does not apply


def _bar_with_tip(length: float, bar_mass: float, tip_mass: float) -> tuple[float, float, float]:
    """Mass, centre of mass and inertia about it of a uniform bar with a point mass at its end."""
    mass = bar_mass + tip_mass
    com = (bar_mass * length / 2 + tip_mass * length) / mass
    inertia = (
        bar_mass * length**2 / 12
        + bar_mass * (length / 2 - com) ** 2
        + tip_mass * (length - com) ** 2
    )
    return mass, com, inertia


@dataclasses.dataclass(frozen=True)
class Geometry:
    """Subject-dependent lengths, m."""

    thigh: float
    shank: float
    foot: float
    ankle_height: float
    heel: float  # heel behind the ankle axis
    hip_height: float  # waist above the floor with straight legs and flat feet


def geometry(subject: anthropometry.Subject, exo: ExoFrame) -> Geometry:
    """`subject`'s segment lengths, ankle and hip heights (fractions of its height), and the
    heel (the exoskeleton's fraction of the foot)."""
    thigh = anthropometry.segment(subject, "thigh").length
    shank = anthropometry.segment(subject, "shank").length
    foot = anthropometry.segment(subject, "foot").length
    ankle = anthropometry.ankle_height(subject)
    return Geometry(
        thigh=thigh,
        shank=shank,
        foot=foot,
        ankle_height=ankle,
        heel=exo.heel_fraction * foot,
        hip_height=thigh + shank + ankle,
    )


def total_mass(subject: anthropometry.Subject, exo: ExoFrame) -> float:
    """The subject's mass and the exoskeleton's (waist, and both legs' links and motors), kg."""
    exo_mass = exo.waist_mass + 2 * (
        exo.femur_bar_mass
        + exo.knee_motor_mass
        + exo.tibia_bar_mass
        + exo.ankle_motor_mass
        + exo.foot_plate_mass
    )
    return subject.mass + exo_mass


def _set_inertial(body, mass: float, ipos, inertia_yy: float, inertia_axial: float, axis: int):
    # Only the sagittal (y) inertia matters for hinge motion about y; the axial one is a small
    # placeholder that keeps the inertia physical.
    inertia = np.full(3, inertia_yy)
    inertia[axis] = inertia_axial
    body.mass = mass
    body.ipos = np.asarray(ipos, dtype=float)
    body.inertia = inertia


def build_spec(
    subject: anthropometry.Subject | None = None,
    exo: ExoFrame | None = None,
    path: pathlib.Path = MODEL_PATH,
) -> mujoco.MjSpec:
    """The model's spec with every subject-dependent number set for `subject`.

    Exoskeleton links are length-adjustable, so they take the subject's segment lengths; their
    masses stay those of `exo`.
    """
    subject = subject or anthropometry.default_subject()
    exo = exo or default_exo_frame()
    spec = mujoco.MjSpec.from_file(str(path))
    geo = geometry(subject, exo)
    thigh = anthropometry.segment(subject, "thigh")
    shank = anthropometry.segment(subject, "shank")
    foot = anthropometry.segment(subject, "foot")
    femur = _bar_with_tip(geo.thigh, exo.femur_bar_mass, exo.knee_motor_mass)
    tibia = _bar_with_tip(geo.shank, exo.tibia_bar_mass, exo.ankle_motor_mass)
    r = exo.contact_radius
    sole_z = -geo.ankle_height
    heel_x, toe_x = -geo.heel, geo.foot - geo.heel

    spec.body("waist").pos = [0.0, 0.0, geo.hip_height]
    spec.body("hat").mass = anthropometry.hat_mass(subject)
    spec.body("waist").mass = exo.waist_mass
    for s in SIDES:
        for name, seg in (("thigh", thigh), ("shank", shank)):
            _set_inertial(
                spec.body(f"{name}_{s}"),
                seg.mass,
                [0, 0, -seg.com],
                seg.inertia,
                0.1 * seg.inertia,
                axis=2,
            )
        _set_inertial(
            spec.body(f"foot_{s}"),
            foot.mass,
            [heel_x + foot.com, 0, sole_z / 2],
            foot.inertia,
            0.1 * foot.inertia,
            axis=0,
        )
        for name, (mass, com, inertia) in (("exo_femur", femur), ("exo_tibia", tibia)):
            _set_inertial(
                spec.body(f"{name}_{s}"), mass, [0, 0, -com], inertia, 0.01 * inertia, axis=2
            )
        plate_inertia = exo.foot_plate_mass * geo.foot**2 / 12
        _set_inertial(
            spec.body(f"exo_foot_{s}"),
            exo.foot_plate_mass,
            [(heel_x + toe_x) / 2, 0, sole_z],
            plate_inertia,
            0.01 * plate_inertia,
            axis=0,
        )
        spec.body(f"exo_tibia_{s}").pos = [0.0, 0.0, -geo.thigh]
        spec.body(f"exo_foot_{s}").pos = [0.0, 0.0, -geo.shank]
        spec.geom(f"thigh_{s}").fromto = [0, 0, 0, 0, 0, -geo.thigh]
        spec.geom(f"shank_{s}").fromto = [0, 0, 0, 0, 0, -geo.shank]
        spec.geom(f"exo_femur_{s}").fromto = [0, 0, 0, 0, 0, -geo.thigh]
        spec.geom(f"exo_tibia_{s}").fromto = [0, 0, 0, 0, 0, -geo.shank]
        spec.geom(f"foot_{s}").fromto = [heel_x + r, 0, sole_z + r, toe_x - r, 0, sole_z + r]
        for name, x in ((f"heel_{s}", heel_x + r), (f"toe_{s}", toe_x - r)):
            spec.geom(name).pos = [x, 0, sole_z + r]
            spec.geom(name).size = [r, 0, 0]
        spec.site(f"ankle_{s}").pos = [0.0, 0.0, 0.0]
    z = spec.joint("trunk_z")
    if exo.support == "harness":
        # MuJoCo's gravity compensation on the trunk (head, arms and trunk): an upward force of
        # gravcomp x its own weight at its centre of mass, constant whatever the trunk's height,
        # as a body-weight-support system's counterweight or force control keeps it. With the
        # trunk's pitch the force, at the centre of mass above the waist, also rights it a little.
        spec.body("hat").gravcomp = (
            exo.support_fraction * total_mass(subject, exo) / anthropometry.hat_mass(subject)
        )
        z.stiffness = [0.0, 0.0, 0.0]
        z.springref = 0.0
        z.damping = [exo.support_damping, 0.0, 0.0]
        if exo.harness_stiffness > 0:
            # A fixed tendon of trunk_z alone, not the slide's own spring: the slide stays free, as
            # the loaded model is known by (`addresses.legs_bear_weight`), and the spring's rest
            # height is set once the gait is known (`task.support_spring_rest`).
            spring = spec.add_tendon()
            spring.name = SUPPORT_SPRING
            spring.stiffness = [exo.harness_stiffness, 0.0, 0.0]
            spring.springlength = [0.0, 0.0]
            spring.wrap_joint("trunk_z", 1.0)
        if exo.trunk_pitch_stiffness > 0:
            # A person's trunk is not held upright by the world: held so, a stance leg's three
            # joints and the flat foot close a loop whose integrals can wind up against each
            # other, which a pitching trunk opens (measured both ways: models/README.md, Trunk
            # support). Placed after the slides, about the hip axis.
            pitch = spec.body("waist").add_joint()
            pitch.name = "trunk_pitch"
            pitch.type = mujoco.mjtJoint.mjJNT_HINGE
            pitch.axis = [0.0, 1.0, 0.0]
            pitch.stiffness = [exo.trunk_pitch_stiffness, 0.0, 0.0]
            pitch.damping = [exo.trunk_pitch_damping, 0.0, 0.0]
        return spec
    # The arms carry the trunk: with no foot on the floor the spring holds it support_drop below
    # straight-leg height, so a stance foot bears load through the floor contact.
    z.stiffness = [exo.support_stiffness, 0.0, 0.0]
    z.springref = -exo.support_drop + total_mass(subject, exo) * GRAVITY / exo.support_stiffness
    return spec


def load_model(
    subject: anthropometry.Subject | None = None, exo: ExoFrame | None = None
) -> mujoco.MjModel:
    """The default model as written in `models/`, or rebuilt for another subject."""
    if subject is None and exo is None:
        return compile_spec(mujoco.MjSpec.from_file(str(MODEL_PATH)))
    return compile_spec(build_spec(subject, exo))


def compile_spec(spec: mujoco.MjSpec) -> mujoco.MjModel:
    """Every model exojax runs is compiled here, so that what a rollout needs of every model
    (such as room for per-simulation controller state) is set in one place."""
    # The native C-engine loop keeps each simulation's gains and PID/ITAE state in userdata.
    spec.nuserdata = max(spec.nuserdata, pid_kernel.USERDATA_SIZE)
    return spec.compile()
