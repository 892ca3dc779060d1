"""Rotation helpers (torch, batched, differentiable, device-agnostic).

All functions take and return tensors with arbitrary leading batch dimensions ``...``.
Rotation matrices act on column vectors (``v_world = R @ v_local``). Axis-angle vectors
are ``axis * angle`` (radians). The 6D representation (Zhou et al., CVPR 2019) is the
first two *columns* of the matrix, concatenated: ``(..., 6) = [R[:, 0], R[:, 1]]``.
World frame is z-up (docs/CONVENTIONS.md); "yaw" is the rotation about +z.
"""

from __future__ import annotations

import torch

_EPS = 1e-8
# Below this angle (rad) the axis-angle maps use their Taylor expansions, which keeps
# gradients finite at the identity.
_SMALL_ANGLE = 1e-4


def skew(v: torch.Tensor) -> torch.Tensor:
    """Cross-product matrix: ``skew(v) @ w == cross(v, w)``. (..., 3) -> (..., 3, 3)."""
    x, y, z = v.unbind(-1)
    o = torch.zeros_like(x)
    return torch.stack([o, -z, y, z, o, -x, -y, x, o], dim=-1).reshape(v.shape[:-1] + (3, 3))


def axis_angle_to_matrix(aa: torch.Tensor) -> torch.Tensor:
    """Rodrigues' formula. (..., 3) axis*angle [rad] -> (..., 3, 3)."""
    theta2 = (aa * aa).sum(-1, keepdim=True)
    small = theta2 < _SMALL_ANGLE**2
    theta2_safe = torch.where(small, torch.ones_like(theta2), theta2)
    theta = theta2_safe.sqrt()
    # sin(t)/t and (1-cos t)/t^2 with their Taylor series near 0.
    a = torch.where(small, 1.0 - theta2 / 6.0, torch.sin(theta) / theta)
    b = torch.where(small, 0.5 - theta2 / 24.0, (1.0 - torch.cos(theta)) / theta2_safe)
    k = skew(aa)
    eye = torch.eye(3, dtype=aa.dtype, device=aa.device).expand(k.shape)
    return eye + a[..., None] * k + b[..., None] * (k @ k)


def matrix_to_axis_angle(R: torch.Tensor) -> torch.Tensor:
    """Inverse of :func:`axis_angle_to_matrix`, angle in [0, pi]. (..., 3, 3) -> (..., 3).

    Goes through the quaternion, which is stable for every angle including pi.
    """
    q = matrix_to_quaternion(R)  # (x, y, z, w), w >= 0
    xyz, w = q[..., :3], q[..., 3:]
    s = xyz.norm(dim=-1, keepdim=True)
    angle = 2.0 * torch.atan2(s, w)
    small = s < _SMALL_ANGLE
    # angle / sin(angle/2) -> 2 as angle -> 0.
    scale = torch.where(small, 2.0 + angle**2 / 12.0, angle / torch.where(small, torch.ones_like(s), s))
    return xyz * scale


def matrix_to_quaternion(R: torch.Tensor) -> torch.Tensor:
    """(..., 3, 3) -> (..., 4) unit quaternion (x, y, z, w) with w >= 0 (ROS order)."""
    m = R
    m00, m11, m22 = m[..., 0, 0], m[..., 1, 1], m[..., 2, 2]
    # Shepperd's method: pick the largest of the four candidate denominators.
    cand = torch.stack([1 + m00 + m11 + m22, 1 + m00 - m11 - m22, 1 - m00 + m11 - m22, 1 - m00 - m11 + m22], -1)
    r = cand.clamp_min(_EPS).sqrt()  # (..., 4) = 2|w|, 2|x|, 2|y|, 2|z|
    qw = torch.stack([r[..., 0] / 2, (m[..., 2, 1] - m[..., 1, 2]) / (2 * r[..., 0]),
                      (m[..., 0, 2] - m[..., 2, 0]) / (2 * r[..., 0]), (m[..., 1, 0] - m[..., 0, 1]) / (2 * r[..., 0])], -1)
    qx = torch.stack([(m[..., 2, 1] - m[..., 1, 2]) / (2 * r[..., 1]), r[..., 1] / 2,
                      (m[..., 0, 1] + m[..., 1, 0]) / (2 * r[..., 1]), (m[..., 0, 2] + m[..., 2, 0]) / (2 * r[..., 1])], -1)
    qy = torch.stack([(m[..., 0, 2] - m[..., 2, 0]) / (2 * r[..., 2]), (m[..., 0, 1] + m[..., 1, 0]) / (2 * r[..., 2]),
                      r[..., 2] / 2, (m[..., 1, 2] + m[..., 2, 1]) / (2 * r[..., 2])], -1)
    qz = torch.stack([(m[..., 1, 0] - m[..., 0, 1]) / (2 * r[..., 3]), (m[..., 0, 2] + m[..., 2, 0]) / (2 * r[..., 3]),
                      (m[..., 1, 2] + m[..., 2, 1]) / (2 * r[..., 3]), r[..., 3] / 2], -1)
    allq = torch.stack([qw, qx, qy, qz], -2)  # (..., 4 candidates, [w x y z])
    idx = cand.argmax(-1)
    q = torch.gather(allq, -2, idx[..., None, None].expand(idx.shape + (1, 4))).squeeze(-2)
    q = q / q.norm(dim=-1, keepdim=True)
    q = torch.where(q[..., :1] < 0, -q, q)
    return torch.cat([q[..., 1:], q[..., :1]], -1)


def quaternion_to_matrix(q: torch.Tensor) -> torch.Tensor:
    """(..., 4) quaternion (x, y, z, w), normalised here -> (..., 3, 3)."""
    q = q / q.norm(dim=-1, keepdim=True).clamp_min(_EPS)
    x, y, z, w = q.unbind(-1)
    return torch.stack([
        1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w),
        2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w),
        2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y),
    ], -1).reshape(q.shape[:-1] + (3, 3))


def gram_schmidt_parts(d6: torch.Tensor) -> tuple[torch.Tensor, ...]:
    """The first two orthonormal columns b1, b2 (..., 3) of a 6D rotation (..., 6), and the clamped norms
    n1, n2 (..., 1) they were divided by (``gram_schmidt_jacobian`` needs them)."""
    a1, a2 = d6[..., :3], d6[..., 3:]
    n1 = torch.linalg.vector_norm(a1, dim=-1, keepdim=True).clamp_min(_EPS)
    b1 = a1 / n1
    u = a2 - (b1 * a2).sum(-1, keepdim=True) * b1
    n2 = torch.linalg.vector_norm(u, dim=-1, keepdim=True).clamp_min(_EPS)
    return b1, u / n2, n1, n2


def _gram_schmidt(d6: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """The first two orthonormal columns b1, b2 (..., 3) of a 6D rotation (..., 6)."""
    return gram_schmidt_parts(d6)[:2]


def _normalise_jacobian(v: torch.Tensor, unit: torch.Tensor, n: torch.Tensor) -> torch.Tensor:
    """d(v / max(|v|, eps)) / dv (..., 3, 3): (I - u u^T) / |v|, or I / eps where the norm is clamped."""
    eye = torch.eye(3, dtype=v.dtype, device=v.device)
    proj = (eye - unit[..., :, None] * unit[..., None, :]) / n[..., None]
    clamped = (torch.linalg.vector_norm(v, dim=-1) < _EPS)[..., None, None]
    return torch.where(clamped, eye / _EPS, proj)


def gram_schmidt_jacobian(d6: torch.Tensor) -> torch.Tensor:
    """(..., 6) 6D rotations -> (..., 6, 6): d [b1, b2] / d [a1, a2] of the Gram-Schmidt projection
    (``orthonormalize_rot6d``), for hand-written backward passes such as ``cvae.fused_chain``."""
    a2 = d6[..., 3:]
    b1, b2, n1, n2 = gram_schmidt_parts(d6)
    u = b2 * n2
    eye = torch.eye(3, dtype=d6.dtype, device=d6.device)
    db1_da1 = _normalise_jacobian(d6[..., :3], b1, n1)
    db2_du = _normalise_jacobian(u, b2, n2)
    # u = a2 - b1 (b1 . a2): du/da2 = I - b1 b1^T, du/db1 = -(b1 . a2) I - b1 a2^T
    du_da2 = eye - b1[..., :, None] * b1[..., None, :]
    du_db1 = -(b1 * a2).sum(-1)[..., None, None] * eye - b1[..., :, None] * a2[..., None, :]
    db2_da1 = db2_du @ du_db1 @ db1_da1
    db2_da2 = db2_du @ du_da2
    top = torch.cat([db1_da1, torch.zeros_like(db1_da1)], -1)
    bottom = torch.cat([db2_da1, db2_da2], -1)
    return torch.cat([top, bottom], -2)


def rot6d_to_matrix(d6: torch.Tensor) -> torch.Tensor:
    """6D -> rotation by Gram-Schmidt (Zhou et al. 2019). (..., 6) -> (..., 3, 3).

    The input holds the first two columns; any non-degenerate 6-vector is valid.
    """
    b1, b2 = _gram_schmidt(d6)
    b3 = torch.cross(b1, b2, dim=-1)
    return torch.stack([b1, b2, b3], dim=-1)


def orthonormalize_rot6d(d6: torch.Tensor) -> torch.Tensor:
    """(..., 6) -> (..., 6): the 6D form of the rotation ``d6`` stands for; the same values as
    ``matrix_to_rot6d(rot6d_to_matrix(d6))`` without building the matrix (a rollout does this every step)."""
    return torch.cat(_gram_schmidt(d6), dim=-1)


def matrix_to_rot6d(R: torch.Tensor) -> torch.Tensor:
    """(..., 3, 3) -> (..., 6): first two columns concatenated."""
    return torch.cat([R[..., :, 0], R[..., :, 1]], dim=-1)


def rot_z(angle: torch.Tensor) -> torch.Tensor:
    """Rotation about +z (yaw) by ``angle`` [rad]. (...) -> (..., 3, 3)."""
    c, s = torch.cos(angle), torch.sin(angle)
    o, i = torch.zeros_like(c), torch.ones_like(c)
    return torch.stack([c, -s, o, s, c, o, o, o, i], -1).reshape(angle.shape + (3, 3))


def yaw_angle(R: torch.Tensor) -> torch.Tensor:
    """Heading [rad] of a body rotation about world +z (up). (..., 3, 3) -> (...).

    The body's forward axis is +y at rest (skeleton template), i.e. column 1 of R. It is
    projected onto the ground plane; ``yaw_angle(rot_z(a)) == a`` for a in (-pi, pi].
    Undefined (atan2 of ~0) when the forward axis points straight up or down.
    """
    # rot_z(a) @ e_y = (-sin a, cos a, 0)
    return torch.atan2(-R[..., 0, 1], R[..., 1, 1])


def yaw_matrix(R: torch.Tensor) -> torch.Tensor:
    """The pure-yaw part of R: ``rot_z(yaw_angle(R))``. (..., 3, 3) -> (..., 3, 3)."""
    return rot_z(yaw_angle(R))


def remove_yaw(R: torch.Tensor) -> torch.Tensor:
    """``yaw_matrix(R).T @ R``: the same rotation with heading zeroed. (..., 3, 3)."""
    return yaw_matrix(R).transpose(-1, -2) @ R


def rotation_between(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """Minimal rotation taking direction ``a`` to direction ``b``. (..., 3), (..., 3) -> (..., 3, 3).

    Antiparallel inputs get a 180 deg turn about an axis perpendicular to ``a``.
    """
    a = a / a.norm(dim=-1, keepdim=True).clamp_min(_EPS)
    b = b / b.norm(dim=-1, keepdim=True).clamp_min(_EPS)
    v = torch.cross(a, b, dim=-1)
    c = (a * b).sum(-1, keepdim=True)
    s = v.norm(dim=-1, keepdim=True)
    angle = torch.atan2(s, c)
    # Fallback axis for (anti)parallel vectors: any axis perpendicular to a.
    alt = torch.cross(a, torch.tensor([1.0, 0.0, 0.0], dtype=a.dtype, device=a.device).expand_as(a), dim=-1)
    alt2 = torch.cross(a, torch.tensor([0.0, 1.0, 0.0], dtype=a.dtype, device=a.device).expand_as(a), dim=-1)
    alt = torch.where(alt.norm(dim=-1, keepdim=True) < 1e-3, alt2, alt)
    axis = torch.where(s < _EPS, alt, v)
    axis = axis / axis.norm(dim=-1, keepdim=True).clamp_min(_EPS)
    return axis_angle_to_matrix(axis * angle)


def geodesic_angle(R1: torch.Tensor, R2: torch.Tensor) -> torch.Tensor:
    """Angle [rad] of ``R1.T @ R2``. (..., 3, 3) x2 -> (...)."""
    tr = (R1.transpose(-1, -2) @ R2).diagonal(dim1=-2, dim2=-1).sum(-1)
    return torch.acos(((tr - 1) / 2).clamp(-1 + 1e-7, 1 - 1e-7))


def slerp_quaternion(q0: torch.Tensor, q1: torch.Tensor, t: torch.Tensor) -> torch.Tensor:
    """Spherical interpolation of unit quaternions (x, y, z, w). (..., 4) x2, (...) -> (..., 4)."""
    dot = (q0 * q1).sum(-1, keepdim=True)
    q1 = torch.where(dot < 0, -q1, q1)  # shortest path
    dot = dot.abs().clamp(max=1.0)
    t = t[..., None]
    omega = torch.acos(dot)
    so = torch.sin(omega)
    lin = so < 1e-6
    w0 = torch.where(lin, 1 - t, torch.sin((1 - t) * omega) / torch.where(lin, torch.ones_like(so), so))
    w1 = torch.where(lin, t, torch.sin(t * omega) / torch.where(lin, torch.ones_like(so), so))
    q = w0 * q0 + w1 * q1
    return q / q.norm(dim=-1, keepdim=True).clamp_min(_EPS)


def project_to_rotation(M: torch.Tensor) -> torch.Tensor:
    """Closest rotation (Frobenius) to a 3x3 matrix, via SVD with det fix. (..., 3, 3)."""
    U, _, Vh = torch.linalg.svd(M)
    d = torch.det(U @ Vh)
    D = torch.ones(M.shape[:-2] + (3,), dtype=M.dtype, device=M.device)
    D[..., 2] = d
    return U @ torch.diag_embed(D) @ Vh
