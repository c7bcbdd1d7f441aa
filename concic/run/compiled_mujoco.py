"""The compiled closed loop's block kernel for the MuJoCo plant (``concic.run.compiled_loop``).

Apart from the loop's other kernels because it calls the MuJoCo plant's step loop: a run on
an analytical plant never imports MuJoCo.
"""

from __future__ import annotations

from concic.core.jit import kernel
from concic.plants.mujoco import plant as mj
from concic.run.compiled_loop import BLOCK_LIMIT, P_N_SUB, P_SPEED_REF, end_step, law_command

MUJOCO_BLOCK_SIGNATURE = (
    "i8, i8, i8, i8, i8, i8[:, ::1], f8[:, ::1], f8[::1], i8[::1], f8[::1], f8[::1], "
    "f8[::1], f8[::1], f8[::1], f8[::1], f8[:, ::1], f8[:, ::1], f8[:, ::1], f8[:, ::1], "
    "f8[:, ::1], f8[:, ::1], i4[:], f8[:, ::1], i8[::1], i8[::1], f8, b1, "
    "f8[::1], f8[:, ::1], f8[::1], f8[::1], f8[::1], const f8[:, ::1], b1, "
    "f8[::1], f8[::1], f8[:, ::1], f8[:, ::1]"
)


@kernel(aot=MUJOCO_BLOCK_SIGNATURE)
def mujoco_block(
    n_max,
    step1_address,
    step2_address,
    model_ptr,
    data_ptr,
    itab,
    ftab,
    s,
    btab,
    ctl,
    z,
    qpos,
    qvel,
    ctrl,
    sensordata,
    xpos,
    xipos,
    xmat,
    cvel,
    subtree_com,
    xfrc,
    warn,
    wout,
    front_act,
    rear_act,
    steer_limit,
    tyre_forces,
    grid,
    law_rows,
    law,
    nodes,
    weights,
    table,
    closed,
    loop,
    obs,
    rows,
    records,
):
    """Up to ``n_max`` control steps of the MuJoCo plant (module docstring); returns (control
    steps done, why the block ended, physics steps of a failed step, the plant's status)."""
    n_sub = int(loop[P_N_SUB])
    for k in range(n_max):
        front, rear = law_command(grid, law_rows, law, nodes, weights, table, closed, obs)
        speed = loop[P_SPEED_REF]
        mj.apply_steer_speed(
            ctrl, ctl, front_act, rear_act, steer_limit, tyre_forces, front, rear, speed
        )
        out = rows[k * n_sub : (k + 1) * n_sub]
        done, status = mj.run_steps(
            n_sub,
            step1_address,
            step2_address,
            model_ptr,
            data_ptr,
            itab,
            ftab,
            s,
            btab,
            ctl,
            z,
            qpos,
            qvel,
            ctrl,
            sensordata,
            xpos,
            xipos,
            xmat,
            cvel,
            subtree_com,
            xfrc,
            warn,
            wout,
            out,
            True,
        )
        ok = status == mj.STATUS_OK
        end = end_step(ok, done, status, k, table, closed, loop, obs, out, records[k], front, rear)
        if end[1] != BLOCK_LIMIT:
            return end
    return n_max, BLOCK_LIMIT, 0, 0
