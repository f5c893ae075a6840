"""Tests of the synthetic motion: format, determinism, the gait's arm-leg coupling, an
upright skeleton, and that the reader and the protocol run on a written dataset."""

from __future__ import annotations

import re

import numpy as np
import pytest

from data_tools import protocol
from data_tools import synthetic as sy
from data_tools.errors import DataError
from data_tools.h36m import SUBS, H36MDataset
from data_tools.kinematics import forward_kinematics
from data_tools.normalization import compute_stats
from data_tools.skeleton import ALWAYS_ZERO_DIMS, FRAME_DIM

ZERO = np.zeros(FRAME_DIM, dtype=bool)
ZERO[list(ALWAYS_ZERO_DIMS)] = True
VARYING = np.flatnonzero(~ZERO)  # the 54 dims that move in the release

# frame columns of the first component of a joint (32-skeleton index j): 3 + 3 j
R_HIP_FLEX, L_HIP_FLEX = 6, 21
R_KNEE, L_KNEE, L_ELBOW, R_ELBOW = 9, 24, 57, 81
L_SHOULDER_FLEX, R_SHOULDER_FLEX, SPINE_FLEX = 54, 78, 36
# joints (32-skeleton) for forward kinematics
HIPS, R_KNEE_J, R_ANKLE_J, L_ANKLE_J, HEAD_SITE = 0, 2, 3, 8, 15
L_SHOULDER_J, L_ELBOW_J, L_HAND_J = 17, 18, 19
R_SHOULDER_J, R_ELBOW_J, R_HAND_J = 25, 26, 27


@pytest.fixture(scope="module")
def recordings():
    return sy.generate()


@pytest.fixture(scope="module")
def written(tmp_path_factory):
    return sy.write_dataset(tmp_path_factory.mktemp("synth"))


def by_action(recordings, action):
    return [x for (_, a, _), x in recordings.items() if a == action]


def corr(a, b):
    return float(np.corrcoef(a, b)[0, 1])


# --- determinism -----------------------------------------------------------------------


def test_same_arguments_give_identical_arrays():
    for action in sy.SYNTH_ACTIONS:
        a = sy.generate_recording(action, 5, 1, seed=3)
        b = sy.generate_recording(action, 5, 1, seed=3)
        assert np.array_equal(a, b)


def test_seed_subject_and_sub_each_change_the_motion():
    base = sy.generate_recording("walking", 5, 1, seed=0)
    for other in (
        sy.generate_recording("walking", 5, 1, seed=1),
        sy.generate_recording("walking", 6, 1, seed=0),
        sy.generate_recording("walking", 5, 2, seed=0),
    ):
        # not a rounding difference: joint angles differ by hundredths of a radian
        assert np.abs(other[:, 6:] - base[:, 6:]).mean() > 0.01


def test_generate_is_generate_recording_for_every_key():
    got = sy.generate(seed=2, subjects=(1, 11), actions=("eating", "walking"), n_frames=50)
    assert set(got) == {(s, a, k) for s in (1, 11) for a in ("eating", "walking") for k in SUBS}
    for (s, a, k), x in got.items():
        assert np.array_equal(x, sy.generate_recording(a, s, k, seed=2, n_frames=50))


def test_a_longer_recording_starts_with_a_shorter_one():
    for action in sy.SYNTH_ACTIONS:
        long = sy.generate_recording(action, 9, 2, seed=4, n_frames=900)
        short = sy.generate_recording(action, 9, 2, seed=4, n_frames=350)
        assert np.array_equal(long[:350], short)


def test_subject_styles_are_seeded_and_varied():
    styles = [sy.subject_style(s, seed=0) for s in sy.SYNTH_SUBJECTS]
    hz = np.array([st.gait_hz for st in styles])
    assert ((hz >= 0.8) & (hz <= 1.1)).all()
    assert hz.max() - hz.min() > 0.05  # subjects walk at different paces
    again = sy.subject_style(5, 0)
    assert again.gait_hz == styles[1].gait_hz
    assert np.array_equal(again.offsets, styles[1].offsets)
    assert sy.subject_style(5, 1).gait_hz != again.gait_hz


def test_walking_cadence_is_the_subjects_gait_frequency():
    # 60 s of walking: the spectral peak of right hip flexion lies at the subject's gait
    # frequency (within the +-3 % per-recording tempo jitter and one FFT bin)
    for subject in (1, 7, 11):
        x = sy.generate_recording("walking", subject, 1, n_frames=3000)
        hip = x[:, R_HIP_FLEX] - x[:, R_HIP_FLEX].mean()
        freqs = np.fft.rfftfreq(len(hip), 1 / sy.RATE_HZ)
        peak = freqs[np.argmax(np.abs(np.fft.rfft(hip)))]
        hz = sy.subject_style(subject).gait_hz
        assert abs(peak - hz) <= 0.03 * hz + freqs[1]


# --- format ----------------------------------------------------------------------------


def test_shape_dtype_and_always_zero_dims(recordings):
    assert len(recordings) == len(sy.SYNTH_SUBJECTS) * len(sy.SYNTH_ACTIONS) * len(SUBS)
    for x in recordings.values():
        assert x.shape == (sy.DEFAULT_N_FRAMES, FRAME_DIM) and x.dtype == np.float64
        assert (x[:, ZERO] == 0.0).all()
        assert np.array_equal(x, np.round(x, 7))  # what a 7-decimal file holds


def test_exactly_the_54_release_dims_vary_in_every_recording(recordings):
    for key, x in recordings.items():
        moving = np.flatnonzero(x.std(0) > protocol.KEEP_STD)
        assert np.array_equal(moving, VARYING), key


def test_normalisation_sees_the_54_used_dims(written):
    stats = compute_stats(H36MDataset(written, use_cache=False), (1, 6, 7, 8, 9))
    assert np.array_equal(stats.ignored, ZERO)


def test_root_values_are_increments(recordings):
    for (_, action, _), x in recordings.items():
        assert (x[0, :6] == 0.0).all()
        step = np.linalg.norm(x[1:, :3], axis=1)  # mm per 50 Hz frame
        turn = np.linalg.norm(x[1:, 3:6], axis=1)  # rad per frame
        if action == "walking":
            assert 10.0 < step.mean() < 16.0 and (x[1:, 2] > 5.0).all()  # forward, z
        else:
            assert step.mean() < 3.0
        assert turn.mean() < 0.02 and turn.max() < 0.05


def test_every_recording_is_smooth(recordings):
    for key, x in recordings.items():
        angles = x[:, 6:]
        assert np.abs(np.diff(angles, axis=0)).max() < 0.1, key  # rad per 50 Hz frame
        assert np.abs(np.diff(angles, 2, axis=0)).max() < 0.03, key
        # the increments themselves change slowly (after the zero first row)
        assert np.abs(np.diff(x[1:, :3], axis=0)).max() < 2.0, key
        assert np.abs(np.diff(x[1:, 3:6], axis=0)).max() < 0.005, key


def test_the_two_sub_sequences_differ(recordings):
    for s in sy.SYNTH_SUBJECTS:
        for a in sy.SYNTH_ACTIONS:
            diff = np.abs(recordings[(s, a, 1)][:, 6:] - recordings[(s, a, 2)][:, 6:])
            assert diff.mean() > 0.005, (s, a)


# --- angles and the skeleton -----------------------------------------------------------


def test_hinges_bend_one_way_and_angles_stay_human(recordings):
    X = np.concatenate(list(recordings.values()))
    assert (X[:, [R_KNEE, L_KNEE, L_ELBOW, R_ELBOW]] < 0).all()
    assert np.abs(X[:, 6:]).max() < 2.5  # well below pi
    hips = X[:, [R_HIP_FLEX, L_HIP_FLEX]]
    assert hips.min() > -0.6 and hips.max() < 1.7  # extension to seated flexion
    assert X[:, [R_KNEE, L_KNEE]].min() > -2.0  # knees bend less than 115 degrees
    assert X[:, [L_ELBOW, R_ELBOW]].min() > -2.45


def test_the_sign_constants_mean_what_they_say():
    """Forward kinematics of single frames: flexion moves the distal end forward (+z)."""
    rest = sy.generate_recording("sittingdown", 5, 1, n_frames=1)[0]  # standing, arms down

    def moved(col, delta, joint, parent):
        f = rest.copy()
        p0 = forward_kinematics(f)
        f[col] += delta
        p1 = forward_kinematics(f)
        return (p1[joint] - p1[parent])[2] - (p0[joint] - p0[parent])[2]  # forward, mm

    assert moved(R_HIP_FLEX, sy.HIP_FLEX * 0.3, R_KNEE_J, HIPS) > 50
    assert moved(R_KNEE, sy.KNEE_FLEX * 0.5, R_ANKLE_J, R_KNEE_J) < -50  # shank back
    assert moved(L_SHOULDER_FLEX, sy.SHOULDER_FLEX * 0.3, L_ELBOW_J, L_SHOULDER_J) > 50
    assert moved(R_SHOULDER_FLEX, sy.SHOULDER_FLEX * 0.3, R_ELBOW_J, R_SHOULDER_J) > 50
    assert moved(L_ELBOW, sy.ELBOW_FLEX * 0.5, L_HAND_J, L_ELBOW_J) > 50  # hand forward
    assert moved(R_ELBOW, sy.ELBOW_FLEX * 0.5, R_HAND_J, R_ELBOW_J) > 50
    assert moved(SPINE_FLEX, sy.TRUNK_FLEX * 0.3, HEAD_SITE, HIPS) > 50  # spine leans forward


def test_the_skeleton_stands_upright(recordings):
    for action in sy.SYNTH_ACTIONS:
        p = forward_kinematics(np.concatenate(by_action(recordings, action)))  # [N, 32, 3]
        y = p[..., 1]  # up
        assert (y[:, HEAD_SITE] > y[:, HIPS] + 500).all(), action
        assert (y[:, [R_ANKLE_J, L_ANKLE_J]] < y[:, [HIPS]] - 300).all(), action
        assert (y[:, [L_SHOULDER_J, R_SHOULDER_J]] < y[:, [HEAD_SITE]]).all(), action
        below = y[:, [L_HAND_J, R_HAND_J]] < y[:, [L_SHOULDER_J, R_SHOULDER_J]]
        assert below.mean() > (0.999 if action != "eating" else 0.75), action


def test_walking_arms_swing_with_the_opposite_leg(recordings):
    """Natural gait: left shoulder flexion follows the right hip, not the left one."""
    for x in by_action(recordings, "walking"):
        l_arm = sy.SHOULDER_FLEX * x[:, L_SHOULDER_FLEX]  # flexion, positive forward
        r_arm = sy.SHOULDER_FLEX * x[:, R_SHOULDER_FLEX]
        r_hip, l_hip = sy.HIP_FLEX * x[:, R_HIP_FLEX], sy.HIP_FLEX * x[:, L_HIP_FLEX]
        assert corr(l_arm, r_hip) > 0.8 and corr(l_arm, l_hip) < -0.8
        assert corr(r_arm, l_hip) > 0.8 and corr(r_arm, r_hip) < -0.8
        # the same in space, free of sign conventions: hand forward with the other foot
        z = forward_kinematics(x)[..., 2]  # forward
        assert corr(z[:, L_HAND_J], z[:, R_ANKLE_J]) > 0.5
        assert corr(z[:, L_HAND_J], z[:, L_ANKLE_J]) < -0.5
        assert corr(z[:, R_HAND_J], z[:, L_ANKLE_J]) > 0.5


# --- files, reader, protocol -----------------------------------------------------------


def test_written_files_read_back_as_generated(written, recordings):
    ds = H36MDataset(written, use_cache=False)
    assert ds.subjects == list(sy.SYNTH_SUBJECTS)
    assert set(ds.actions()) == set(sy.SYNTH_ACTIONS)
    for (s, a, k), x in recordings.items():
        path = written / f"S{s}" / f"{a}_{k}.txt"
        assert ds.path(s, a, k) == path
        assert np.abs(ds.read(s, a, k).frames - x).max() <= 1e-7
    first = (written / "S5" / "walking_1.txt").read_text().splitlines()[0]
    assert re.fullmatch(r"(-?\d+\.\d{7},){98}-?\d+\.\d{7}", first)


def test_compressed_files_read_back_and_are_reproducible(tmp_path):
    kw = dict(seed=7, subjects=(5, 8), actions=("walking", "sittingdown"), n_frames=120)
    root = sy.write_dataset(tmp_path / "a", compress=True, **kw)
    again = sy.write_dataset(tmp_path / "b", compress=True, **kw)
    ds = H36MDataset(root, use_cache=False)
    for (s, a, k), x in sy.generate(**kw).items():
        path = root / f"S{s}" / f"{a}_{k}.txt.gz"
        assert ds.path(s, a, k) == path
        assert np.abs(ds.read(s, a, k).frames - x).max() <= 1e-7
        assert path.read_bytes() == (again / f"S{s}" / f"{a}_{k}.txt.gz").read_bytes()


@pytest.mark.parametrize("second", [{"seed": 1}, {"seed": 0, "compress": True}],
                         ids=["another seed", "the other form"])  # fmt: skip
def test_writing_over_recordings_is_refused_and_touches_nothing(tmp_path, second):
    """Nothing of the user's lost: a recording the write would overwrite, or shadow in
    the other form, is named, and every file stays as it was."""
    kw = dict(subjects=(1,), actions=("eating",), n_frames=20)
    sy.write_dataset(tmp_path, seed=0, **kw)
    before = {p.name: p.read_bytes() for p in (tmp_path / "S1").iterdir()}
    with pytest.raises(DataError, match=r"would overwrite or shadow \(S1/eating_1.txt"):
        sy.write_dataset(tmp_path, **{**kw, **second})
    assert {p.name: p.read_bytes() for p in (tmp_path / "S1").iterdir()} == before


def test_writing_the_same_recordings_again_changes_nothing(tmp_path):
    kw = dict(subjects=(1,), actions=("eating",), n_frames=20, compress=True)
    sy.write_dataset(tmp_path, seed=0, **kw)
    before = {p.name: p.read_bytes() for p in (tmp_path / "S1").iterdir()}
    sy.write_dataset(tmp_path, seed=0, **kw)
    assert {p.name: p.read_bytes() for p in (tmp_path / "S1").iterdir()} == before


def test_protocol_scores_every_action_with_zero_velocity(written):
    assert -(-sy.DEFAULT_N_FRAMES // 2) >= 200  # 25 Hz frames, > 166 for a window
    windows = protocol.load_windows(H36MDataset(written, use_cache=False), 5, sy.SYNTH_ACTIONS)
    assert windows.unscored == {} and set(windows.actions) == set(sy.SYNTH_ACTIONS)
    results = protocol.score(protocol.zero_velocity, windows)
    for metric, r in results.items():
        for action, row in r.actions.items():
            assert all(np.isfinite(v) and v > 0 for v in row.values()), (metric, action)
        walk = r.actions["walking"]
        assert walk[80] < walk[160] < walk[320] < walk[400], metric


def test_too_short_recordings_are_unscored(tmp_path):
    # 332 lines = 166 frames at 25 Hz: one short of a protocol window
    sy.write_dataset(tmp_path, subjects=(5,), actions=("walking",), n_frames=332)
    windows = protocol.load_windows(H36MDataset(tmp_path, use_cache=False), 5, ("walking",))
    assert "walking" in windows.unscored and windows.actions == {}


def test_bad_arguments_raise_data_error(tmp_path):
    with pytest.raises(DataError, match="'smoking'"):
        sy.generate_recording("smoking", 5, 1)
    with pytest.raises(DataError, match="seed"):
        sy.generate_recording("walking", 5, 1, seed=-1)
    with pytest.raises(DataError, match="subject"):
        sy.generate_recording("walking", -5, 1)
    with pytest.raises(DataError, match="n_frames"):
        sy.generate_recording("walking", 5, 1, n_frames=0)
    (tmp_path / "S1").write_text("")  # a file where the folder should go
    with pytest.raises(DataError, match="S1.*cannot write"):
        sy.write_dataset(tmp_path, subjects=(1,), actions=("walking",), n_frames=5)


def test_a_disk_that_fills_while_writing_leaves_no_recording_cut_short(tmp_path, monkeypatch):
    import errno
    import os

    kw = dict(subjects=(1,), actions=("eating", "walking"), n_frames=20)
    sy.write_dataset(tmp_path, seed=0, subjects=(1,), actions=("eating",), n_frames=20)
    before = {p.name: p.read_bytes() for p in (tmp_path / "S1").iterdir()}
    real_replace = os.replace

    def full_after_the_bytes(src, dst):  # the temporary file is written, then no room
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(os, "replace", full_after_the_bytes)
    with pytest.raises(DataError) as err:  # the same eating, a new walking: no room for it
        sy.write_dataset(tmp_path, seed=0, **kw)
    monkeypatch.setattr(os, "replace", real_replace)
    assert str(err.value) == (
        f"{tmp_path / 'S1'}: cannot write synthetic data ([Errno 28] No space left on device)"
    )
    assert {p.name: p.read_bytes() for p in (tmp_path / "S1").iterdir()} == before
