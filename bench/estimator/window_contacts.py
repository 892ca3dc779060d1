"""Diagnostic: which foot contacts the skating term sees in each window, against the true contacts.

    python bench/estimator/window_contacts.py --bag BAG --detections RUN [--variant complete]
        [--set PARAM=VALUE ...] [--out FILE.md]

BAG is a PFST-style bag (gm-synth) and RUN its recorded detections (``gm-run --variant odometry`` output), as
gm-estimate takes them. The estimator runs offline as in ``gm-estimate``; after each window's last optimisation
pass the window's decoded motion is rolled out again and, over the frames where a true foot is planted (it moved
less than the label threshold c_fc since the previous frame), the script reports how often

- the cVAE's contact head says "contact" (p > 0.5),
- the kinematic contact (the estimate's own foot slower than c_fc) says so,
- the observed stance foot (``observed_contacts``: the foot moving back against the hips in the detections)
  is that foot, on the frames where exactly one true foot is planted,

and the estimate's mean speed of a truly planted foot [m/s]. On the sixth session's dev bags the head and the
kinematic rule each fired on a small fraction of the planted frames, which left the skating term without
weight where it matters (README, *Measured numbers*, seventh session).
"""
from __future__ import annotations

import numpy as np

from window_recording import estimate_with_hooks, parse_args, report


def main(argv=None) -> int:
    a = parse_args(__doc__, argv)

    import torch

    from gm_estimator.body import egocentric as ego
    from gm_estimator.body.contacts import C_FC
    from gm_estimator.body.rotations import rot6d_to_matrix
    from gm_estimator.cvae.rollout import rollout
    from gm_estimator.estimator import losses as L
    from gm_eval.score import load_ground_truth

    gt = load_ground_truth(a.bag)
    row_of = {int(f): k for k, f in enumerate(gt.frame_index)}
    fps = float(gt.fps) if gt.fps else 30.0
    feet_idx = list(L.FOOT_JOINTS)
    last = {}

    def recording_optimise(optimise, self, s, iterations, odometry=None, b_ransac=0.0):
        r = optimise(self, s, iterations, odometry, b_ransac)
        with torch.no_grad():
            ini = ego.InitialState(rot6d_to_matrix(s.root6), s.root_t, rot6d_to_matrix(s.local6))
            ro = rollout(self.model, s.x0, ini, s.z, fixed_ground=self.config.fixed_ground, beta=s.beta,
                         skeleton=self.skeleton)
            kin = L.contact_weights(ro.joints[0], torch.zeros_like(ro.contact_prob[0]), self.config.fps, True)
        last[int(s.obs.frame_indices[0])] = {
            "frames": s.obs.frame_indices.copy(), "head": ro.contact_prob[0].numpy().copy(),
            "kinematic": kin.numpy().copy(), "feet": ro.joints[0][:, feet_idx].numpy().copy(),
            "observed": None if s.stance_contact is None else s.stance_contact.numpy().copy()}
        return r

    estimate_with_hooks(a, optimise=recording_optimise)

    lines = ["| window | planted frames | head fires | kinematic fires | observed = planted (single support) | "
             "estimated planted-foot speed m/s |", "|---|---|---|---|---|---|"]
    for start in sorted(last):
        w = last[start]
        rows = [row_of[int(f)] for f in w["frames"]]
        true_feet = gt.joints[rows][:, feet_idx]
        true_speed = np.r_[np.full((1, 2), np.inf), np.linalg.norm(np.diff(true_feet, axis=0), axis=-1) * fps]
        planted = true_speed < C_FC
        single = planted & ~planted[:, ::-1]
        est_speed = np.r_[np.full((1, 2), np.nan), np.linalg.norm(np.diff(w["feet"], axis=0), axis=-1) * fps]
        n = int(planted.sum())
        head = float((w["head"][planted] > 0.5).mean()) if n else float("nan")
        kin = float((w["kinematic"][planted] > 0.5).mean()) if n else float("nan")
        obs = "-" if w["observed"] is None or not single.any() else f"{float((w['observed'][single] > 0.5).mean()):.2f}"
        lines.append(f"| {w['frames'][0]}-{w['frames'][-1]} | {n} | {head:.2f} | {kin:.2f} | {obs} | "
                     f"{float(np.nanmean(est_speed[planted])) if n else float('nan'):.2f} |")
    report("window_contacts.py", f"contacts seen by the skating term over truly planted feet ({a.bag}, variant "
           f"{a.variant})", "\n".join(lines), a.out, argv)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
