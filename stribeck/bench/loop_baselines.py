"""The two baselines of ``stribeck bench``; run as ``NUMBA_DISABLE_JIT=1 python -m
stribeck.bench.loop_baselines N_PYTHON N_CONTROL`` so that every step function is plain Python.
Prints one JSON line: wall times [s] and the velocity trajectories [rps]."""

import json
import sys
import time

import control as ct
import numpy as np

from stribeck.bench.loop import _nfl_loop
from stribeck.core.control.nfl import nfl_step
from stribeck.core.network.model import f_hat
from stribeck.core.rig import rig_step


def main(n_py: int, n_ct: int) -> dict:
    loop = _nfl_loop()
    t0 = time.perf_counter()
    tr = loop.run(n_py)
    t_py = time.perf_counter() - t0

    fp, plant, cp, W1, W2 = loop._fp, loop._plant, loop._cp, loop._W1, loop._W2

    def update(t, x, u, params):
        """x = [theta, omega, omega_prev]; u = [omega_ref, d omega_ref/dt, theta_ref]."""
        theta, omega, omega_prev = x
        fh = f_hat(omega, omega_prev, W1, W2)
        uc = nfl_step(u[0] - omega, u[2] - theta, u[1], fh, cp[0], cp[4], cp[5], cp[6])
        th_n, w_n, _ = rig_step(theta, omega, uc, fp, plant)
        return [th_n, w_n, omega]

    dt = loop.config.rig.dt_s
    sys_ = ct.nlsys(update, None, inputs=3, states=3, outputs=3, dt=dt)
    T = np.arange(n_ct) * dt
    U = np.stack(loop.config.reference.sample(T))
    t0 = time.perf_counter()
    resp = ct.input_output_response(sys_, T, U, X0=[0.0, 0.0, 0.0])
    t_ct = time.perf_counter() - t0
    return {"py_s": t_py, "ct_s": t_ct, "omega_py": tr["omega"][:n_ct].tolist(), "omega_ct": resp.states[1].tolist()}


if __name__ == "__main__":
    print(json.dumps(main(int(sys.argv[1]), int(sys.argv[2]))))
