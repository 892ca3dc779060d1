"""Simulated detector core: deterministic per (seed, frame_index), error statistics as configured."""
import numpy as np
import pytest

from gm_detect.simulated import (LEFT_HIP, RIGHT_HIP, NoiseParams, SimulatedDetector,
                                 project_to_camera)

W, H = 540, 960
K = np.array([[800.0, 0, W / 2], [0, 800.0, H / 2], [0, 0, 1]])
N_FRAMES = 1500
CLEAN = dict(outlier_rate=0.0, missed_frame_prob=0.0, missed_joint_prob=0.0)


def synthetic_person(frame_index: int):
    """33 landmarks of a standing person ~4 m in front of the camera (camera frame, metres):
    (keypoints_px (33, 2), local3d (33, 3), in_front (33,))."""
    rng = np.random.default_rng(1000 + frame_index)
    p = np.column_stack([rng.uniform(-0.3, 0.3, 33), rng.uniform(-0.85, 0.85, 33),
                         4.0 + rng.uniform(-0.2, 0.2, 33)])
    uv, p_cam, front = project_to_camera(p, np.eye(3), np.zeros(3), K)
    return uv, p_cam, front


def run(params: NoiseParams, seed=0, frames=range(N_FRAMES)):
    det = SimulatedDetector(params, seed)
    out = []
    for f in frames:
        uv, x3, front = synthetic_person(f)
        out.append((uv, x3, det.detect(uv, x3, f, image_size=(W, H), in_front=front)))
    return out


def test_deterministic_per_seed_and_frame():
    p = NoiseParams()
    a, b = SimulatedDetector(p, 3), SimulatedDetector(p, 3)
    uv, x3, front = synthetic_person(0)
    # different call order, same answers: draws depend on (seed, frame_index) only
    ra = [a.detect(uv, x3, f, (W, H), front) for f in (5, 9, 2)]
    rb = [b.detect(uv, x3, f, (W, H), front) for f in (2, 9, 5)][::-1]
    for x, y in zip(ra, rb):
        for xa, ya in zip(x[:4], y[:4]):
            np.testing.assert_array_equal(xa, ya)
        assert x.person_detected == y.person_detected
    other = SimulatedDetector(p, 4).detect(uv, x3, 5, (W, H), front)
    assert not np.array_equal(other.u, ra[0].u)
    u, v, conf, xyz, detected = ra[0]  # plain tuple unpacking works
    assert detected and u.shape == (33,) and xyz.shape == (33, 3) and u.dtype == np.float32


def test_pixel_and_3d_noise_match_configuration():
    p = NoiseParams(pixel_sigma_px=2.5, low_conf_gain=0.0, xyz_sigma_x_m=0.02,
                    xyz_sigma_y_m=0.03, xyz_sigma_z_m=0.06, **CLEAN)
    res = run(p)
    e_px = np.concatenate([np.stack([d.u, d.v], -1) - uv for uv, _, d in res])
    assert np.abs(e_px.mean(0)).max() < 0.05
    np.testing.assert_allclose(e_px.std(0), 2.5, rtol=0.03)
    e3 = []
    for _, x3, d in res:
        centred = x3 - 0.5 * (x3[LEFT_HIP] + x3[RIGHT_HIP])
        e3.append(d.xyz - centred)
        np.testing.assert_allclose(0.5 * (d.xyz[LEFT_HIP] + d.xyz[RIGHT_HIP]), 0, atol=1e-6)
    std3 = np.concatenate(e3).std(0)
    np.testing.assert_allclose(std3, [0.02, 0.03, 0.06], rtol=0.04)
    assert std3[2] > std3[:2].max(), "depth is the worst axis"


def test_noise_grows_as_confidence_falls():
    gain, sigma = 3.0, 2.0
    p = NoiseParams(pixel_sigma_px=sigma, low_conf_gain=gain, **CLEAN)
    err, conf = [], []
    for uv, _, d in run(p):
        err.append(np.stack([d.u, d.v], -1) - uv)
        conf.append(d.conf)
    err, conf = np.concatenate(err), np.concatenate(conf)
    assert ((conf >= 0) & (conf <= 1)).all()
    normalised = err / (sigma * (1 + gain * (1 - conf)))[:, None]
    np.testing.assert_allclose(normalised.std(0), 1.0, rtol=0.03)
    lo, hi = conf < np.quantile(conf, 0.2), conf > np.quantile(conf, 0.8)
    assert err[lo].std() > 1.5 * err[hi].std()
    # confidence ~ Beta(a, b)
    assert abs(conf.mean() - p.conf_beta_a / (p.conf_beta_a + p.conf_beta_b)) < 0.01


def test_missed_frames_joints_and_outliers_rates():
    p = NoiseParams(pixel_sigma_px=1.0, low_conf_gain=0.0, outlier_rate=0.3,
                    outlier_sigma_frac=0.2, missed_frame_prob=0.1, missed_joint_prob=0.05)
    res = run(p)
    detected = np.array([d.person_detected for *_, d in res])
    n = len(res)
    tol = 4 * np.sqrt(p.missed_frame_prob * (1 - p.missed_frame_prob) / n)
    assert abs((~detected).mean() - p.missed_frame_prob) < tol
    for *_, d in res:
        if not d.person_detected:
            assert d.u.size == 0 and d.xyz.shape == (0, 3)
    conf = np.concatenate([d.conf for *_, d in res if d.person_detected])
    assert abs((conf == 0).mean() - p.missed_joint_prob) < 0.006
    # gross outliers: errors beyond 6 sigma; expected rate outlier_rate * E[1 - c] (c drawn
    # before joints go missing; E[1 - c] = b / (a + b)), times P(outlier offset > 6 px)
    err = np.concatenate([np.hypot(d.u - uv[:, 0], d.v - uv[:, 1]) for uv, _, d in res
                          if d.person_detected])
    expected = p.outlier_rate * p.conf_beta_b / (p.conf_beta_a + p.conf_beta_b)
    assert abs((err > 6.0).mean() - expected) < 0.25 * expected


def test_off_image_behind_camera_and_too_few_joints():
    p = NoiseParams(**CLEAN)
    d = SimulatedDetector(p, 0)
    uv, x3, front = synthetic_person(0)
    uv_off = uv.copy()
    uv_off[:5, 0] = -50  # off the left edge
    front_b = front.copy()
    front_b[5:8] = False  # behind the camera
    many = [d.detect(uv_off, x3, f, (W, H), front_b) for f in range(200)]
    c = np.stack([m.conf for m in many])
    assert c[:, :5].mean() < 0.3 * c[:, 8:].mean()
    assert (c[:, 5:8] == 0).all()
    few = front.copy()
    few[p.min_joints_in_image - 1:] = False
    assert not d.detect(uv, x3, 0, (W, H), few).person_detected


def test_name_marks_simulated_and_params_are_validated():
    name = SimulatedDetector(NoiseParams(pixel_sigma_px=4), 11).name
    assert name.startswith("SIMULATED:") and "px=4" in name and "seed=11" in name
    with pytest.raises(ValueError):
        NoiseParams(missed_frame_prob=1.5)
    with pytest.raises(ValueError):
        NoiseParams(pixel_sigma_px=-1)
    with pytest.raises(ValueError):
        SimulatedDetector(NoiseParams(), -1)
    with pytest.raises(ValueError, match="33"):
        SimulatedDetector().detect(np.zeros((24, 2)), np.zeros((24, 3)), 0)


def test_project_to_camera():
    R_wc = np.array([[1.0, 0, 0], [0, 0, 1], [0, -1, 0]])  # looks along world +y, image up = +z
    c = np.array([0.0, -5.0, 1.0])
    pts = np.array([[0.0, 0.0, 1.0], [0.0, -10.0, 1.0]])
    uv, p_cam, front = project_to_camera(pts, R_wc, c, K)
    np.testing.assert_allclose(p_cam[0], [0, 0, 5])
    np.testing.assert_allclose(uv[0], [W / 2, H / 2])
    assert front.tolist() == [True, False] and np.isnan(uv[1]).all()
