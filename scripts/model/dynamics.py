"""Explicit social interaction dynamics, eq. 13 of the paper, in PyTorch (batched, differentiable).

    X_{k+1} = (A dt + I) X_k + Bego_k dt U_ego,k + Bsurr_k dt U_surr,k + C_k dt (X_k - X_{k-1})

Block conventions (models/README.md "Dynamics"): row block i is the vehicle whose state changes,
column block j the vehicle whose state difference or control acts on it. The physics blocks
(eqs. 8-9, the diagonal of A, Bego[0] and the diagonal of Bsurr) are built here from the
linearisation speeds, which are the CURRENT speeds v_i(t) held constant over the horizon;
whatever the given learned tensors hold in those places is ignored, as is everything in a row or
column of a masked vehicle and the masked vehicles' controls.
"""

import torch

from . import contract as K


def physics_blocks(v_lin: torch.Tensor, wheelbase: float = K.WHEELBASE):
    """Per-vehicle A_i [..., 7, 4, 4] and B_i [..., 7, 4, 2] of eqs. 8-9 at speeds v_lin [..., 7] (m/s)."""
    shape = v_lin.shape
    a = v_lin.new_zeros(shape + (4, 4))
    a[..., 0, 1] = 1.0
    a[..., 2, 3] = v_lin
    b = v_lin.new_zeros(shape + (4, 2))
    b[..., 1, 0] = 1.0
    b[..., 3, 1] = v_lin / wheelbase
    return a, b


def _offdiag_masked(mask: torch.Tensor) -> torch.Tensor:
    """[B, 7, 7] float: 1 where i != j and both vehicles are present."""
    m = mask.to(torch.float32)
    eye = torch.eye(K.NUM_VEHICLES, dtype=torch.float32, device=mask.device)
    return m[:, :, None] * m[:, None, :] * (1.0 - eye)


def rollout(x_now, x_prev, C, B_ego, B_surr, u_ego, u_surr, mask, dt: float = K.DT,
            wheelbase: float = K.WHEELBASE):
    """Roll eq. 13 forward n steps.

    x_now, x_prev: [B, 28] stacked states X_t and X_{t-1} (s m, v m/s, y m, psi rad per vehicle).
    C [B, n, 7, 7, 4, 4], B_ego [B, n, 7, 4, 2], B_surr [B, n, 7, 7, 4, 2]: learned blocks (1/s
    times the row unit over the column unit), as the model outputs them.
    u_ego [B, n, 2]: ego controls (a m/s^2, delta_f rad). u_surr [B, n, 6, 2]: SV controls, slot
    order FV..RRV. mask [B, 7] bool.
    Returns X_{t+1..t+n} as [B, n, 28].
    """
    bsz, n = u_ego.shape[0], u_ego.shape[1]
    nv = K.NUM_VEHICLES
    pair = _offdiag_masked(mask)  # [B, 7, 7]
    present = mask.to(torch.float32)  # [B, 7]
    c = C * pair[:, None, :, :, None, None]
    b_surr = B_surr * pair[:, None, :, :, None, None]
    b_surr = b_surr * (torch.arange(nv, device=mask.device) > 0).to(torch.float32)[None, None, None, :, None, None]
    b_ego = B_ego * pair[:, None, :, 0, None, None]  # rows i != 0 present (column 0 is the ego)

    x = x_now.reshape(bsz, nv, 4)
    x_last = x_prev.reshape(bsz, nv, 4)
    a_phys, b_phys = physics_blocks(x[:, :, 1], wheelbase)  # [B, 7, 4, 4], [B, 7, 4, 2]
    out = []
    for k in range(n):
        u_all = torch.cat([u_ego[:, k, None, :], u_surr[:, k]], dim=1) * present[:, :, None]  # [B, 7, 2]
        dx = x - x_last
        rate = torch.einsum("bipq,biq->bip", a_phys, x)
        rate = rate + torch.einsum("bipq,biq->bip", b_phys, u_all)
        rate = rate + torch.einsum("bipq,bq->bip", b_ego[:, k], u_ego[:, k])
        rate = rate + torch.einsum("bijpq,bjq->bip", b_surr[:, k], u_all)
        rate = rate + torch.einsum("bijpq,bjq->bip", c[:, k], dx)
        x_next = x + dt * rate
        out.append(x_next.reshape(bsz, nv * 4))
        x_last, x = x, x_next
    return torch.stack(out, dim=1)


def recover_controls(x_now, x_future, dt: float = K.DT, wheelbase: float = K.WHEELBASE):
    """Controls that make the physics-only model reproduce the speeds and headings of a trajectory.

    x_now [..., 28], x_future [..., n, 28]. Returns [..., n, 7, 2]: for step k,
    a_k = (v_{k+1} - v_k) / dt and
    delta_f,k = clip((psi_{k+1} - psi_k) / dt * (l_f + l_r) / max(v_t, 1 m/s), +-0.5 rad),
    where v_t is the vehicle's CURRENT speed (the linearisation speed of B, eq. 9).
    """
    nv = K.NUM_VEHICLES
    now = x_now.reshape(x_now.shape[:-1] + (1, nv, 4))
    fut = x_future.reshape(x_future.shape[:-1] + (nv, 4))
    seq = torch.cat([now, fut], dim=-3)
    dv = seq[..., 1:, :, 1] - seq[..., :-1, :, 1]
    dpsi = seq[..., 1:, :, 3] - seq[..., :-1, :, 3]
    v_lin = torch.clamp(now[..., 1], min=K.RECOVERY_MIN_SPEED)
    accel = dv / dt
    steer = torch.clamp(dpsi / dt * wheelbase / v_lin, -K.RECOVERY_MAX_STEER, K.RECOVERY_MAX_STEER)
    return torch.stack([accel, steer], dim=-1)
