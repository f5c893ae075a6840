"""Synthetic motion in the Human3.6M exponential-map format, so the kit runs without the data.

What it is. ``write_dataset(root)`` writes ``ROOT/S{n}/{action}_{sub}.txt`` (or
``.txt.gz``) for subjects 1 5 6 7 8 9 11 and sub-sequences 1, 2: one 99-d frame per line
at 50 Hz, 7 decimals, laid out exactly as the release (:mod:`data_tools.skeleton`).
Values 0-5 are per-frame root *increments* (first row zero; walking moves about 12-15 mm
per frame forward); the 45 :data:`~data_tools.skeleton.ALWAYS_ZERO_DIMS` are exactly 0; the
other 54 move in every recording, so normalisation statistics see the same 54 used dims
as on the real data. Knees and elbows are 1-DOF hinges that bend one way only (negative
first component, as in the release). The reader, the protocol and training run on it
unchanged.

What moves, and which coherence joint attention (Eq. 12-14) could find:

- ``walking``: a periodic gait. The hips flex in anti-phase; each knee bends in its
  leg's swing; **each arm swings with the opposite leg** (left arm forward with the
  right thigh); the trunk twists against the pelvis; the root moves forward, bobs twice
  per cycle and turns slowly. The arm-leg coupling is the spatial coherence the joint
  attention is meant to find: the left shoulder tells the model where the right hip is.
- ``eating``: seated, forearms on a table; at irregular times (every 2-5 s) one hand goes
  to the mouth and back. Shoulder, elbow and wrist of that side move together and
  the head nods: a coupling along one arm, with no period to exploit.
- ``sittingdown``: standing, then one smooth transition to sitting at a random time:
  hips and knees flex together while the trunk leans forward and back: a coupling of
  legs and spine through a single, non-repeating event.
- ``discussion``: standing gestures, smooth random keyframes (Catmull-Rom) for both
  arms and the head, and slow weight shifts: the least coupled action.

Subjects differ in style (gait frequency 0.8-1.1 Hz, speed, amplitudes, left/right
asymmetry, a small base-pose offset of every joint), drawn from ``(seed, subject)``, so
the test subject is not a copy of a training subject. Each recording adds its own phase,
tempo jitter, event times and small smooth noise from ``(seed, subject, action, sub)``:
the two sub-sequences of an action differ. Everything is deterministic; a longer
recording starts with the frames of a shorter one.
"""

from __future__ import annotations

import gzip
import os
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .errors import DataError
from .h36m import ACTIONS, SUBS
from .skeleton import ALWAYS_ZERO_DIMS, FRAME_DIM, N_JOINTS_32

SYNTH_ACTIONS = ("walking", "eating", "sittingdown", "discussion")
SYNTH_SUBJECTS = (1, 5, 6, 7, 8, 9, 11)
RATE_HZ = 50
DEFAULT_N_FRAMES = 500  # 10 s at 50 Hz: 250 frames at 25 Hz, > 166 for a protocol window

# --- the joints that move (32-skeleton indices) ---------------------------------------

HIPS = 0
R_HIP, R_KNEE, R_ANKLE, R_TOE = 1, 2, 3, 4
L_HIP, L_KNEE, L_ANKLE, L_TOE = 6, 7, 8, 9
SPINE, THORAX, NECK, HEAD = 11, 12, 13, 14
L_CLAVICLE, L_SHOULDER, L_ELBOW, L_WRIST = 16, 17, 18, 19
R_CLAVICLE, R_SHOULDER, R_ELBOW, R_WRIST = 24, 25, 26, 27
BALL_JOINTS = (R_HIP, R_ANKLE, L_HIP, L_ANKLE, SPINE, THORAX, NECK, HEAD,
               L_CLAVICLE, L_SHOULDER, L_WRIST, R_CLAVICLE, R_SHOULDER, R_WRIST)  # fmt: skip
HINGE_JOINTS = (R_KNEE, R_TOE, L_KNEE, L_TOE, L_ELBOW, R_ELBOW)  # first component only

# Signs of the skeleton, with the root at identity (x = left, y = up, z = forward; checked
# with forward_kinematics in the tests): a positive first hip component swings the thigh
# forward, a negative first component bends the trunk, neck or head forward and swings
# the hanging arm forward, and the hinges bend (shank backwards, hand forwards) for
# negative values, as in the release.
HIP_FLEX = +1.0
TRUNK_FLEX = -1.0
SHOULDER_FLEX = -1.0
KNEE_FLEX = -1.0
ELBOW_FLEX = -1.0

# Base pose (radians): everything 0 stands upright with the legs straight down and the
# arms straight up; the clavicles turn about z to point sideways and the upper arms turn
# on to hang down, slightly away from the body.
_CLAVICLE_Z = 1.6
_SHOULDER_Z = 1.3
_ELBOW_BASE = 0.25  # elbows never straighten fully
_KNEE_BASE = 0.06
_TOE_BASE = 0.2

# Seated pose (eating, the end of sittingdown): thighs about horizontal, shanks vertical.
_SEATED_HIP = 1.45
_SEATED_KNEE = 1.5


@dataclass(frozen=True)
class SubjectStyle:
    """How one synthetic subject moves, drawn from ``(seed, subject)``."""

    gait_hz: float  # gait cycles (two steps) per second
    speed_mm: float  # forward displacement per 50 Hz frame at gait_hz
    hip_amp: float  # hip flexion amplitude in walking (rad)
    knee_amp: float  # extra knee flexion in swing (rad)
    arm_amp: float  # shoulder flexion amplitude of the arm swing (rad)
    elbow_bias: float  # mean elbow flexion on top of the base (rad)
    asym: float  # right side scaled by (1 + asym), left by (1 - asym)
    lean: float  # forward lean of the spine (rad)
    tempo: float  # gesture and event speed factor
    offsets: np.ndarray  # [32, 3] base-pose offsets (ball joints only)


def _check_index(name: str, value) -> None:
    """Seeds, subjects and subs key the random streams: non-negative integers only."""
    if not isinstance(value, int | np.integer) or value < 0:
        raise DataError(f"synthetic {name} must be a non-negative integer, not {value!r}")


def subject_style(subject: int, seed: int = 0) -> SubjectStyle:
    """The style of ``subject`` under ``seed``; the same for every action and sub."""
    _check_index("seed", seed)
    _check_index("subject", subject)
    rng = np.random.default_rng([seed, 1, subject])  # stream 1: subject styles
    offsets = np.zeros((N_JOINTS_32, 3))
    offsets[list(BALL_JOINTS)] = rng.normal(0.0, 0.04, (len(BALL_JOINTS), 3))
    return SubjectStyle(
        gait_hz=float(rng.uniform(0.8, 1.1)),
        speed_mm=float(rng.uniform(12.0, 14.5)),
        hip_amp=float(rng.uniform(0.32, 0.45)),
        knee_amp=float(rng.uniform(0.55, 0.8)),
        arm_amp=float(rng.uniform(0.2, 0.38)),
        elbow_bias=float(rng.uniform(0.1, 0.4)),
        asym=float(rng.uniform(-0.08, 0.08)),
        lean=float(rng.uniform(0.0, 0.08)),
        tempo=float(rng.uniform(0.85, 1.15)),
        offsets=offsets,
    )


# --- smooth building blocks ------------------------------------------------------------


def _wobble(
    rng: np.random.Generator,
    t: np.ndarray,
    shape: tuple[int, ...],
    amp: float,
    f_lo: float = 0.1,
    f_hi: float = 1.0,
    n_terms: int = 3,
) -> np.ndarray:
    """Smooth noise: a sum of ``n_terms`` random sinusoids per value. [N] -> [N, *shape].

    The rms is about ``amp / sqrt(2)``; the parameters do not depend on ``len(t)``.
    """
    f = rng.uniform(f_lo, f_hi, (n_terms, *shape))
    phase = rng.uniform(0.0, 2 * np.pi, (n_terms, *shape))
    a = rng.uniform(0.5, 1.5, (n_terms, *shape)) * amp / np.sqrt(n_terms)
    tt = t.reshape(-1, *([1] * (len(shape) + 1)))  # [N, 1, ...]
    return (a * np.sin(2 * np.pi * f * tt + phase)).sum(1)


def _catmull_rom(keys: np.ndarray, t: np.ndarray, dt: float) -> np.ndarray:
    """Catmull-Rom spline through ``keys`` [K, D] placed at times ``(k - 1) dt``. -> [N, D].

    C1-smooth; needs ``K >= floor(t.max() / dt) + 4``.
    """
    i = np.floor(t / dt).astype(np.int64) + 1  # segment from key i to key i + 1
    u = (t / dt - (i - 1))[:, None]  # [N, 1] in [0, 1)
    p0, p1, p2, p3 = keys[i - 1], keys[i], keys[i + 1], keys[i + 2]  # [N, D] each
    return 0.5 * (
        2 * p1
        + (p2 - p0) * u
        + (2 * p0 - 5 * p1 + 4 * p2 - p3) * u**2
        + (3 * p1 - p0 - 3 * p2 + p3) * u**3
    )


def _random_keys(rng: np.random.Generator, t: np.ndarray, dt: float, lo, hi) -> np.ndarray:
    """Uniform keyframes in ``[lo, hi]`` (per column) every ``dt`` s, as a spline. -> [N, D].

    Rows are drawn in order, so a longer recording keeps the keys of a shorter one.
    """
    lo, hi = np.asarray(lo, dtype=np.float64), np.asarray(hi, dtype=np.float64)
    k = int(np.floor(t[-1] / dt)) + 4
    keys = lo + (hi - lo) * rng.random((k, lo.size))
    return _catmull_rom(keys, t, dt)


def _smootherstep(x: np.ndarray) -> np.ndarray:
    """0 before 0, 1 after 1, ``6x^5 - 15x^4 + 10x^3`` between (C2-smooth)."""
    x = np.clip(x, 0.0, 1.0)
    return x**3 * (x * (6 * x - 15) + 10)


def _bump(x: np.ndarray, power: int = 2) -> np.ndarray:
    """A smooth periodic bump, 1 at ``x = 0``, 0 at ``x = pi``: ``((1 + cos x) / 2)^p``."""
    return ((1 + np.cos(x)) / 2) ** power


def _increments(path: np.ndarray) -> np.ndarray:
    """Per-frame increments of an absolute path [N, 3], first row zero (as the data)."""
    return np.diff(path, axis=0, prepend=path[:1])


# --- poses -----------------------------------------------------------------------------


def _standing(style: SubjectStyle, n: int) -> np.ndarray:
    """The subject's base pose, repeated: relative rotations [N, 32, 3]."""
    pose = style.offsets.copy()  # [32, 3]
    pose[L_CLAVICLE, 2] += _CLAVICLE_Z
    pose[R_CLAVICLE, 2] -= _CLAVICLE_Z
    pose[L_SHOULDER, 2] += _SHOULDER_Z
    pose[R_SHOULDER, 2] -= _SHOULDER_Z
    pose[[L_ELBOW, R_ELBOW], 0] = ELBOW_FLEX * (_ELBOW_BASE + style.elbow_bias)
    pose[[L_KNEE, R_KNEE], 0] = KNEE_FLEX * _KNEE_BASE
    pose[[L_TOE, R_TOE], 0] = _TOE_BASE
    pose[SPINE, 0] += TRUNK_FLEX * style.lean
    return np.repeat(pose[None], n, axis=0)


def _sit(A: np.ndarray, u: np.ndarray, u_knee: np.ndarray | None = None) -> None:
    """Blend the legs of ``A`` towards the seated pose by ``u`` [N] in [0, 1] (in place)."""
    u_knee = u if u_knee is None else u_knee
    for hip, knee in ((R_HIP, R_KNEE), (L_HIP, L_KNEE)):
        A[:, hip, 0] += HIP_FLEX * _SEATED_HIP * u
        A[:, knee, 0] += KNEE_FLEX * _SEATED_KNEE * u_knee


@dataclass
class _Motion:
    """One recording before assembly: rotations [N, 32, 3] and root paths [N, 3].

    ``position`` is the root's path in mm in the body frame (x left, y up, z forward);
    ``orientation`` small absolute root angles (pitch, yaw, roll) about x, y, z. Their
    frame-to-frame increments become values 0-5.
    """

    A: np.ndarray
    position: np.ndarray
    orientation: np.ndarray


def _walking(style: SubjectStyle, rng: np.random.Generator, t: np.ndarray) -> _Motion:
    """A periodic gait: the left arm swings forward with the right thigh and vice versa."""
    n = len(t)
    f = style.gait_hz * rng.uniform(0.97, 1.03)
    # phase phi [N]: the right thigh is forward when sin(phi) > 0
    phi = 2 * np.pi * f * t + rng.uniform(0, 2 * np.pi) + _wobble(rng, t, (), 0.3, 0.05, 0.2)
    s, c = np.sin(phi), np.cos(phi)
    a_r, a_l = 1 + style.asym, 1 - style.asym
    A = _standing(style, n)
    # legs, right leads at sin(phi) = 1; the left leg is the same gait half a cycle later
    for side, hip, knee, ankle, toe, a in (
        (+1, R_HIP, R_KNEE, R_ANKLE, R_TOE, a_r),
        (-1, L_HIP, L_KNEE, L_ANKLE, L_TOE, a_l),
    ):
        ph = phi if side > 0 else phi + np.pi
        A[:, hip, 0] += HIP_FLEX * (0.1 + style.hip_amp * a * np.sin(ph))
        A[:, hip, 1] += side * 0.06 * np.sin(ph + 0.3)  # internal rotation
        A[:, hip, 2] += side * 0.04 * np.cos(ph)  # abduction in stance
        # knee: a large bend early in swing (hip flexing), a small one after heel strike
        swing = _bump(ph + np.pi / 4, 2)
        loading = _bump(ph - np.pi / 2 - 0.6, 4)
        A[:, knee, 0] += KNEE_FLEX * (style.knee_amp * a * swing + 0.1 * loading)
        A[:, ankle, 0] += 0.15 * np.sin(ph - 0.5)
        A[:, ankle, 1] += side * 0.04 * np.sin(ph)
        A[:, ankle, 2] += side * 0.03 * np.cos(ph)
        A[:, toe, 0] += 0.15 * _bump(ph + np.pi / 2, 4)  # toe bends at push-off
    # trunk twists against the pelvis; lateral bend twice per cycle
    A[:, SPINE, 0] += 0.02 * np.cos(2 * phi)
    A[:, SPINE, 1] += -0.05 * s
    A[:, SPINE, 2] += 0.03 * np.sin(2 * phi)
    A[:, THORAX, 1] += -0.04 * s
    A[:, THORAX, 2] += 0.02 * np.sin(2 * phi)
    A[:, NECK, 1] += 0.03 * s  # the head stays on course
    A[:, HEAD, 1] += 0.03 * s
    A[:, HEAD, 0] += 0.02 * np.cos(2 * phi)
    # arms: left shoulder flexes with the right hip (sin phi), right with the left hip
    for side, clav, shoulder, elbow, wrist, a in (
        (+1, L_CLAVICLE, L_SHOULDER, L_ELBOW, L_WRIST, a_l),
        (-1, R_CLAVICLE, R_SHOULDER, R_ELBOW, R_WRIST, a_r),
    ):
        swing = side * s  # +1 when this arm is forward
        A[:, clav, 0] += 0.03 * swing
        A[:, clav, 1] += 0.02 * np.cos(2 * phi)
        A[:, shoulder, 0] += SHOULDER_FLEX * style.arm_amp * a * swing
        A[:, shoulder, 1] += 0.05 * side * c
        A[:, shoulder, 2] += side * 0.02 * np.cos(2 * phi)
        A[:, elbow, 0] += ELBOW_FLEX * 0.15 * (1 + swing) / 2  # bends more in front
        A[:, wrist, 0] += 0.1 * side * np.sin(phi - 0.4)  # lags the swing
    # root: forward with a speed ripple, bob twice per cycle, sway once; slow turning
    v = style.speed_mm * f / style.gait_hz  # mm per frame
    step = v * (1 + 0.08 * np.cos(2 * phi))
    position = np.stack([15.0 * s, 12.0 * np.cos(2 * phi), np.cumsum(step)], -1)
    turn = np.cumsum(_wobble(rng, t, (), 0.006, 0.02, 0.1))  # heading drift (rad)
    orientation = np.stack([0.02 * np.cos(2 * phi), 0.05 * s + turn, 0.03 * s], -1)
    return _Motion(A, position, orientation)


def _idle(rng: np.random.Generator, t: np.ndarray, amp_mm: float, amp_rad: float):
    """Slow sway of a standing or sitting root: (position, orientation) [N, 3] each."""
    position = _wobble(rng, t, (3,), amp_mm, 0.1, 0.5)
    orientation = _wobble(rng, t, (3,), amp_rad, 0.1, 0.5)
    return position, orientation


def _eating(style: SubjectStyle, rng: np.random.Generator, t: np.ndarray) -> _Motion:
    """Seated; at irregular times one hand goes to the mouth and back."""
    n = len(t)
    A = _standing(style, n)
    _sit(A, np.ones(n))
    A[:, SPINE, 0] += TRUNK_FLEX * 0.1
    # resting: forearms forward on the table
    for shoulder, elbow in ((L_SHOULDER, L_ELBOW), (R_SHOULDER, R_ELBOW)):
        A[:, shoulder, 0] += SHOULDER_FLEX * 0.35
        A[:, elbow, 0] += ELBOW_FLEX * 0.6
    # bites: each event draws (gap, duration, side) in order, so longer recordings only
    # append events
    events = np.random.default_rng(rng.integers(2**63))
    reach = {+1: np.zeros(n), -1: np.zeros(n)}  # side -> envelope [N] in [0, 1]
    start = events.uniform(0.3, 2.5)
    while start < t[-1]:
        duration = events.uniform(1.0, 1.8) / style.tempo
        side = -1 if events.random() < 0.7 else +1  # mostly the right hand
        height = events.uniform(0.8, 1.0)
        x = np.clip((t - start) / duration, 0.0, 1.0)
        reach[side] = np.maximum(reach[side], height * np.sin(np.pi * x) ** 2)
        start += duration + events.uniform(0.8, 3.0) / style.tempo
    for side, shoulder, elbow, wrist in (
        (+1, L_SHOULDER, L_ELBOW, L_WRIST),
        (-1, R_SHOULDER, R_ELBOW, R_WRIST),
    ):
        e = reach[side]  # the hand at the mouth when e = 1
        A[:, shoulder, 0] += SHOULDER_FLEX * 0.85 * e
        A[:, shoulder, 1] += side * 0.25 * e
        A[:, shoulder, 2] += side * 0.1 * e
        A[:, elbow, 0] += ELBOW_FLEX * 1.2 * e
        A[:, wrist, 0] += 0.3 * e
        A[:, wrist, 2] += side * 0.2 * e
    e = np.maximum(reach[+1], reach[-1])
    A[:, HEAD, 0] += TRUNK_FLEX * 0.12 * e  # nod towards the hand
    A[:, NECK, 0] += TRUNK_FLEX * 0.05 * e
    A[:, SPINE, 0] += TRUNK_FLEX * 0.05 * e
    position, orientation = _idle(rng, t, 3.0, 0.05)
    return _Motion(A, position, orientation)


def _sittingdown(style: SubjectStyle, rng: np.random.Generator, t: np.ndarray) -> _Motion:
    """Standing, then one transition to sitting: hips and knees flex, the trunk leans."""
    n = len(t)
    A = _standing(style, n)
    t0 = rng.uniform(2.0, 4.0)
    duration = rng.uniform(1.4, 2.2) / style.tempo
    x = (t - t0) / duration
    u = _smootherstep(x)  # 0 standing -> 1 seated
    lean = np.sin(np.pi * np.clip(x, 0.0, 1.0)) ** 2  # forward and back up
    _sit(A, u, _smootherstep(x + 0.1))  # the knees lead a little
    # weight shift from foot to foot while standing, fading out when seated
    shift = _wobble(rng, t, (), 0.05, 0.1, 0.3) * (1 - u)
    A[:, R_HIP, 2] += shift
    A[:, L_HIP, 2] -= shift
    A[:, [R_ANKLE, L_ANKLE], 0] += 0.2 * lean[:, None]  # shanks tip forward
    A[:, SPINE, 0] += TRUNK_FLEX * 0.35 * lean
    A[:, THORAX, 0] += TRUNK_FLEX * 0.15 * lean
    A[:, HEAD, 0] += -TRUNK_FLEX * 0.2 * lean  # keep looking ahead
    for shoulder, elbow in ((L_SHOULDER, L_ELBOW), (R_SHOULDER, R_ELBOW)):
        A[:, shoulder, 0] += SHOULDER_FLEX * (0.4 * lean + 0.3 * u)  # reach, then hands
        A[:, elbow, 0] += ELBOW_FLEX * (0.2 * lean + 0.6 * u)  # on the thighs
    position, orientation = _idle(rng, t, 4.0, 0.05)
    position += np.stack([0 * u, -430.0 * u, -150.0 * u], -1)  # down and back
    orientation[:, 0] += 0.25 * lean  # the pelvis tips forward
    return _Motion(A, position, orientation)


def _discussion(style: SubjectStyle, rng: np.random.Generator, t: np.ndarray) -> _Motion:
    """Standing; arm and head gestures through smooth random keyframes."""
    n = len(t)
    A = _standing(style, n)
    dt = rng.uniform(0.5, 0.9) / style.tempo  # seconds between keyframes
    other = rng.uniform(0.3, 0.8)  # activity of the left arm; the right one leads
    arms = {}
    for side in (+1, -1):
        # shoulder flexion, rotation, abduction; elbow flexion; wrist x, y, z
        lo, hi = [0.0, -0.2, -0.1, 0.0, -0.3, -0.3, -0.3], [0.8, 0.2, 0.15, 1.3, 0.3, 0.3, 0.3]
        g = np.random.default_rng(rng.integers(2**63))
        arms[side] = _random_keys(g, t, dt, lo, hi) * (1.0 if side < 0 else other)
    for side, shoulder, elbow, wrist in (
        (+1, L_SHOULDER, L_ELBOW, L_WRIST),
        (-1, R_SHOULDER, R_ELBOW, R_WRIST),
    ):
        k = arms[side]  # [N, 7]
        A[:, shoulder, 0] += SHOULDER_FLEX * k[:, 0]
        A[:, shoulder, 1] += side * k[:, 1]
        A[:, shoulder, 2] += side * k[:, 2]
        A[:, elbow, 0] += ELBOW_FLEX * np.abs(k[:, 3])  # overshoot below 0 bends, too
        A[:, wrist] += k[:, 4:7]
    g = np.random.default_rng(rng.integers(2**63))
    head = _random_keys(g, t, 1.5 * dt, [-0.1, -0.35, -0.1], [0.1, 0.35, 0.1])  # [N, 3]
    A[:, NECK] += 0.4 * head
    A[:, HEAD] += 0.6 * head
    shift = _wobble(rng, t, (), 0.06, 0.05, 0.25)  # weight from foot to foot
    A[:, R_HIP, 2] += shift
    A[:, L_HIP, 2] -= shift
    A[:, SPINE, 2] += -0.5 * shift
    position, orientation = _idle(rng, t, 8.0, 0.08)
    return _Motion(A, position, orientation)


_GENERATORS: dict[str, Callable[[SubjectStyle, np.random.Generator, np.ndarray], _Motion]] = {
    "walking": _walking,
    "eating": _eating,
    "sittingdown": _sittingdown,
    "discussion": _discussion,
}
assert set(_GENERATORS) == set(SYNTH_ACTIONS)

_ZERO = np.zeros(FRAME_DIM, dtype=bool)
_ZERO[list(ALWAYS_ZERO_DIMS)] = True


def _assemble(m: _Motion) -> np.ndarray:
    """Values 0-2 and 3-5 from the root paths' increments, then the relative rotations."""
    frames = np.concatenate([_increments(m.position), m.A.reshape(len(m.A), -1)], -1)
    frames[:, 3:6] = _increments(m.orientation)  # small angles: the increment's axis-angle
    frames[:, _ZERO] = 0.0
    return frames


def generate_recording(
    action: str, subject: int, sub: int, seed: int = 0, n_frames: int = DEFAULT_N_FRAMES
) -> np.ndarray:
    """One synthetic recording: 50 Hz frames [n_frames, 99] (float64, 7 decimals).

    Deterministic in its arguments; ``n_frames`` only cuts (a longer recording starts
    with the frames of a shorter one).
    """
    if action not in _GENERATORS:
        raise DataError(f"no synthetic motion for action {action!r}; choose from {SYNTH_ACTIONS}")
    if int(n_frames) < 1:
        raise DataError(f"n_frames must be at least 1, not {n_frames}")
    _check_index("sub", sub)
    style = subject_style(subject, seed)
    rng = np.random.default_rng([seed, 2, subject, ACTIONS.index(action), sub])  # stream 2
    t = np.arange(int(n_frames)) / RATE_HZ  # [N] seconds
    motion = _GENERATORS[action](style, rng, t)
    # a little life in every joint, different in every recording
    motion.A[:, BALL_JOINTS] += _wobble(rng, t, (len(BALL_JOINTS), 3), 0.015, 0.1, 1.0)
    motion.A[:, [R_TOE, L_TOE], 0] += _wobble(rng, t, (2,), 0.02, 0.1, 1.0)
    # hinges: |wobble| <= 2.6 amp stays below the base bend, so they never straighten
    motion.A[:, [R_KNEE, L_KNEE], 0] += KNEE_FLEX * _wobble(rng, t, (2,), 0.015, 0.1, 0.8)
    motion.A[:, [L_ELBOW, R_ELBOW], 0] += ELBOW_FLEX * _wobble(rng, t, (2,), 0.03, 0.1, 0.8)
    frames = _assemble(motion)
    # exactly what the file holds; "+ 0.0" turns -0.0 into 0.0
    return np.round(frames, 7) + 0.0


def generate(
    seed: int = 0,
    subjects: Iterable[int] = SYNTH_SUBJECTS,
    actions: Iterable[str] = SYNTH_ACTIONS,
    n_frames: int = DEFAULT_N_FRAMES,
) -> dict[tuple[int, str, int], np.ndarray]:
    """Every recording ``(subject, action, sub) -> [n_frames, 99]``, subs 1 and 2."""
    return {
        (s, a, k): generate_recording(a, s, k, seed, n_frames)
        for s in subjects
        for a in actions
        for k in SUBS
    }


def format_frames(frames: np.ndarray) -> bytes:
    """The text of a recording file: 7 decimals, comma-separated, one frame per line."""
    row = ",".join(["%.7f"] * frames.shape[1])
    return ("\n".join(row % tuple(r) for r in frames.tolist()) + "\n").encode()


def write_dataset(
    root: str | os.PathLike,
    seed: int = 0,
    subjects: Iterable[int] = SYNTH_SUBJECTS,
    actions: Iterable[str] = SYNTH_ACTIONS,
    n_frames: int = DEFAULT_N_FRAMES,
    compress: bool = False,
) -> Path:
    """Write ``ROOT/S{n}/{action}_{sub}.txt`` (``.txt.gz`` with ``compress``); returns ROOT.

    A recording already there is never overwritten nor deleted: the same bytes are left as
    they are, and any other recording (real data, or synthetic motion of another seed or
    form) is an error naming it. Compressed files carry no name or time stamp: the same
    arguments give the same bytes.
    """
    root = Path(root).expanduser()
    recordings = generate(seed, subjects, actions, n_frames)
    texts = {key: format_frames(frames) for key, frames in recordings.items()}
    blocking = []
    for (s, a, k), text in texts.items():
        txt = root / f"S{s}" / f"{a}_{k}.txt"
        gz = txt.with_name(txt.name + ".gz")
        path, other = (gz, txt) if compress else (txt, gz)
        if other.exists() or (path.exists() and _read_plain(path) != text):
            blocking.append(str((other if other.exists() else path).relative_to(root)))
    if blocking:
        raise DataError(
            f"{root} holds recordings that synthetic motion would overwrite or shadow "
            f"({', '.join(blocking[:3])}{', ...' if len(blocking) > 3 else ''}; "
            f"{len(blocking)} in all); choose an empty folder"
        )
    for s, a, k in recordings:
        folder = root / f"S{s}"
        try:
            folder.mkdir(parents=True, exist_ok=True)
            txt = folder / f"{a}_{k}.txt"
            gz = txt.with_name(txt.name + ".gz")
            path = gz if compress else txt
            if path.exists():  # the same recording already (checked above)
                continue
            text = texts[(s, a, k)]
            # level 3: most of level 9's gain at a tenth of its time
            _write_whole(path, gzip.compress(text, 3, mtime=0) if compress else text)
        except OSError as e:
            raise DataError(f"{folder}: cannot write synthetic data ({e})") from None
    return root


def _read_plain(path: Path) -> bytes | None:
    """A recording's text (decompressed), or None when it cannot be read."""
    try:
        data = path.read_bytes()
        return gzip.decompress(data) if path.suffix == ".gz" else data
    except (OSError, gzip.BadGzipFile, EOFError):
        return None


def _write_whole(path: Path, data: bytes) -> None:
    """Write through a temporary file and a rename: a full disk or a kill never leaves a
    recording cut short, which the reader would report as a malformed line."""
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        tmp.write_bytes(data)
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)
