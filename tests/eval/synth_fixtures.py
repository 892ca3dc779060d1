"""Simple hand-made motions for the synth tests (the procedural generator lives elsewhere)."""

import numpy as np

FPS = 30.0

# A standing body facing +x (left side +y), metres, feet on z = 0 (foot joints 3-8 cm up).
STANDING = np.array([
    [0, 0, 0.95], [0, 0.09, 0.88], [0, -0.09, 0.88], [0, 0, 1.05], [0, 0.1, 0.5], [0, -0.1, 0.5],
    [0, 0, 1.18], [0, 0.1, 0.08], [0, -0.1, 0.08], [0, 0, 1.3], [0.13, 0.1, 0.03], [0.13, -0.1, 0.03],
    [0, 0, 1.5], [0, 0.08, 1.42], [0, -0.08, 1.42], [0.02, 0, 1.6], [0, 0.19, 1.42], [0, -0.19, 1.42],
    [0, 0.2, 1.15], [0, -0.2, 1.15], [0.05, 0.2, 0.9], [0.05, -0.2, 0.9], [0.1, 0.2, 0.85], [0.1, -0.2, 0.85]])


def walking_body(T=90, speed=1.3, turn_rate=0.0):
    """(T, 24, 3) rigid standing body gliding along +x at `speed` m/s, optionally turning (rad/s)."""
    t = np.arange(T) / FPS
    yaw = turn_rate * t
    xy = np.zeros((T, 2))
    for i in range(1, T):
        xy[i] = xy[i - 1] + speed / FPS * np.array([np.cos(yaw[i]), np.sin(yaw[i])])
    c, s = np.cos(yaw)[:, None], np.sin(yaw)[:, None]
    J = np.repeat(STANDING[None], T, 0).copy()
    x, y = J[..., 0].copy(), J[..., 1].copy()
    J[..., 0] = c * x - s * y + xy[:, :1]
    J[..., 1] = s * x + c * y + xy[:, 1:]
    return J


def stepping_feet(n_steps=8, step=0.7, raised=(), sole=0.05, rise=0.2, width=0.1, frames_per_step=20,
                  stance_frames=10):
    """Foot joints (T, 2, 3) and contacts (T, 2) of an alternating walk along +x.

    Foot k (left = steps 0, 2, 4..., right = 1, 3, ...) lands at x = k * step; the stance of
    step k is `rise` higher when k is in `raised`. Swing feet arc 12 cm over the straight line.
    """
    lands = [np.array([k * step, width if k % 2 == 0 else -width, sole + (rise if k in raised else 0.0)])
             for k in range(n_steps)]
    T = (n_steps + 1) * frames_per_step
    feet = np.zeros((T, 2, 3))
    contact = np.zeros((T, 2), bool)
    for f in range(2):
        mine = [(k, p) for k, p in enumerate(lands) if k % 2 == f]
        start = np.array([-step if f == 1 else 0.0, -width if f == 1 else width, sole])
        prev_p, prev_end = start, 0
        for k, p in mine:
            t_land = k * frames_per_step + frames_per_step // 2
            # swing from prev_end to t_land, stance from t_land to t_land + 2 * stance_frames
            for i in range(prev_end, min(t_land, T)):
                a = (i - prev_end) / max(1, t_land - prev_end)
                q = (1 - a) * prev_p + a * p
                q[2] += 0.12 * np.sin(np.pi * a)
                feet[i, f] = q
            t_off = min(T, t_land + 2 * stance_frames)
            feet[t_land:t_off, f] = p
            contact[t_land:t_off, f] = True
            prev_p, prev_end = p, t_off
        feet[prev_end:, f] = prev_p
        contact[prev_end:, f] = True
    return feet, contact
