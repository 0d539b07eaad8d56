"""A walking cycle that closes on a subject's model: the least change to its joint angles so
that the feet meet the floor as feet do.

The built-in model's trunk slides along x and z; the closure takes it upright (under the bars it
cannot pitch; under the harness it pitches on a spring, by a few degrees, which the closure does
not model), so the waist is where both legs start, and a cycle of joint angles decides where both
feet are relative to it. Published
mean curves were measured on other people's legs: on this model the leading heel hangs above the
floor at heel strike and the swing toe brushes it (`models/README.md`, "Reference gait"). This
module measures how far a cycle is from closing (`measure`) and corrects it by least squares
(`close_cycle`), with the method and the event phases in `models/README.md`, "Closing the gait
on the model":

- planar forward kinematics of a leg (`spheres`): hip joint at the waist, thigh and shank
  along their links, the heel and toe contact spheres fixed to the foot, as `model.build_spec`
  places them;
- unknowns: smooth periodic corrections of every joint (Fourier series), the waist's height
  z(phase) and its forward position x(phase) = stride * phase + p(phase); for a symmetric gait
  (the right leg is the left half a cycle later) z and p repeat every half cycle, so one leg's
  constraints hold both;
- residuals: heel strike at phase 0 on the heel sphere, toes up; a heel rocker to foot flat;
  the foot flat (both spheres on the floor) until heel-off; a toe rocker to toe-off; every
  contact sphere rolls without slip (its contact point fixed in x); in swing the lowest
  sphere clears the floor, by `clearance` in mid-swing; the change from the given cycle per
  joint, bounded by `MAX_CHANGE_DEG`; smoothness.

This module is pure: arrays in, arrays out, no I/O.
"""

from __future__ import annotations

import dataclasses
import functools
import math

import numpy as np
from scipy import optimize

from exojax.body import anthropometry, model, trajectory

# A foot sphere this close to the floor touches it (m): the tolerance of the kinematic stance.
ON_FLOOR = 1e-3
# The bounds on the correction the issue sets: per joint, against the given (published) mean.
MAX_CHANGE_DEG = 5.0
MAX_RMS_DEG = 3.0
DEFAULT_CLEARANCE = 0.020  # m, mid-swing target (normal minimum toe clearance 11-19 mm)
TABLE_PHASES = 100  # rows of the corrected cycle
HARMONICS = 12  # of each joint's correction
TRUNK_HARMONICS = 16  # the highest of the waist's height and forward position
SAMPLES = 200  # phases the residuals are taken at
MEASURE_SAMPLES = 1000  # phases `measure` looks at
# Levenberg-Marquardt gets within 0.01 mm of its optimum in about 40 evaluations and then
# crawls along the rounded bounds; it stops at a relative change of the cost of FTOL.
FTOL = 1e-5
MAX_EVALUATIONS = 100


@dataclasses.dataclass(frozen=True)
class Leg:
    """A leg in the sagittal plane as the built-in model builds it, m.

    The hip joint sits at the waist (in x and z); the foot's two contact spheres (radius
    `radius`) are fixed to the foot at (heel_x, sphere_z) and (toe_x, sphere_z) from the ankle
    axis, with the foot level.
    """

    thigh: float
    shank: float
    heel_x: float
    toe_x: float
    sphere_z: float
    radius: float


def leg_of(subject: anthropometry.Subject, exo: model.ExoFrame) -> Leg:
    """The built-in model's leg for `subject` (`model.build_spec` places the spheres so)."""
    geo = model.geometry(subject, exo)
    r = exo.contact_radius
    return Leg(
        thigh=geo.thigh,
        shank=geo.shank,
        heel_x=-geo.heel + r,
        toe_x=geo.foot - geo.heel - r,
        sphere_z=-geo.ankle_height + r,
        radius=r,
    )


@dataclasses.dataclass(frozen=True)
class Events:
    """The stance's contact events, as fractions of a leg's own cycle (0 = its heel strike).

    Defaults (`models/README.md`, "Closing the gait on the model"): the foot flat at 8 %, within
    the loading response (0-10 %), heel-off at the start of terminal stance (30 %) and toe-off
    at 60 %, the phases of Perry & Burnfield (2010); with the other leg half a cycle later, each
    double support lasts 10 %. The mid-swing window, where the clearance target holds, is their
    mid swing (73-87 %).
    """

    foot_flat: float = 0.08
    heel_off: float = 0.30
    toe_off: float = 0.60
    mid_swing: tuple[float, float] = (0.73, 0.87)
    heel_strike_pitch_deg: float = 5.0  # the foot at least this toes-up at heel strike


def spheres(leg: Leg, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The contact spheres' centres relative to the hip joint, and the foot's pitch.

    Args:
        leg: the leg's geometry.
        q: (..., 3) rad, hip knee ankle (flexion and dorsiflexion positive; `hip` is the thigh's
            angle to the vertical: the waist taken upright).

    Returns:
        centres (..., 2, 2): heel and toe, (x forward, z up), m; pitch (...): the foot's angle
        to the floor, toes up positive, rad (hip - knee + ankle).
    """
    hip, knee, ankle = q[..., 0], q[..., 1], q[..., 2]
    shank = hip - knee
    pitch = shank + ankle
    ankle_x = leg.thigh * np.sin(hip) + leg.shank * np.sin(shank)
    ankle_z = -leg.thigh * np.cos(hip) - leg.shank * np.cos(shank)
    cos, sin = np.cos(pitch), np.sin(pitch)
    centres = []
    for fx in (leg.heel_x, leg.toe_x):
        x = ankle_x + cos * fx - sin * leg.sphere_z
        z = ankle_z + sin * fx + cos * leg.sphere_z
        centres.append(np.stack([x, z], axis=-1))
    return np.stack(centres, axis=-2), pitch


def _anchor(leg: Leg, centres: np.ndarray, pitch: np.ndarray) -> np.ndarray:
    """Where on the floor the foot stands, in x relative to the hip, referred to its heel.

    A sphere rolling without slip keeps `centre_x + radius * pitch` fixed; the toe's is moved
    back by the flat foot's heel-to-toe distance, so that the lower sphere's value is one number
    that stays fixed through heel rocker, foot flat and toe rocker when nothing slips.
    """
    heel = centres[..., 0, 0] + leg.radius * pitch
    toe = centres[..., 1, 0] + leg.radius * pitch - (leg.toe_x - leg.heel_x)
    return np.where(centres[..., 0, 1] <= centres[..., 1, 1], heel, toe)


@dataclasses.dataclass(frozen=True)
class ClosureReport:
    """How a cycle meets the floor on a leg: kinematics, the waist where the lower foot touches.

    Lengths in mm, phases in fractions of the cycle (0 = left heel strike).

    Attributes:
        heel_strike_gap: the left heel sphere above the floor at phase 0 (the right's at 0.5
            for a cycle with its own right leg: the larger), 0 where it touches.
        events: the left foot's measured (heel strike, foot flat, heel-off, toe-off): where it
            comes within `ON_FLOOR` of the floor, both spheres do, the heel leaves, the toe does.
        stance: (left, right) fraction of the cycle each foot is within `ON_FLOOR`.
        double_support: fraction of the cycle both are.
        swing_clearance: the lowest sphere's least height in either foot's mid-swing.
        slip: the most the feet's contact points move against each other while both touch
            (with one foot down the waist follows it, so only double support can slip).
        penetration: the deepest sphere below the floor with the waist at `trunk_z`; 0 where
            the waist is where the lower foot touches.
        trunk_height: (lowest, highest) the waist's height above the floor, m.
    """

    heel_strike_gap: float
    events: tuple[float, float, float, float]
    stance: tuple[float, float]
    double_support: float
    swing_clearance: float
    slip: float
    penetration: float
    trunk_height: tuple[float, float]

    @property
    def trunk_range(self) -> float:
        """mm, how far the waist's height moves over the cycle."""
        return 1e3 * (self.trunk_height[1] - self.trunk_height[0])


def _both_legs(cycle: trajectory.GaitCycle, phase: np.ndarray) -> np.ndarray:
    q = trajectory.cycle_angles(phase, cycle)
    return np.stack([q[:, :3], q[:, 3:]])  # (2, T, 3)


def _runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """(start, stop) of each cyclic run of True in `mask` (stop may pass len: wraps)."""
    n = len(mask)
    if mask.all():
        return [(0, n)]
    if not mask.any():
        return []
    shift = int(np.argmin(mask))  # a False: runs start after it
    rolled = np.roll(mask, -shift)
    edges = np.diff(np.concatenate([[0], rolled.astype(int), [0]]))
    starts, stops = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)
    return [(int(a + shift), int(b + shift)) for a, b in zip(starts, stops, strict=True)]


def measure(
    cycle: trajectory.GaitCycle,
    leg: Leg,
    events: Events | None = None,
    trunk_z: np.ndarray | None = None,
    samples: int = MEASURE_SAMPLES,
) -> ClosureReport:
    """How far `cycle` is from closing on `leg`, without changing it.

    Args:
        cycle: the walking cycle.
        leg: the leg's geometry (`leg_of`).
        events: where the mid-swing window lies (only that is read).
        trunk_z: (samples,) m, the waist's height at phases k / samples; None: where the lower
            foot touches the floor (then nothing penetrates).
    """
    events = events or Events()
    phase = np.arange(samples) / samples
    centres, pitch = spheres(leg, _both_legs(cycle, phase))  # (2, T, 2, 2), (2, T)
    low = centres[..., 1].min(axis=-1) - leg.radius  # (2, T) lowest sphere's bottom vs hip
    touching_z = -low.min(axis=0)
    z = touching_z if trunk_z is None else np.asarray(trunk_z, dtype=float)
    height = low + z  # (2, T) each foot's lowest point above the floor
    down = height <= ON_FLOOR
    both = down.all(axis=0)
    anchor = _anchor(leg, centres, pitch)  # (2, T)
    slip = 0.0
    for a, b in _runs(both):
        idx = np.arange(a, b) % samples
        gap = anchor[0, idx] - anchor[1, idx]
        slip = max(slip, float(np.ptp(gap)))
    heel = centres[..., 0, 1] - leg.radius + z  # (2, T) heel spheres' bottoms
    gap = heel[0, 0] if cycle.symmetric else max(heel[0, 0], heel[1, samples // 2])
    lo, hi = events.mid_swing
    swing = (phase >= lo) & (phase <= hi)
    own = np.stack([swing, np.roll(swing, samples // 2)])  # the right leg's own mid swing
    return ClosureReport(
        heel_strike_gap=1e3 * max(0.0, float(gap)),
        events=_events(phase, down[0], centres[0, :, :, 1] - leg.radius + z[:, None]),
        stance=(float(down[0].mean()), float(down[1].mean())),
        double_support=float(both.mean()),
        swing_clearance=1e3 * float(height[own].min()),
        slip=1e3 * slip,
        penetration=1e3 * max(0.0, -float((centres[..., 1] - leg.radius + z[:, None]).min())),
        trunk_height=(float(z.min()), float(z.max())),
    )


def _events(phase, down, bottoms) -> tuple[float, float, float, float]:
    """The left foot's (heel strike, foot flat, heel-off, toe-off) phases, measured; nan where
    the foot never does it. `bottoms` (T, 2): the heel's and toe's lowest points."""
    runs = _runs(down)
    if not runs:
        return (math.nan,) * 4
    # The stance is the longest run of contact, whatever else brushes the floor.
    a, b = max(runs, key=lambda r: r[1] - r[0])
    idx = np.arange(a, b) % len(phase)
    flat = np.flatnonzero((bottoms[idx] <= ON_FLOOR).all(axis=1))
    ff, ho = (idx[flat[0]], idx[flat[-1]]) if len(flat) else (None, None)
    at = lambda i: math.nan if i is None else float(phase[i])  # noqa: E731
    return at(idx[0]), at(ff), at(ho), float(phase[idx[-1]])


@dataclasses.dataclass(frozen=True, eq=False)
class Closure:
    """A cycle corrected to close on a leg, and how it then meets the floor.

    Attributes:
        cycle: the corrected cycle, tabulated at `TABLE_PHASES` phases.
        change_max: (3,) deg, hip knee ankle: the largest change from the given cycle (over
            both legs for a cycle with its own right leg).
        change_rms: (3,) deg, the RMS change over the cycle.
        events: the contact events the correction aimed at.
        report: the corrected cycle measured as `measure` measures any cycle (the waist where
            the lower foot touches).
        solved: the corrected cycle measured with the waist height the correction found (its
            penetration is the corrected kinematics' own).
        trunk_z: (SAMPLES,) m, that waist height at phases k / SAMPLES.
        trunk_x: (SAMPLES,) m, the waist's forward position there (the left foot's heel
            stands at x = 0 in its first stance).
        unmet: one line per bound or constraint not met within its tolerance, empty if all are.
        waist_slope: (2,) m per cycle, d(x, z) / d phase of the waist at phase 0 (the left
            heel strike): divided by the period, the velocity a body walking this cycle has there.
    """

    cycle: trajectory.GaitCycle
    change_max: np.ndarray
    change_rms: np.ndarray
    events: Events
    report: ClosureReport
    solved: ClosureReport
    trunk_z: np.ndarray
    trunk_x: np.ndarray
    unmet: tuple[str, ...]
    waist_slope: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros(2))


def _basis(phase: np.ndarray, harmonics: np.ndarray) -> np.ndarray:
    """(T, 1 + 2 H): 1, cos(2 pi k phase), sin(2 pi k phase) for k in `harmonics`."""
    arg = 2 * np.pi * phase[:, None] * harmonics[None, :]
    return np.concatenate([np.ones((len(phase), 1)), np.cos(arg), np.sin(arg)], axis=1)


def _basis_slope(phase: np.ndarray, harmonics: np.ndarray) -> np.ndarray:
    """(T, 1 + 2 H): `_basis`'s columns differentiated in phase."""
    k = 2 * np.pi * harmonics[None, :]
    arg = k * phase[:, None]
    return np.concatenate([np.zeros((len(phase), 1)), -k * np.sin(arg), k * np.cos(arg)], axis=1)


class _Problem:
    """The least-squares problem: its unknowns' layout, its residuals and their Jacobian.

    A contact residual at sample t depends only on that sample's joint angles and waist
    position (and the foot's anchor), so its derivatives are taken per sample (central
    differences of the kinematics, all samples at once) and chained through the Fourier bases;
    the prior's and the smoothness terms are linear or nearly so, and differentiated exactly.
    """

    # Residual weights: per mm of a contact constraint; per degree of change, over the cycle
    # (so that its sum of squares is the mean square change); per degree beyond a bound; per
    # degree (per mm for the waist) of the curvature-weighted coefficients.
    CONTACT = 3.0
    PRIOR = 0.15
    BOUND = 30.0
    SMOOTH = 0.02
    TRUNK_SMOOTH = 0.02
    STEP = 1e-6  # rad and m, the kinematics' central difference
    # The one-sided constraints' corner, rounded over this much (m, deg): a smooth corner lets
    # Gauss-Newton converge in tens of steps instead of crawling along a kink.
    SOFT_M = 1e-4
    SOFT_DEG = 0.05

    def __init__(self, cycle, leg, events, clearance, max_change_deg):
        self.leg, self.events, self.clearance = leg, events, clearance
        self.phase = np.arange(SAMPLES) / SAMPLES
        self.legs = 1 if cycle.symmetric else 2
        self.q0 = _both_legs(cycle, self.phase)[: self.legs]  # (L, T, 3)
        k = np.arange(1, HARMONICS + 1)
        self.joint_basis = _basis(self.phase, k)  # (T, nj)
        self.joint_k2 = np.concatenate([[0.0], k**2, k**2]) / HARMONICS**2
        kt = _trunk_harmonics(cycle.symmetric)
        self.trunk_basis = _basis(self.phase, kt)  # (T, nt)
        self.trunk_k2 = np.concatenate([[0.0], kt**2, kt**2]) / kt[-1] ** 2
        self.nj = self.joint_basis.shape[1]
        self.nt = self.trunk_basis.shape[1]
        # The bounds aimed at, a little inside the so that the rounded corner and the
        # table's interpolation still land within them.
        self.bound_deg = max_change_deg - 0.1
        self.rms_deg = MAX_RMS_DEG - 0.1
        # Each leg's own phase (0 = its heel strike) and which constraint holds where.
        offsets = np.array([0.0, 0.5])[: self.legs, None]
        own = np.mod(self.phase - offsets, 1.0)
        self.previous = np.floor(self.phase - offsets)  # (L, T): -1 before the leg's strike
        ev, eps = events, 1e-9
        self.masks = np.stack(
            [
                own <= ev.heel_off + eps,  # heel on the floor
                own <= ev.heel_off + eps,  # heel rolls without slip
                (own >= ev.foot_flat - eps) & (own <= ev.toe_off + eps),  # toe on the floor
                (own >= ev.foot_flat - eps) & (own <= ev.toe_off + eps),  # toe rolls, no slip
                own < ev.foot_flat,  # heel rocker: toe above the floor
                (own > ev.heel_off) & (own <= ev.toe_off + eps),  # toe rocker: heel above
                own < ev.foot_flat,  # heel rocker: toes up
                (own > ev.heel_off) & (own <= ev.toe_off + eps),  # toe rocker: toes down
                own == 0,  # heel strike: toes up at least heel_strike_pitch_deg
                own > ev.toe_off + eps,  # swing: heel clears the envelope
                own > ev.toe_off + eps,  # swing: toe clears it
            ],
            axis=1,
        ).astype(float)  # (L, 11, T)
        self.need = clearance * _envelope(own, ev)  # (L, T)
        self.held = np.flatnonzero(self.masks.ravel())  # the contact rows that can be nonzero
        self.n_joint = self.legs * 3 * self.nj

    def size(self) -> int:
        return self.n_joint + 2 * self.nt + 1 + (self.legs - 1)

    def unpack(self, x):
        joints = x[: self.n_joint].reshape(self.legs, 3, self.nj)
        z = x[self.n_joint : self.n_joint + self.nt]
        p = x[self.n_joint + self.nt : self.n_joint + 2 * self.nt]
        stride = x[self.n_joint + 2 * self.nt]
        anchors = np.concatenate([[0.0], x[self.n_joint + 2 * self.nt + 1 :]])
        return joints, z, p, stride, anchors

    def change(self, joints) -> np.ndarray:
        """(L, T, 3) rad."""
        return np.einsum("tc,ljc->ltj", self.joint_basis, joints)

    def waist(self, z, p, stride):
        """The waist's (x, z) at the samples, m."""
        return stride * self.phase + self.trunk_basis @ p, self.trunk_basis @ z

    def initial(self) -> np.ndarray:
        """Zero change; the waist at the lower foot's mean height; the stride from foot flat."""
        x = np.zeros(self.size())
        centres, _ = spheres(self.leg, self.q0)
        low = centres[..., 1].min(axis=-1) - self.leg.radius
        n = self.n_joint
        x[n] = -float(low.min(axis=0).mean())
        ev = self.events
        i, j = (int(round(p * SAMPLES)) for p in (ev.foot_flat, ev.heel_off))
        heel = centres[0, :, 0, 0]
        stride = (heel[i] - heel[j]) / (ev.heel_off - ev.foot_flat)
        x[n + self.nt] = -heel[i] - stride * ev.foot_flat
        x[n + 2 * self.nt] = stride
        if self.legs == 2:
            x[-1] = stride / 2
        return x

    def anchor(self, anchors, stride) -> np.ndarray:
        """(L, T) where each foot stands at each sample, m: a stance that began in the previous
        cycle (the right foot's, early in the left's cycle) stood a stride further back."""
        return anchors[:, None] + stride * self.previous

    def contact(self, q, waist_x, waist_z, anchor) -> np.ndarray:
        """(L, 11, T) the contact residuals (0 where a constraint does not hold)."""
        leg, r = self.leg, self.leg.radius
        centres, pitch = spheres(leg, q)  # (L, T, 2, 2), (L, T)
        hx, hz = centres[..., 0, 0] + waist_x, centres[..., 0, 1] + waist_z - r
        tx, tz = centres[..., 1, 0] + waist_x, centres[..., 1, 1] + waist_z - r
        a = anchor
        strike = math.radians(self.events.heel_strike_pitch_deg)
        rows = [
            hz,
            hx + r * pitch - a,
            tz,
            tx + r * pitch - a - (leg.toe_x - leg.heel_x),
            _hinge(-tz, self.SOFT_M),
            _hinge(-hz, self.SOFT_M),
            r * _hinge(-pitch, self.SOFT_M / r),
            r * _hinge(pitch, self.SOFT_M / r),
            r * _hinge(strike - pitch, self.SOFT_M / r),
            _hinge(self.need - hz, self.SOFT_M),
            _hinge(self.need - tz, self.SOFT_M),
        ]
        return 1e3 * self.CONTACT * np.stack(rows, axis=1) * self.masks

    def _local(self, x):
        joints, z, p, stride, anchors = self.unpack(x)
        change = self.change(joints)
        waist_x, waist_z = self.waist(z, p, stride)
        return joints, change, waist_x, waist_z, self.anchor(anchors, stride), z, p

    def residuals(self, x) -> np.ndarray:
        joints, change, waist_x, waist_z, anchor, z, p = self._local(x)
        contact = self.contact(self.q0 + change, waist_x, waist_z, anchor)
        return np.concatenate([contact.ravel()[self.held], self._prior(joints, change, z, p)])

    def _prior(self, joints, change, z, p) -> np.ndarray:
        deg = np.degrees(change)  # (L, T, 3)
        rms = np.sqrt((deg**2).mean(axis=1))  # (L, 3)
        return np.concatenate(
            [
                self.PRIOR * deg.ravel() / math.sqrt(SAMPLES),
                self.BOUND * _hinge(np.abs(deg) - self.bound_deg, self.SOFT_DEG).ravel(),
                self.BOUND * _hinge(rms - self.rms_deg, self.SOFT_DEG).ravel(),
                self.SMOOTH * HARMONICS * np.degrees(joints * self.joint_k2).ravel(),
                self.TRUNK_SMOOTH * 1e3 * z * self.trunk_k2,
                self.TRUNK_SMOOTH * 1e3 * p * self.trunk_k2,
            ]
        )

    def jacobian(self, x) -> np.ndarray:
        joints, change, waist_x, waist_z, anchor, z, p = self._local(x)
        q = self.q0 + change
        h = self.STEP
        L, T, nj, nt = self.legs, SAMPLES, self.nj, self.nt

        def diff(dq=None, dx=0.0, dz=0.0, da=0.0):
            plus = self.contact(q + dq, waist_x + dx, waist_z + dz, anchor + da)
            minus = self.contact(q - dq, waist_x - dx, waist_z - dz, anchor - da)
            return (plus - minus) / (2 * h)  # (L, 11, T)

        zero_q, zero_a = np.zeros_like(q), 0.0
        rows = L * 11 * T
        jac = np.zeros((rows, self.size()))
        for j in range(3):
            dq = zero_q.copy()
            dq[..., j] = h
            d = diff(dq=dq, da=zero_a)  # (L, 11, T): each leg's residuals on its own angle
            for leg in range(L):
                block = d[leg][:, :, None] * self.joint_basis[None]  # (11, T, nj)
                col = (leg * 3 + j) * nj
                r0 = leg * 11 * T
                jac[r0 : r0 + 11 * T, col : col + nj] = block.reshape(11 * T, nj)
        d_x = diff(dq=zero_q, dx=h, da=zero_a).ravel()
        d_z = diff(dq=zero_q, dz=h, da=zero_a).ravel()
        sample = np.tile(np.arange(T), L * 11)  # each contact row's sample
        n = self.n_joint
        jac[:, n : n + nt] = d_z[:, None] * self.trunk_basis[sample]
        jac[:, n + nt : n + 2 * nt] = d_x[:, None] * self.trunk_basis[sample]
        d_a = diff(dq=zero_q, da=h)  # (L, 11, T): each leg's rows on its own anchor
        previous = np.broadcast_to(self.previous[:, None, :], d_a.shape)
        jac[:, n + 2 * nt] = d_x * self.phase[sample] + (d_a * previous).ravel()
        if L == 2:
            jac[:, -1] = np.concatenate([np.zeros(11 * T), d_a[1].ravel()])
        return np.concatenate([jac[self.held], self._prior_jacobian(joints, change)])

    def _prior_jacobian(self, joints, change) -> np.ndarray:
        L, T, nj, nt = self.legs, SAMPLES, self.nj, self.nt
        size, n = self.size(), self.n_joint
        deg = np.degrees(change)  # (L, T, 3)
        to_deg = math.degrees(1.0)

        def per_sample(weight):  # weight (L, T, 3) -> rows (L T 3, size) in deg's ravel order
            out = np.zeros((L, T, 3, size))
            for leg in range(L):
                for j in range(3):
                    col = (leg * 3 + j) * nj
                    out[leg, :, j, col : col + nj] = weight[leg, :, j, None] * self.joint_basis
            return out.reshape(L * T * 3, size)

        prior = per_sample(np.full_like(deg, self.PRIOR * to_deg / math.sqrt(SAMPLES)))
        slope = _hinge_slope(np.abs(deg) - self.bound_deg, self.SOFT_DEG)
        bound = per_sample(self.BOUND * to_deg * np.sign(deg) * slope)
        rms = np.sqrt((deg**2).mean(axis=1))  # (L, 3)
        rms_rows = np.zeros((L, 3, size))
        for leg in range(L):
            for j in range(3):
                slope = _hinge_slope(rms[leg, j] - self.rms_deg, self.SOFT_DEG)
                col = (leg * 3 + j) * nj
                grad = (deg[leg, :, j] @ self.joint_basis) * to_deg / (T * max(rms[leg, j], 1e-12))
                rms_rows[leg, j, col : col + nj] = self.BOUND * slope * grad
        smooth = np.zeros((n, size))
        smooth[:, :n] = np.diag(self.SMOOTH * HARMONICS * to_deg * np.tile(self.joint_k2, L * 3))
        trunk = np.zeros((2 * nt, size))
        trunk[:, n : n + 2 * nt] = np.diag(self.TRUNK_SMOOTH * 1e3 * np.tile(self.trunk_k2, 2))
        return np.concatenate([prior, bound, rms_rows.reshape(L * 3, size), smooth, trunk])


def _trunk_harmonics(symmetric: bool) -> np.ndarray:
    """The waist's harmonics: a symmetric gait's waist repeats every step (even ones only)."""
    return np.arange(2 if symmetric else 1, TRUNK_HARMONICS + 1, 2 if symmetric else 1)


def _hinge(x: np.ndarray, soft: float) -> np.ndarray:
    """max(0, x) with its corner rounded over `soft`: (x + sqrt(x^2 + soft^2)) / 2."""
    return 0.5 * (x + np.sqrt(x * x + soft * soft))


def _hinge_slope(x: np.ndarray, soft: float) -> np.ndarray:
    return 0.5 * (1.0 + x / np.sqrt(x * x + soft * soft))


def _envelope(own: np.ndarray, events: Events) -> np.ndarray:
    """The swing clearance required, as a fraction of the target: 1 over mid-swing, rising from
    0 at toe-off and falling to 0 at the next heel strike."""
    lo, hi = events.mid_swing
    rise = (own - events.toe_off) / (lo - events.toe_off)
    fall = (1.0 - own) / (1.0 - hi)
    return np.clip(np.minimum(rise, fall), 0.0, 1.0)


def close_cycle(
    cycle: trajectory.GaitCycle,
    leg: Leg,
    events: Events | None = None,
    clearance: float = DEFAULT_CLEARANCE,
    max_change_deg: float = MAX_CHANGE_DEG,
) -> Closure:
    """The least change to `cycle` that closes it on `leg`.

    Args:
        cycle: the given cycle (the normative, or a user's); the change is measured from it.
        leg: the leg's geometry (`leg_of`).
        events: the contact events to aim at.
        clearance: m, the swing foot's lowest sphere above the floor over mid-swing.
        max_change_deg: the bound on any joint's change.

    Returns:
        The corrected cycle and how it meets the floor; `unmet` names what it could not reach.
    """
    events = events or Events()
    problem = _Problem(cycle, leg, events, clearance, max_change_deg)
    fit = optimize.least_squares(
        problem.residuals,
        problem.initial(),
        jac=problem.jacobian,
        method="lm",
        ftol=FTOL,
        max_nfev=MAX_EVALUATIONS,
    )
    joints, z, p, stride, _ = problem.unpack(fit.x)
    table = np.arange(TABLE_PHASES) / TABLE_PHASES
    basis = _basis(table, np.arange(1, HARMONICS + 1))
    given = _both_legs(cycle, table)
    change = np.einsum("tc,ljc->ltj", basis, joints)
    left = given[0] + change[0]
    right = None if cycle.symmetric else given[1] + change[1]
    corrected = trajectory.GaitCycle(phase=table, left=left, right=right)
    trunk_x, trunk_z = problem.waist(z, p, stride)
    fine = np.arange(MEASURE_SAMPLES) / MEASURE_SAMPLES
    # The change as it is played: both cycles' splines, between the table's rows too.
    played = _both_legs(corrected, fine) - _both_legs(cycle, fine)
    deg = np.degrees(np.abs(played[: problem.legs]))
    change_max = deg.max(axis=(0, 1))
    change_rms = np.sqrt((deg**2).mean(axis=1)).max(axis=0)
    trunk_harmonics = _trunk_harmonics(cycle.symmetric)
    fine_z = _basis(fine, trunk_harmonics) @ z
    at_strike = _basis_slope(np.zeros(1), trunk_harmonics)[0]
    waist_slope = np.array([stride + at_strike @ p, at_strike @ z])
    report = measure(corrected, leg, events)
    solved = measure(corrected, leg, events, trunk_z=fine_z)
    return Closure(
        cycle=corrected,
        change_max=change_max,
        change_rms=change_rms,
        events=events,
        report=report,
        solved=solved,
        trunk_z=trunk_z,
        trunk_x=trunk_x,
        unmet=_unmet(change_max, change_rms, report, solved, events, clearance, max_change_deg),
        waist_slope=waist_slope,
    )


# What `close_cycle` calls met: contact within these of exact (the residuals are least squares).
CONTACT_TOLERANCE = 1.0  # mm: slip, penetration, a heel above the floor at heel strike
CLEARANCE_TOLERANCE = 1.0  # mm under the target
PHASE_TOLERANCE = 0.02  # of the cycle, for the measured events


def _unmet(
    change_max, change_rms, report, solved, events, clearance, max_change_deg=MAX_CHANGE_DEG
) -> tuple[str, ...]:
    lines = []
    for name, m, rms in zip(("hip", "knee", "ankle"), change_max, change_rms, strict=True):
        if m > max_change_deg + 1e-6:
            lines.append(f"{name} changes by up to {m:.2f} deg (bound {max_change_deg:g})")
        if rms > MAX_RMS_DEG + 1e-6:
            lines.append(f"{name} changes by {rms:.2f} deg RMS (bound {MAX_RMS_DEG:g})")
    if report.heel_strike_gap > CONTACT_TOLERANCE:
        lines.append(f"the heel is {report.heel_strike_gap:.1f} mm above the floor at heel strike")
    if solved.penetration > CONTACT_TOLERANCE:
        lines.append(f"a sphere goes {solved.penetration:.1f} mm into the floor")
    if report.slip > CONTACT_TOLERANCE:
        lines.append(f"the feet slip {report.slip:.1f} mm against each other in double support")
    target = 1e3 * clearance
    if report.swing_clearance < target - CLEARANCE_TOLERANCE:
        lines.append(
            f"the swing foot clears the floor by {report.swing_clearance:.1f} mm in mid-swing "
            f"(target {target:.0f} mm)"
        )
    if abs(report.events[3] - events.toe_off) > PHASE_TOLERANCE:
        lines.append(f"toe-off at {report.events[3]:.3f} of the cycle (aimed {events.toe_off:g})")
    return tuple(lines)


def _cycle_key(cycle: trajectory.GaitCycle) -> tuple:
    right = None if cycle.right is None else cycle.right.tobytes()
    return (cycle.phase.tobytes(), cycle.left.tobytes(), right)


@functools.lru_cache(maxsize=64)
def _close_cached(key, leg, events, clearance):
    phase, left, right = key
    cycle = trajectory.GaitCycle(
        phase=np.frombuffer(phase),
        left=np.frombuffer(left).reshape(-1, 3),
        right=None if right is None else np.frombuffer(right).reshape(-1, 3),
    )
    return close_cycle(cycle, leg, events, clearance)


def closed(
    cycle: trajectory.GaitCycle,
    leg: Leg,
    events: Events | None = None,
    clearance: float = DEFAULT_CLEARANCE,
) -> Closure:
    """`close_cycle`, remembered per (cycle, leg, events, clearance): a cohort builds many
    tasks for few distinct legs (the leg depends on height and the exoskeleton, not mass)."""
    return _close_cached(_cycle_key(cycle), leg, events or Events(), float(clearance))
