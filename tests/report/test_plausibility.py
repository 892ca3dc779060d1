"""gm_eval.plausibility: each measure on motions whose answer is known in closed form."""
import numpy as np
import pytest

from gm_estimator.body import procedural
from gm_estimator.body.topology import FOOT_JOINTS
from gm_eval import plausibility as P

FPS = 30.0


@pytest.fixture(scope="module")
def walk():
    return procedural.walk(duration=2.0, seed=2)


def _still_body(T, z=1.0):
    j = np.zeros((T, 24, 3))
    j[:, :, 2] = z + 0.01 * np.arange(24)  # distinct joints, bones of constant length
    return j


def test_foot_skating_counts_only_contact_pairs():
    T = 10
    j = _still_body(T)
    left = FOOT_JOINTS[0]
    j[:, left, 0] = 0.02 * np.arange(T)          # left foot slides 2 cm per frame
    j[:, left, 2] = 0.5 * np.arange(T)           # vertical motion is not skating
    contact = np.zeros((T, 2), bool)
    contact[2:6, 0] = True                       # 3 pairs: (2,3) (3,4) (4,5)
    contact[:, 1] = True                         # right foot planted and still
    s = P.foot_skating(j, contact)
    assert s.samples == 3 + (T - 1)
    assert s.per_foot_mean_cm[0] == pytest.approx(2.0)
    assert s.per_foot_mean_cm[1] == pytest.approx(0.0)
    assert s.max_cm == pytest.approx(2.0)
    assert s.mean_cm == pytest.approx(2.0 * 3 / (3 + T - 1))
    j[4, left] = np.nan                          # a missing frame removes its two pairs
    assert P.foot_skating(j, contact).samples == 1 + (T - 1)


def test_ground_plane_and_penetration():
    T = 40
    j = _still_body(T)
    feet = list(FOOT_JOINTS)
    j[:, feet, 2] = 0.02                         # planted on a floor at z = 0.02
    j[20:, feet[1], 2] = 0.22                    # right foot later on a 20 cm box
    j[30, feet[0], 2] = -0.03                    # one sample 5 cm through the floor
    contact = np.ones((T, 2), bool)
    g = P.ground_plane_height(j, contact)
    assert g == pytest.approx(0.02)              # the lowest plane, not the box, not the outlier
    pen = P.ground_penetration(j, g)
    assert pen.max_cm == pytest.approx(5.0)
    assert pen.mean_cm == pytest.approx(5.0 / (2 * T))
    assert pen.fraction == pytest.approx(1 / (2 * T))
    assert np.isnan(P.ground_plane_height(j, np.zeros((T, 2), bool)))


def test_procedural_walk_is_plausible(walk):
    """Planted feet in the generator are exactly still and never below their plane; the
    skeleton is rigid."""
    p = P.plausibility(walk.joints, FPS)
    assert p.contact_source == "speed"
    assert p.foot_skating_samples > 20
    assert p.foot_skating_mean_cm < 0.5
    assert p.ground_height_m == pytest.approx(procedural.SOLE_BELOW_FOOT, abs=0.01)
    assert p.ground_penetration_max_cm < 1.0
    assert p.bone_length_std_max_mm < 1e-6
    assert 0.0 < p.joint_jitter_m_s2 < 20.0
    assert np.isnan(p.camera_translation_extent_m)


def test_noise_raises_jitter_bone_std_and_skating(walk):
    rng = np.random.default_rng(1)
    noisy = walk.joints + rng.normal(0.0, 0.01, walk.joints.shape)  # 1 cm noise per joint
    clean = P.plausibility(walk.joints, FPS, contact_prob=None)
    bad = P.plausibility(noisy, FPS, contact_prob=np.ones((len(noisy), 2)))
    assert bad.contact_source == "estimator"
    assert bad.joint_jitter_m_s2 > 3 * clean.joint_jitter_m_s2
    # 1 cm iid noise on two joints: bone-length std ~ sqrt(2) cm = 14 mm
    assert 8.0 < bad.bone_length_std_mean_mm < 20.0
    # horizontal displacement of 1 cm iid noise: |N(0, 2 sigma^2 I_2)| has mean sqrt(pi) sigma = 1.77 cm
    assert bad.foot_skating_mean_cm > 1.0


def test_joint_jitter_closed_form():
    T = 20
    t = np.arange(T) / FPS
    j = _still_body(T)
    j[..., 0] += (1.5 * t)[:, None]               # constant velocity: no acceleration
    assert P.joint_jitter(j, FPS) == pytest.approx(0.0, abs=1e-9)
    j[..., 1] += (0.5 * 4.0 * t ** 2)[:, None]    # 4 m/s^2 along y
    assert P.joint_jitter(j, FPS) == pytest.approx(4.0, rel=1e-9)
    j[7] = np.nan                                 # a gap does not create a spike
    assert P.joint_jitter(j, FPS) == pytest.approx(4.0, rel=1e-9)


def _rz(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])


def test_camera_measures():
    T = 60
    t = np.arange(T) / FPS
    tripod = np.tile([1.0, 2.0, 1.5], (T, 1))
    pan = np.stack([_rz(0.5 * x) for x in t])     # constant 0.5 rad/s pan
    s = P.camera_smoothness(tripod, pan, FPS)
    assert s.mean_acceleration_m_s2 == pytest.approx(0.0, abs=1e-9)
    assert s.mean_angular_acceleration_rad_s2 == pytest.approx(0.0, abs=1e-6)
    assert P.camera_translation_extent(tripod) == pytest.approx(0.0, abs=1e-12)
    w = P.angular_velocity(pan, FPS)
    assert np.allclose(w, [0, 0, 0.5], atol=1e-9)
    # circle of radius 2 m at 1 rad/s: centripetal acceleration 2 m/s^2, extent 2 m
    circle = np.stack([2 * np.cos(t), 2 * np.sin(t), np.zeros(T)], 1)
    wobble = np.stack([_rz(0.2 * np.sin(4 * x)) for x in t])  # angular acceleration 0.2*16*|sin|
    s = P.camera_smoothness(circle, wobble, FPS)
    assert s.mean_acceleration_m_s2 == pytest.approx(2.0, rel=1e-3)
    expected_alpha = np.mean(np.abs(0.2 * 16 * np.sin(4 * t[1:-1])))
    assert s.mean_angular_acceleration_rad_s2 == pytest.approx(expected_alpha, rel=0.05)
    full_circle = np.stack([2 * np.cos(2 * np.pi * t / t[-1]), 2 * np.sin(2 * np.pi * t / t[-1]), np.zeros(T)], 1)
    assert P.camera_translation_extent(full_circle[:-1]) == pytest.approx(2.0, rel=1e-6)


def test_path_length_and_speed():
    T = 31
    root = np.zeros((T, 3))
    root[:, 0] = np.linspace(0.0, 1.2, T)         # 1.2 m in 1 s
    root[:, 2] = 0.9 + 0.05 * np.sin(np.arange(T))  # bobbing does not count
    assert P.path_length(root) == pytest.approx(1.2)
    assert np.allclose(P.horizontal_speed(root, FPS), 1.2)
    root[10] = np.nan
    assert P.path_length(root) == pytest.approx(1.2 - 2 * 0.04)


def test_shapes_are_checked():
    with pytest.raises(ValueError, match="joints"):
        P.joint_jitter(np.zeros((5, 23, 3)), FPS)
    with pytest.raises(ValueError, match="in_contact"):
        P.foot_skating(np.zeros((5, 24, 3)), np.zeros((4, 2), bool))
    with pytest.raises(ValueError, match="rotations"):
        P.angular_velocity(np.zeros((5, 3)), FPS)
