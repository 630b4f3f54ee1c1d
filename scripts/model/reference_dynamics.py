"""Plain-numpy reference of eq. 13, written independently of dynamics.py for the shared fixture.

It assembles the full stacked matrices of eqs. 14-17 (28x28 A, 28x14 Bego, 28x14 Bsurr,
28x28 C) for one scene, step by step, with explicit loops, and multiplies them out in float64.
"""

import numpy as np

NV = 7
L_F = 1.4
L_R = 1.4


def stacked_matrices(speeds, c_blocks, b_ego_blocks, b_surr_blocks, mask, l_f=L_F, l_r=L_R):
    """Script A (28x28), Bego (28x14), Bsurr (28x14), C (28x28) of eqs. 14-17 for one step.

    speeds: 7 linearisation speeds (m/s). c_blocks [7][7] 4x4, b_ego_blocks [7] 4x2,
    b_surr_blocks [7][7] 4x2 (learned parts; diagonal / physics places and masked rows and
    columns are not read). mask: 7 bools.
    """
    A = np.zeros((28, 28))
    Bego = np.zeros((28, 14))
    Bsurr = np.zeros((28, 14))
    C = np.zeros((28, 28))
    for i in range(NV):
        r = slice(4 * i, 4 * i + 4)
        Ai = np.zeros((4, 4))
        Ai[0, 1] = 1.0
        Ai[2, 3] = speeds[i]
        Bi = np.zeros((4, 2))
        Bi[1, 0] = 1.0
        Bi[3, 1] = speeds[i] / (l_f + l_r)
        A[r, r] = Ai
        if i == 0:
            Bego[r, 0:2] = Bi
        else:
            Bsurr[r, 2 * i:2 * i + 2] = Bi
        if not mask[i]:
            continue
        if i != 0:
            Bego[r, 0:2] = np.asarray(b_ego_blocks[i], dtype=float)
        for j in range(NV):
            if j == i or not mask[j]:
                continue
            C[r, 4 * j:4 * j + 4] = np.asarray(c_blocks[i][j], dtype=float)
            if j != 0:
                Bsurr[r, 2 * j:2 * j + 2] = np.asarray(b_surr_blocks[i][j], dtype=float)
    return A, Bego, Bsurr, C


def rollout(x_now, x_prev, c_seq, b_ego_seq, b_surr_seq, u_ego_seq, u_surr_seq, mask, dt=0.2,
            l_f=L_F, l_r=L_R):
    """X_{t+1..t+n} (n x 28) by eq. 13 with speeds linearised at X_t.

    u_surr_seq[k] holds 6 SV controls (FV..RRV); masked SVs' controls are taken as zero.
    """
    x_now = np.asarray(x_now, dtype=float)
    x_prev = np.asarray(x_prev, dtype=float)
    speeds = [x_now[4 * i + 1] for i in range(NV)]
    eye = np.eye(28)
    xs = []
    x, x_last = x_now, x_prev
    for k in range(len(u_ego_seq)):
        A, Bego, Bsurr, C = stacked_matrices(speeds, c_seq[k], b_ego_seq[k], b_surr_seq[k], mask, l_f, l_r)
        U_ego = np.zeros(14)
        U_ego[0:2] = u_ego_seq[k]
        U_surr = np.zeros(14)
        for i in range(1, NV):
            if mask[i]:
                U_surr[2 * i:2 * i + 2] = u_surr_seq[k][i - 1]
        x_next = (A * dt + eye) @ x + Bego * dt @ U_ego + Bsurr * dt @ U_surr + C * dt @ (x - x_last)
        xs.append(x_next)
        x_last, x = x, x_next
    return np.array(xs)
