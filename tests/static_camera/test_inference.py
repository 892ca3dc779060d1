"""The inference API: shipped weights, determinism, held-out accuracy, missing frames."""
import numpy as np
import pytest

from gm_estimator.static_camera import (DEFAULT_WEIGHTS, NO_POOL_WEIGHTS, ONLY_FC_WEIGHTS, NoDetectionsError,
                                       load_static_camera_regressor, predict)
from gm_estimator.static_camera.data import ClipCycle, synthesize_sequence
from gm_estimator.static_camera.view import rotation_from_view

MAX_WEIGHTS_BYTES = 10 * 2 ** 20
LOOSE_FOV_DEG = 10.0
"""Measured on these 4 sequences: the shipped model 6.1 deg mean; the same network untrained (but with
the trained output statistics, i.e. predicting about the training mean) 20.9 deg."""
HELD_OUT_SEQUENCES = 4


@pytest.fixture(scope="module")
def model():
    return load_static_camera_regressor()


@pytest.fixture(scope="module")
def held_out(walk_clips, skeleton):
    """Procedural walking (never trained on) filmed by random static cameras, 20 s each."""
    rng = np.random.default_rng(123)
    cycle = ClipCycle(walk_clips, rng)
    return [synthesize_sequence(cycle, rng, 600, skeleton) for _ in range(HELD_OUT_SEQUENCES)]


def _run(model, s):
    return predict(model, s.keypoints_px, s.confidence, s.camera.width, s.camera.height)


def test_shipped_weights_load_and_predict_deterministically(model, held_out):
    assert DEFAULT_WEIGHTS.stat().st_size < MAX_WEIGHTS_BYTES
    s = held_out[0]
    a, b = _run(model, s), _run(load_static_camera_regressor(), s)
    T = s.num_frames
    assert a.joints.shape == (T, 24, 3) and a.root.shape == (T, 3) and a.T_world_camera.shape == (4, 4)
    assert np.array_equal(a.joints, b.joints) and a.focal_px == b.focal_px
    assert np.allclose(a.T_world_camera[:3, :3], rotation_from_view(a.pitch_deg, a.roll_deg))
    assert np.allclose(a.T_world_camera[:3, 3], [0.0, 0.0, a.camera_height_m])


@pytest.mark.parametrize("path,temporal_conv,global_pool", [(ONLY_FC_WEIGHTS, False, False),
                                                             (NO_POOL_WEIGHTS, True, False)])
def test_shipped_ablations_are_the_models_table_4_2_names(path, temporal_conv, global_pool, held_out):
    """Thesis table 4.2: "only FC" on single frames, and the TCNN without global pooling (4.5.4's "only TCNN and
    fully connected layers"); both load and predict through the same API."""
    m = load_static_camera_regressor(path)
    assert (m.config.temporal_conv, m.config.global_pool) == (temporal_conv, global_pool)
    assert path.stat().st_size < MAX_WEIGHTS_BYTES
    est = _run(m, held_out[0])
    assert np.isfinite(est.joints).all() and 5.0 < est.vfov_deg < 160.0


def test_fov_on_held_out_motion_within_loose_bound(model, held_out):
    err = [abs(_run(model, s).vfov_deg - s.camera.vfov_deg) for s in held_out]
    assert np.mean(err) < LOOSE_FOV_DEG, err


def test_missing_frames_are_interpolated_and_flagged(model, held_out):
    s = held_out[1]
    kp, conf = s.keypoints_px.copy(), s.confidence.copy()
    gap = slice(100, 130)
    conf[gap] = 0.0
    kp[gap] = np.nan
    est = predict(model, kp, conf, s.camera.width, s.camera.height)
    assert est.interpolated[gap].all() and not est.valid[gap].any()
    assert np.isfinite(est.joints).all() and np.isfinite(est.root).all()
    a, b = est.root[gap.start - 1], est.root[gap.stop]
    mid = est.root[(gap.start + gap.stop) // 2]
    assert np.linalg.norm(mid - 0.5 * (a + b)) < 0.05 * np.linalg.norm(b - a) + 1e-6


def test_no_detection_at_all_raises(model):
    with pytest.raises(NoDetectionsError):
        predict(model, np.zeros((5, 33, 2)), np.zeros((5, 33)), 540, 960)


def test_evaluation_reports_errors_by_subject_distance(model, held_out):
    """gm-eval-static-camera's by-distance table (thesis 4.5.5 reports translation only as a mean): each
    sequence falls in the bin of its pelvis' median horizontal distance, and a bin's cells are the means
    of its sequences."""
    from gm_estimator.static_camera.evaluate import distance_table, sequence_rows

    rows, _ = sequence_rows(model, held_out)
    assert len(rows) == len(held_out)
    for r, s in zip(rows, held_out):
        d = np.linalg.norm(s.joints[:, 0, :2], axis=-1)
        assert d.min() <= r["distance_m"] <= d.max()
    edges = (0.0, float(np.median([r["distance_m"] for r in rows])), float("inf"))
    lines = distance_table(rows, edges).splitlines()
    near = [r for r in rows if r["distance_m"] < edges[1]]
    assert lines[2].startswith(f"| 0-{edges[1]:g} | {len(near)} | ")
    assert f"{np.mean([r['translation_mm'] for r in near]):.1f}" == lines[2].split("|")[3].strip()
    assert lines[3].startswith(f"| >= {edges[1]:g} | {len(rows) - len(near)} | ")
