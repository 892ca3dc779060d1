"""Egocentrization Phi / de-egocentrization Phi' (thesis 5.4.1, listing 5.1; 3.3.3)."""
import numpy as np
import pytest
import torch

from gm_estimator.body import egocentric as E
from gm_estimator.body import procedural as P


def _clip_tensors(clip, dtype):
    lr = torch.as_tensor(clip.local_rot, dtype=dtype)
    return (lr[:, 0], torch.as_tensor(clip.root_trans, dtype=dtype), lr[:, 1:],
            torch.as_tensor(clip.joints, dtype=dtype))


@pytest.fixture(scope="module")
def long_clip():
    # ~20 s walking with a turn, a box step and a stop: 600+ frames, >15 m travelled
    return P.generate([P.Phase(5.0, 1.2, 0.0, box_height=0.25), P.Phase(8.0, 1.3, 0.35),
                       P.Phase(6.0, 1.0, -0.2), P.Phase(1.0, 0.0)], seed=3)


@pytest.mark.parametrize("dtype", [torch.float64, torch.float32])
def test_round_trip_long_clip(long_clip, dtype):
    """5.4.1: Phi'(Phi(x)) == x (root translation 1e-4 m, rotations 1e-5) over hundreds of frames,
    through the flat feature vector."""
    R, t, lr, j = _clip_tensors(long_clip, dtype)
    assert R.shape[0] > 600
    ego = E.egocentrize(R, t, lr, j, fps=long_clip.fps)
    feat = E.to_features(ego)
    assert feat.shape == (R.shape[0] - 1, E.FEATURE_SIZE)
    R2, t2, lr2 = E.deegocentrize(ego.initial, E.from_features(feat, long_clip.fps))
    rot_tol = 1e-5
    assert (t2 - t).abs().max() < 1e-4
    assert (R2 - R).abs().max() < rot_tol
    assert (lr2 - lr).abs().max() < rot_tol


def test_batched_matches_single(long_clip):
    """Leading batch dims: a batch of two clips gives the same state as each clip alone."""
    R, t, lr, j = _clip_tensors(long_clip, torch.float64)
    R, t, lr, j = R[:60], t[:60], lr[:60], j[:60]
    eb = E.egocentrize(torch.stack([R, R]), torch.stack([t, t + 1.0]), torch.stack([lr, lr]),
                       torch.stack([j, j + 1.0]))
    e1 = E.egocentrize(R, t, lr, j)
    assert torch.allclose(E.to_features(eb)[1], E.to_features(e1), atol=1e-12)
    Rb, tb, _ = E.deegocentrize(None, eb)
    assert torch.allclose(tb[1], t + 1.0, atol=1e-12)


def test_invariant_to_world_yaw_and_offset(long_clip):
    """3.3.3: the egocentric state of a motion does not depend on where/at which heading it is done."""
    R, t, lr, j = _clip_tensors(long_clip, torch.float64)
    Rz = E._rot_z(torch.tensor(0.9, dtype=torch.float64))
    off = torch.tensor([3.0, -2.0, 0.5], dtype=torch.float64)
    f1 = E.to_features(E.egocentrize(R, t, lr, j))
    f2 = E.to_features(E.egocentrize(Rz @ R, t @ Rz.T + off, lr, j @ Rz.T + off))
    assert torch.allclose(f1, f2, atol=1e-9)


def test_gradcheck_phi_and_phi_prime():
    """Phi and Phi' are differentiable: autograd matches finite differences (float64, short clip)."""
    clip = P.walk(duration=0.4, turn_rate=0.5, seed=1)
    R, t, lr, j = _clip_tensors(clip, torch.float64)
    R, t, lr, j = R[10:16], t[10:16], lr[10:16, :2], j[10:16]

    def phi(R_, t_, j_):
        e = E.egocentrize(R_, t_, lr, j_)
        return e.dphi, e.root_pr, e.trans_vel, e.joints_rel, e.joint_vel

    assert torch.autograd.gradcheck(phi, (R.clone().requires_grad_(), t.clone().requires_grad_(),
                                          j.clone().requires_grad_()))
    ego = E.egocentrize(R, t, lr, j)

    def phi_prime(R0, t0, dphi, pr, tv):
        e = E.EgoState(dphi=dphi, root_pr=pr, local_rot=ego.local_rot, trans_vel=tv,
                       root_height=ego.root_height, fps=ego.fps)
        Rr, tr, _ = E.deegocentrize(E.InitialState(R0, t0), e)
        return Rr, tr

    args = [x.clone().requires_grad_() for x in (R[0], t[0], ego.dphi, ego.root_pr, ego.trans_vel)]
    assert torch.autograd.gradcheck(phi_prime, args)


def test_z_traversal_integrates_height(long_clip):
    """5.4.1: with z-traversal the root height is recovered from z velocities alone (box step)."""
    R, t, lr, _ = _clip_tensors(long_clip, torch.float64)
    ego = E.egocentrize(R, t, lr)
    feat = E.to_features(ego)
    assert feat.shape[-1] == E.FEATURE_SIZE_NO_JOINTS
    assert ego.trans_vel[:, 2].abs().max() > 0.1  # it does climb
    _, t2, _ = E.deegocentrize(ego.initial, E.from_features(feat))
    assert (t2[:, 2] - t[:, 2]).abs().max() < 1e-9


def test_fixed_ground_keeps_height_absolute(long_clip):
    """Ablation (HuMoR / chapter 3): fixed_ground takes the height absolute, so a bias on the z slot
    does not accumulate into a height drift, while the z-traversal variant drifts linearly."""
    R, t, lr, _ = _clip_tensors(long_clip, torch.float64)
    n = R.shape[0] - 1
    for fixed in (True, False):
        ego = E.egocentrize(R, t, lr, fixed_ground=fixed)
        feat = E.to_features(ego)
        feat[:, E.FEATURE_SLICES["trans_vel"].start + 2] += 0.01  # 1 cm/s (or 1 cm) bias
        _, t2, _ = E.deegocentrize(ego.initial, E.from_features(feat, fixed_ground=fixed))
        err = (t2[1:, 2] - t[1:, 2])
        if fixed:
            assert torch.allclose(err, torch.full_like(err, 0.01), atol=1e-9)
        else:
            assert abs(err[-1].item() - 0.01 * n / 30.0) < 1e-9
    # constant-height features give a constant height
    ego = E.egocentrize(R, t, lr, fixed_ground=True)
    feat = E.to_features(ego)
    feat[:, E.FEATURE_SLICES["trans_vel"].start + 2] = 0.93
    _, t3, _ = E.deegocentrize(ego.initial, E.from_features(feat, fixed_ground=True))
    assert torch.all(t3[1:, 2] == 0.93)
