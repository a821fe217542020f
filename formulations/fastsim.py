"""The flown aircraft and its autopilot in compiled code: the fast simulator.

The same point mass as :class:`formulations.plant.PointMass` (written a second time, in
numba, and checked against the Drake diagram: tests/test_autopilot.py) under the
autopilot's law (:func:`formulations.autopilot.command`, the one copy), integrated by
classical RK4 with a fixed step (``substeps`` per sensor tick), every step landing
exactly on each sensor tick and on each stop the flight asks for (a takeover). Its cost
is bounded by construction: (t_stop - t) / step steps.

At each sensor tick (:func:`tick`, shared with the Drake simulator) it logs the sample,
and stops early on an event:

- ``DEPARTED``: airspeed below the stall speed, or the commanded lift needing more than
  C_L,max at the actual dynamic pressure (a stall: a failed flight, judged up to here);
- ``SEEN``: a hidden sphere within the sensing range (its index is returned);
- ``TRACKING``: the position error to the plan above a threshold (when armed).

The state is y = [r (3), v (3), fuel used (1), autopilot integrator (3)].
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

from idto_study.formulations.autopilot import (
    AC_CD1,
    AC_CD2,
    AC_CD3,
    AC_CLMAX,
    AC_ETA,
    AC_G,
    AC_MASS,
    AC_RHO,
    AC_S,
    AC_SFC,
    AC_VSTALL,
    command,
    reference,
)
from idto_study.formulations.plant import DEPARTURE_SPEED

N_Y = 10
NONE, DEPARTED, SEEN, TRACKING, STOPPED = 0, 1, 2, 3, 4


@njit(cache=True)
def wind_at(t, w_dt, w_table, out):
    """The wind at t: the gust table held first-order (clamped at its ends)."""
    n = w_table.shape[0]
    s = t / w_dt
    k = int(math.floor(s))
    if k < 0:
        out[:] = w_table[0]
    elif k >= n - 1:
        out[:] = w_table[n - 1]
    else:
        f = s - k
        for i in range(3):
            out[i] = (1.0 - f) * w_table[k, i] + f * w_table[k + 1, i]


@njit(cache=True)
def plant(y, u, w, ac, mass_factor, drag_factor, dy):
    """The point mass: fill dy[0:7] from state y and commands u in wind w; False if the
    airspeed is below the guard (the integration cannot go on)."""
    va = y[3:6] - w
    speed = math.sqrt(va[0] * va[0] + va[1] * va[1] + va[2] * va[2])
    if speed < DEPARTURE_SPEED * ac[AC_VSTALL]:  # the Drake plant's integration guard
        return False
    xa = va / speed
    ld = -u[5:8]
    ld /= math.sqrt(ld[0] * ld[0] + ld[1] * ld[1] + ld[2] * ld[2])
    ld -= (ld[0] * xa[0] + ld[1] * xa[1] + ld[2] * xa[2]) * xa
    ld /= math.sqrt(ld[0] * ld[0] + ld[1] * ld[1] + ld[2] * ld[2])
    qs = 0.5 * ac[AC_RHO] * speed * speed * ac[AC_S]
    cl = u[1] / qs
    drag = drag_factor * qs * ((ac[AC_CD1] * cl + ac[AC_CD2]) * cl + ac[AC_CD3])
    m = ac[AC_MASS] * mass_factor
    for i in range(3):
        dy[i] = y[3 + i]
        dy[3 + i] = ((u[0] - drag) * xa[i] + u[1] * ld[i]) / m
    dy[5] += ac[AC_G]
    dy[6] = u[0] * speed * ac[AC_SFC] / ac[AC_ETA]
    return True


@njit(cache=True)
def _rhs(t, y, coef, t_f, origin, ac, lim, gains, mass_factor, drag_factor, w_dt, w_table,
         u, w, dy):
    command(y[0:3], y[3:6], y[7:10], t - origin, coef, t_f, ac, lim, gains, u, dy[7:10])
    wind_at(t, w_dt, w_table, w)
    return plant(y, u, w, ac, mass_factor, drag_factor, dy)


@njit(cache=True)
def tick(y, u, w, t, coef, t_f, origin, ac, centres, radii, seen, sensing, track_limit):
    """The sensor tick's test: (event, sphere index) at state y with commands u."""
    va = y[3:6] - w
    speed = math.sqrt(va[0] * va[0] + va[1] * va[1] + va[2] * va[2])
    cl = u[1] / (0.5 * ac[AC_RHO] * speed * speed * ac[AC_S])
    if speed < ac[AC_VSTALL] or cl > ac[AC_CLMAX] * (1.0 + 1e-9):
        return DEPARTED, -1
    for k in range(radii.shape[0]):
        if not seen[k]:
            d = math.sqrt((y[0] - centres[k, 0]) ** 2 + (y[1] - centres[k, 1]) ** 2
                          + (y[2] - centres[k, 2]) ** 2) - radii[k]
            if d <= sensing:
                return SEEN, k
    if track_limit > 0.0:
        rr = np.empty(3)
        vr = np.empty(3)
        ar = np.empty(3)
        reference(coef, t_f, t - origin, rr, vr, ar)
        e = math.sqrt((rr[0] - y[0]) ** 2 + (rr[1] - y[1]) ** 2 + (rr[2] - y[2]) ** 2)
        if e > track_limit:
            return TRACKING, -1
    return NONE, -1


@njit(cache=True)
def advance(y, t, t_stop, tick_dt, substeps, coef, t_f, origin, ac, lim, gains, mass_factor,
            drag_factor, w_dt, w_table, centres, radii, seen, sensing, track_limit,
            log_t, log_y, log_u, log_w, n_log):
    """Fly from t to t_stop (in place on y); returns (t reached, event, sphere index,
    samples logged). Logs at every sensor tick while ``n_log`` < the log's length."""
    u = np.empty(8)
    w = np.empty(3)
    k1 = np.empty(N_Y)
    k2 = np.empty(N_Y)
    k3 = np.empty(N_Y)
    k4 = np.empty(N_Y)
    yt = np.empty(N_Y)
    h_max = tick_dt / substeps
    while t < t_stop - 1e-12:
        k_next = math.floor(t / tick_dt + 1e-9) + 1
        t_tick = k_next * tick_dt
        t_to = min(t_tick, t_stop)
        n = max(1, int(math.ceil((t_to - t) / h_max - 1e-9)))
        h = (t_to - t) / n
        for j in range(n):
            ts = t + j * h
            ok = _rhs(ts, y, coef, t_f, origin, ac, lim, gains, mass_factor, drag_factor,
                      w_dt, w_table, u, w, k1)
            yt[:] = y + 0.5 * h * k1
            ok = ok and _rhs(ts + 0.5 * h, yt, coef, t_f, origin, ac, lim, gains, mass_factor,
                             drag_factor, w_dt, w_table, u, w, k2)
            yt[:] = y + 0.5 * h * k2
            ok = ok and _rhs(ts + 0.5 * h, yt, coef, t_f, origin, ac, lim, gains, mass_factor,
                             drag_factor, w_dt, w_table, u, w, k3)
            yt[:] = y + h * k3
            ok = ok and _rhs(ts + h, yt, coef, t_f, origin, ac, lim, gains, mass_factor,
                             drag_factor, w_dt, w_table, u, w, k4)
            if not ok:
                return ts, DEPARTED, -1, n_log
            y += (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
        t = t_to
        if abs(t - t_tick) < 1e-9:
            t = t_tick
            _rhs(t, y, coef, t_f, origin, ac, lim, gains, mass_factor, drag_factor, w_dt,
                 w_table, u, w, k1)
            if n_log < log_t.shape[0]:
                log_t[n_log] = t
                log_y[n_log] = y
                log_u[n_log] = u
                log_w[n_log] = w
                n_log += 1
            ev, idx = tick(y, u, w, t, coef, t_f, origin, ac, centres, radii, seen, sensing,
                           track_limit)
            if ev != NONE:
                return t, ev, idx, n_log
    return t, NONE, -1, n_log


@njit(cache=True)
def acceleration(y, t, coef, t_f, origin, ac, lim, gains, mass_factor, drag_factor, w_dt, w_table):
    """The flown acceleration at (t, y) under the autopilot (the replan's start a_s)."""
    u = np.empty(8)
    w = np.empty(3)
    dy = np.empty(N_Y)
    _rhs(t, y, coef, t_f, origin, ac, lim, gains, mass_factor, drag_factor, w_dt, w_table, u, w, dy)
    return dy[3:6].copy()

