"""The offline closed loop as one compiled loop over the same functions the nodes run, in
their order (docs/ARCHITECTURE.md); the control law runs on the control ticks from ``k_on``
on (reset on the measured leg at ``k_on``; 0 bar before).  The reference and the encoder noise
are sampled up front, so the loop holds no reference or random-number code; it assumes
finite inputs (ControlLoop's rules for bad inputs run on the object path of
:func:`exo_tools.simulate.run_closed_loop`).
"""
from __future__ import annotations

import numpy as np

from exo_control.common import SAFE_OUTPUT_BAR
from exo_control.pid import pid_reset, pid_update
from exo_control.psmc import psmc_reset, psmc_update
from exo_sim import physics as ph
from exo_sim.jit import compile_plain, njit

from .trajectories import Trajectory, clamp_to_limits, ramp_point, sinusoid_point, step_point

__all__ = ["LAWS", "RECORD", "run_loop", "sample_reference"]

#: Index of the control law in the loop by controller kind.
LAWS = {"psmc": 0, "pid": 1, "pid_antiwindup": 1}
_PSMC, _PID = 0, 1

#: Columns of the record, one row per tick: true state at t_k, encoder view, controller
#: output of the tick (held between control ticks), the command applied over [t_k, t_k+1),
#: proxy position, sliding variable, saturated (0/1).
RECORD = ("q_hip", "q_knee", "w_hip", "w_knee", "qm_hip", "qm_knee", "out_hip", "out_knee",
          "applied_hip", "applied_knee", "proxy_hip", "proxy_knee", "sigma_hip", "sigma_knee",
          "saturated_hip", "saturated_knee")

_psmc_update, _psmc_reset, _pid_update, _pid_reset = map(compile_plain, (psmc_update, psmc_reset,
                                                                      pid_update, pid_reset))


# ---------------------------------------------------------------------- the reference

_TRAJECTORY_LAWS = {sinusoid_point: 0, step_point: 1, ramp_point: 2}
_sinusoid_point, _step_point, _ramp_point, _clamp_to_limits = map(compile_plain, (
    sinusoid_point, step_point, ramp_point, clamp_to_limits))


@njit
def _trajectory_point(law, t, p):
    if law == 0:
        return _sinusoid_point(t, p)
    if law == 1:
        return _step_point(t, p)
    return _ramp_point(t, p)


@njit
def _reference_grid(law, p, limits, t0, h, out):
    for k in range(out.shape[0]):
        x = _clamp_to_limits(_trajectory_point(law, t0 + k * h, p), limits)
        for i in range(6):
            out[k, i] = x[i]


def sample_reference(traj: Trajectory, n: int, step_s: float) -> np.ndarray:
    """(n, 6) samples (q_h, q_k, dq_h, dq_k, ddq_h, ddq_k) of ``traj`` at k·step_s, the
    same floats as ``traj.sample`` there: the analytic trajectories' laws compiled, any other
    trajectory sampled tick by tick."""
    cls = type(traj)
    law = cls._law
    out = np.empty((int(n), 6))
    if cls.sample is Trajectory.sample and cls._eval is Trajectory._eval and law in _TRAJECTORY_LAWS:
        _reference_grid(_TRAJECTORY_LAWS[law], np.asarray(traj._law_args, dtype=float),
                        np.asarray(traj._limits_flat, dtype=float), 0.0, float(step_s), out)
        return out
    for k in range(int(n)):
        q, dq, ddq = traj.sample(k * step_s)
        out[k] = (*q, *dq, *ddq)
    return out


# ---------------------------------------------------------------------- the loop

@njit
def _reset(law, c, q, qr):
    if law == _PSMC:
        return _psmc_reset(c, q, qr, 0.0)[0]
    return _pid_reset(c, q, qr, 0.0)[0]


@njit
def _update(law, c, q, qr, mem):
    if law == _PSMC:
        return _psmc_update(c, q, qr, mem, 1)
    return _pid_update(c, q, qr, mem, 1)


@njit
def _loop(st, line, prm, opt, law, c_hip, c_knee, q_ref, noise, k_on, every, delay, rec):
    """The loop over the rows of ``rec`` (module docstring); returns the number of ticks done
    (fewer than the rows if the plant state became non-finite in the step of that tick)."""
    out_h = out_k = SAFE_OUTPUT_BAR
    px_h = px_k = sg_h = sg_k = 0.0
    sat_h = sat_k = False
    mem_h = mem_k = (0.0, 0.0, 0.0, 0.0)
    pending = np.zeros((max(delay, 1), 2))   # commands not yet applied (0 bar at first)
    slot = 0
    for k in range(rec.shape[0]):
        q_h, q_k, w_h, w_k = st[ph.Q_HIP], st[ph.Q_KNEE], st[ph.W_HIP], st[ph.W_KNEE]
        qm_h = ph.encoder_reading(prm, opt, q_h, noise[k, 0])
        qm_k = ph.encoder_reading(prm, opt, q_k, noise[k, 1])
        if k >= k_on and k % every == 0:
            if k == k_on:   # the start: the controllers reset on the measured leg
                mem_h = _reset(law, c_hip, qm_h, q_ref[k, 0])
                mem_k = _reset(law, c_knee, qm_k, q_ref[k, 1])
            out_h, sat_h, _, sg_h, px_h, mem_h = _update(law, c_hip, qm_h, q_ref[k, 0], mem_h)
            out_k, sat_k, _, sg_k, px_k, mem_k = _update(law, c_knee, qm_k, q_ref[k, 1], mem_k)
        if delay:
            a_h, a_k = pending[slot, 0], pending[slot, 1]
            pending[slot, 0], pending[slot, 1] = out_h, out_k
            slot = (slot + 1) % delay
        else:
            a_h, a_k = out_h, out_k
        row = rec[k]
        row[0], row[1], row[2], row[3], row[4], row[5] = q_h, q_k, w_h, w_k, qm_h, qm_k
        row[6], row[7], row[8], row[9], row[10], row[11] = out_h, out_k, a_h, a_k, px_h, px_k
        row[12], row[13] = sg_h, sg_k
        row[14], row[15] = (1.0 if sat_h else 0.0), (1.0 if sat_k else 0.0)
        x = ph.plant_step(st, line, prm, opt, a_h, a_k)
        total = x[0] + x[1] + x[2] + x[3]
        if total - total != 0.0:
            return k
    return rec.shape[0]


def run_loop(st: np.ndarray, line: np.ndarray, prm: np.ndarray, opt: np.ndarray, kind: str,
             coef_hip: tuple, coef_knee: tuple, q_ref: np.ndarray, noise: np.ndarray,
             k_on: int, every: int, delay: int):
    """Run the compiled loop for n = len(q_ref) ticks from the plant state (st, line), the
    reference ``q_ref`` and encoder noise ``noise`` (n, 2) [rad]: control law ``kind`` (a key
    of :data:`LAWS`) from tick ``k_on`` on (reset there), every ``every`` ticks, each command
    applied ``delay`` ticks later.  Returns (record (n, len(RECORD)), ticks done); ``st`` and
    ``line`` end as the plant's state."""
    n = q_ref.shape[0]
    rec = np.empty((n, len(RECORD)))
    done = _loop(st, line, prm, opt, LAWS[kind], np.asarray(coef_hip, dtype=float),
                 np.asarray(coef_knee, dtype=float), np.ascontiguousarray(q_ref, dtype=float),
                 np.ascontiguousarray(noise, dtype=float), int(k_on), int(every), int(delay), rec)
    return rec, done
