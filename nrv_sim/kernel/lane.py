"""The per-lane loop and the compiled entry points: a lane is stepped (step, error control,
events, outputs) until it reaches something only Python may handle; :func:`advance` runs the
selected lanes in parallel (``prange``; a lane is computed by one thread alone, so the result is the
same bit for bit for any number of threads), :func:`advance_serial` on one thread, :func:`aux_at`
evaluates the right-hand side at given states."""
from __future__ import annotations

import numpy as np
from numba import njit, prange

from .events import crossed, graze, locate
from .layout import (B_DONE, B_K1_OK, B_PEAK, F_C_AX, F_C_QDOT, F_CMD_CD, F_CMD_SEP, F_H, F_K1, F_LEVEL, F_MAX_AX,
                     F_MAX_AX_CANOPY, F_MAX_Q, F_SFLT, F_T, F_T_ARM, F_T_OUT, F_T_SEP, F_T_STOP, F_TCLK, F_DSCALE, F_Y, I_ARM_MODE,
                     I_DIREC, I_EV_FLAG, I_OUT_K, I_OUT_N, I_REASON, I_REC_N, I_RHS, I_SINT, I_STEPS, S_AREA, S_FILL_STEP, S_M_NOSE,
                     S_MASS, S_T_DFILL, S_T_DLS, S_T_MFILL, S_T_MLS, A_AX, A_Q, A_QDOT, C_ATOL0, C_ATOL1, C_ATOL2, C_ATOL3, C_GRAZE, C_GROUND, C_KINK_STEPS, C_MAX_STEP, C_OUT_DT,
                     C_OUT_INTERP, C_RECORD, C_RTOL, C_S_NOSE, C_STOP, C_T_UNTIL, EV_ARMED, EV_CHUTE, EV_PEAK_Q, EV_SEPARATION, JIT, STOP_SEPARATION, N_AUX, PH_DROGUE, PH_FULL, PH_NOSE, R_DONE, R_ERROR, R_GSWITCH,
                     R_BUFFER, R_COMMAND, R_JUMP, R_PEAK_Q, R_SAMPLE, R_TIME, R_TOUCHDOWN, TIME_TOL_S)
from .outputs import after_step, dense_outputs
from .physics import lane_params, rhs
from .tables import kink_times, prefetch_stages
from .rules import next_breakpoint
from .sampling import quiet_sample
from .staging import commit_lane, event_row, jettison_lane
from .step import dp_step
from .tableau import error_norm, step_factor
from .timing import fire_times

#: a kink closer than this fraction of the step ahead stays inside the step (no sliver steps)
KINK_MIN_FRAC = 0.02


@njit(inline="always", **JIT)
def first_stage(i, t0, y0, need_qdot, lp, P, c, atm, aero_full, aero_nose, dyq, auxq, k1, k1_ok, c_ax, c_qdot, n_rhs):
    """The right-hand side at lane i's point (t0, y0): the next step's first stage (the FSAL cache
    k1, A_x and dq/dt there); False when the point left the model (a non-finite q)."""
    rhs(t0, y0[0], y0[1], y0[2], lp, P, c, atm, aero_full, aero_nose, dyq, auxq, need_qdot)
    n_rhs[i] += 1
    for s in range(4):
        k1[s, i] = dyq[s]
    k1_ok[i] = True
    c_ax[i] = auxq[A_AX]
    c_qdot[i] = auxq[A_QDOT]
    return auxq[A_Q] == auxq[A_Q]


@njit(**JIT)
def advance_lane(i, t, y, h, k1, k1_ok, c_ax, c_qdot, phase, done, peak_found, mass, area, dscale, t_dls, t_dfill, t_mls, t_mfill, fill_step, t_arm, t_sep, level, direc, t_stop, cmd_sep, cmd_cd, m_nose, evbuf, ev_flag, arm_mode, tclk, sint, sflt, nbuf, hkind, hoff, P, c, atm, aero_full, aero_nose, max_ax, max_ax_canopy, max_q, t_out, out_k, outbuf, out_n, recbuf, rec_n, n_steps, n_rhs):
    """Advance lane i until it must go back to Python; returns the reason (R_*). The lane's
    scratch arrays are made here, the loop is :func:`lane_loop`'s."""
    return lane_loop(i, t, y, h, k1, k1_ok, c_ax, c_qdot, phase, done, peak_found, mass, area, dscale, t_dls, t_dfill, t_mls, t_mfill, fill_step, t_arm, t_sep, level, direc, t_stop, cmd_sep, cmd_cd, m_nose, evbuf, ev_flag, arm_mode, tclk, sint, sflt, nbuf, hkind, hoff, P, c, atm, aero_full, aero_nose, max_ax, max_ax_canopy, max_q, t_out, out_k, outbuf, out_n, recbuf, rec_n, n_steps, n_rhs, np.empty((7, 4)), np.empty((7, 4)), np.empty(4), np.empty(4), np.empty(4),
                     np.empty(4), np.empty(4), np.empty(4), np.empty(N_AUX), np.empty(N_AUX), np.empty(4))


#: compiled without numba's reference counting (``_nrt=False``): the loop allocates nothing, and
#: the counts numba keeps on every array an inlined function takes, in branching code its pruning
#: cannot pair up, are atomic operations in every right-hand side (numba issue 2350). The arrays are
#: its caller's, alive for the whole call. So are the step's (:func:`.step.dp_step`) and the
#: right-hand side's own (:data:`.physics.rhs`)
@njit(_nrt=False, **JIT)
def lane_loop(i, t, y, h, k1, k1_ok, c_ax, c_qdot, phase, done, peak_found, mass, area, dscale, t_dls, t_dfill, t_mls, t_mfill, fill_step, t_arm, t_sep, level, direc, t_stop, cmd_sep, cmd_cd, m_nose, evbuf, ev_flag, arm_mode, tclk, sint, sflt, nbuf, hkind, hoff, P, c, atm, aero_full, aero_nose, max_ax, max_ax_canopy, max_q, t_out, out_k, outbuf, out_n, recbuf, rec_n, n_steps, n_rhs, k, kl, ytmp, y0, y1, ys, yq, err, aux, auxq, dyq):
    """:func:`advance_lane`'s loop on its scratch arrays (``k``, ``kl``: stages (7, 4); ``ytmp``,
    ``y0``, ``y1``, ``ys``, ``yq``, ``err``, ``dyq``: states (4,); ``aux``, ``auxq``: (N_AUX,))."""
    atol = (c[C_ATOL0], c[C_ATOL1], c[C_ATOL2], c[C_ATOL3])
    rtol = c[C_RTOL]
    ground = c[C_GROUND]
    out_dt = c[C_OUT_DT]
    interp = c[C_OUT_INTERP] != 0.0
    record = c[C_RECORD] != 0.0
    out_cap = outbuf.shape[1]
    rec_cap = recbuf.shape[1]
    t_until = c[C_T_UNTIL]
    lp = lane_params(i, phase, mass, area, dscale, t_dls, t_dfill, t_mls, t_mfill, t_arm, t_sep, level, hkind, hoff)
    while True:
        if done[i]:
            return R_DONE
        t0 = t[i]
        # the timer's committed commands, due now (kernel.staging): executed here, state recorded
        if cmd_sep[i] - t0 <= TIME_TOL_S:
            cmd_sep[i] = np.inf
            if phase[i] == PH_FULL:
                jettison_lane(i, phase, mass, area, m_nose, c[C_S_NOSE])
                k1_ok[i] = False
                # the event's state is the nose section's before the separation time is set (as
                # the Python path records it); the steps after it see the separation time
                lp = lane_params(i, phase, mass, area, dscale, t_dls, t_dfill, t_mls, t_mfill, t_arm, t_sep, level, hkind, hoff)
                event_row(i, EV_SEPARATION, t0, y, lp, P, c, atm, aero_full, aero_nose, evbuf, ev_flag, dyq, auxq)
                n_rhs[i] += 1
                if t_sep[i] != t_sep[i]:
                    t_sep[i] = t0
                lp = lane_params(i, phase, mass, area, dscale, t_dls, t_dfill, t_mls, t_mfill, t_arm, t_sep, level, hkind, hoff)
                if c[C_STOP] == STOP_SEPARATION:
                    done[i] = True
                    return R_COMMAND
                if cmd_cd[i] == np.inf:
                    return R_COMMAND    # the timer's next command is Python's: tell the timer first
            continue
        if cmd_cd[i] - t0 <= TIME_TOL_S:
            cmd_cd[i] = np.inf
            if phase[i] < PH_DROGUE:
                event_row(i, EV_CHUTE, t0, y, lp, P, c, atm, aero_full, aero_nose, evbuf, ev_flag, dyq, auxq)
                n_rhs[i] += 1
                done[i] = True          # committed only for a flight that ends at the command
                return R_COMMAND
            continue
        # the accelerometer's next sample (kernel.sampling): a quiet one taken here, any other the
        # switch's (Python's)
        t_samp = np.inf
        if sint[0, i] != 0:
            t_samp = (sint[1, i] + 1) / sflt[0, i]
            if t_samp - t0 <= TIME_TOL_S:
                kk = sint[1, i] + 1
                z = 0.0
                if sflt[2, i] > 0.0:
                    off = kk - sint[3, i]
                    if off < 0 or off >= nbuf.shape[1]:
                        return R_SAMPLE         # a draw beyond the switch's block: the switch's sample
                    z = nbuf[sint[2, i], off]
                for s in range(4):
                    y0[s] = y[s, i]
                # the evaluation at the sample is the next step's first stage (as after a time stop;
                # a sample handed back is evaluated again there, to the same values)
                ok = first_stage(i, t0, y0, phase[i] == PH_FULL and not peak_found[i], lp, P, c, atm, aero_full,
                                 aero_nose, dyq, auxq, k1, k1_ok, c_ax, c_qdot, n_rhs)
                if not (ok and quiet_sample(c_ax[i], sflt[1, i], sflt[2, i], z, sflt[3, i], False)):
                    return R_SAMPLE
                sint[1, i] = kk
                continue
        sep = phase[i] >= PH_NOSE
        t_ext = min(min(t_stop[i], t_until), min(cmd_sep[i], cmd_cd[i]))
        t_bp = next_breakpoint(hkind[i], hoff[i], P, t0, sep, t_arm[i], t_sep[i], level[i])
        tn = min(min(t_ext, t_bp), t_samp)
        if tn - t0 <= TIME_TOL_S:
            if t_ext - t0 <= TIME_TOL_S:
                return R_TIME
            # a breakpoint of the rule: the step sequence restarts here; a jump of A_x through
            # the watch level at this instant is a crossing (the timer must hear of it)
            k1_ok[i] = False
            t[i] = t_bp if t_bp > t0 else t0
            if direc[i] != 0:
                for s in range(4):
                    y0[s] = y[s, i]
                rhs(t[i] - 1e-9, y0[0], y0[1], y0[2], lp, P, c, atm, aero_full, aero_nose, dyq, auxq, False)
                axl = auxq[A_AX]
                rhs(t[i], y0[0], y0[1], y0[2], lp, P, c, atm, aero_full, aero_nose, dyq, auxq, False)
                n_rhs[i] += 2
                if crossed(axl - level[i], auxq[A_AX] - level[i], float(direc[i])):
                    return R_JUMP
            continue
        if interp and out_n[i] + 2 + int((min(h[i], c[C_MAX_STEP]) + TIME_TOL_S) / out_dt) >= out_cap:
            if out_n[i] > 0:
                return R_BUFFER
        if record and rec_n[i] + 2 >= rec_cap:
            return R_BUFFER
        hh = min(min(h[i], c[C_MAX_STEP]), tn - t0)
        hh = min(hh, fill_step[i])
        lands = hh >= tn - t0
        if lands:
            hh = tn - t0
        for s in range(4):
            y0[s] = y[s, i]
        need_qdot = phase[i] == PH_FULL and not peak_found[i]
        if not k1_ok[i]:
            if not first_stage(i, t0, y0, need_qdot, lp, P, c, atm, aero_full, aero_nose, dyq, auxq, k1, k1_ok, c_ax,
                               c_qdot, n_rhs):
                return R_ERROR
        # a kink of the aero tables ahead within the step: the step ends there (predicted), so
        # that no step straddles one in its middle (the rejections it would cost); a kink just
        # ahead (closer than KINK_MIN_FRAC of the step) is left inside, at its start
        kink = False
        if c[C_KINK_STEPS] >= 0.0:
            d1, d2 = kink_times(y0[0], y0[1], k1[0, i], k1[1, i], sep, dscale[i], c, atm, aero_full, aero_nose)
            if d1 < KINK_MIN_FRAC * hh:
                d1 = d2
            if d1 < hh:
                hh = d1
                lands = False
                kink = True
        # the atmosphere rows the step's stages will read, asked for now (a hint, no value changes):
        # measured 0.264 -> 0.230 ms of kernel per lone flight, 4-5 % at 100 lanes (docs/kernel.md)
        prefetch_stages(y0[0], hh * k1[0, i], c, atm)
        for s in range(4):
            k[0, s] = k1[s, i]
        dp_step(t0, y0, hh, k, ytmp, y1, err, lp, P, c, atm, aero_full, aero_nose, aux, need_qdot)
        n_rhs[i] += 6
        n_steps[i] += 1
        en = error_norm(err, y0, y1, atol, rtol)
        if not (en == en):
            return R_ERROR
        ok = en <= 1.0
        newh = hh * step_factor(en, ok)
        if ok and (lands or kink):
            h[i] = max(newh, h[i])
        else:
            h[i] = newh
        if not ok:
            continue
        # ---------------------------------------------------------- state events over the step
        s_ev = np.inf
        which = 0
        d_sw = float(direc[i])
        if d_sw != 0.0:
            lvl = level[i]
            g0 = c_ax[i] - lvl
            g1 = aux[A_AX] - lvl
            g1, hb, nr = graze(d_sw, g0, g1, hh, t0, y0, k, yq, dyq, auxq, lvl, c[C_GRAZE], lp, P, c, atm, aero_full,
                               aero_nose)
            n_rhs[i] += nr
            if crossed(g0, g1, d_sw):
                s_loc, nr = locate(np.int64(R_GSWITCH), t0, y0, hb, g0, g1, k, kl, ytmp, ys, err, lp, P, c, atm, aero_full,
                                    aero_nose, auxq)
                n_rhs[i] += nr
                if s_loc < s_ev:
                    s_ev, which = s_loc, R_GSWITCH
        g0 = y0[0] - ground
        g1 = y1[0] - ground
        if crossed(g0, g1, -1.0):
            s_loc, nr = locate(np.int64(R_TOUCHDOWN), t0, y0, hh, g0, g1, k, kl, ytmp, ys, err, lp, P, c, atm, aero_full,
                                aero_nose, auxq)
            n_rhs[i] += nr
            if s_loc < s_ev:
                s_ev, which = s_loc, R_TOUCHDOWN
        if need_qdot:
            g0 = c_qdot[i]
            g1 = aux[A_QDOT]
            if crossed(g0, g1, -1.0):
                s_loc, nr = locate(np.int64(R_PEAK_Q), t0, y0, hh, g0, g1, k, kl, ytmp, ys, err, lp, P, c, atm, aero_full,
                                    aero_nose, auxq)
                n_rhs[i] += nr
                if s_loc < s_ev:
                    s_ev, which = s_loc, R_PEAK_Q
        if which == 0:
            t1 = tn if lands else t0 + hh
            if interp:
                n_rhs[i] += dense_outputs(i, t0, t1, hh, y0, k, yq, dyq, auxq, lp, P, c, atm, aero_full, aero_nose, t_out, out_k, outbuf, out_n)
            t[i] = t1
            for s in range(4):
                y[s, i] = y1[s]
                k1[s, i] = k[6, s]
            c_ax[i] = aux[A_AX]
            c_qdot[i] = aux[A_QDOT]
            after_step(i, t1, y1, aux, phase, mass, area, max_ax, max_ax_canopy, max_q, record, recbuf, rec_n)
            continue
        # the step to the event
        # no dq/dt at the event's end: ``need_qdot and False`` is a bool, not the literal False, so
        # this step runs the main step's compiled dp_step instead of a second specialization
        dp_step(t0, y0, s_ev, kl, ytmp, ys, err, lp, P, c, atm, aero_full, aero_nose, aux, need_qdot and False)
        n_rhs[i] += 6
        if interp:
            n_rhs[i] += dense_outputs(i, t0, t0 + s_ev, s_ev, y0, kl, yq, dyq, auxq, lp, P, c, atm, aero_full, aero_nose, t_out, out_k, outbuf, out_n)
        t[i] = t0 + s_ev
        for s in range(4):
            y[s, i] = ys[s]
        k1_ok[i] = False
        after_step(i, t[i], ys, aux, phase, mass, area, max_ax, max_ax_canopy, max_q, record, recbuf, rec_n)
        if which == R_PEAK_Q:
            # nothing for Python to decide: recorded (Python logs it after the call), and on
            peak_found[i] = True
            event_row(i, EV_PEAK_Q, t[i], y, lp, P, c, atm, aero_full, aero_nose, evbuf, ev_flag, dyq, auxq)
            n_rhs[i] += 1
            continue
        if which == R_GSWITCH and arm_mode[i] != 0 and direc[i] > 0:
            # the arming protocol as data (kernel.timing): this rising crossing closes the switch
            # and arms the timer here; the deadlines are the timer's own function. The event's
            # state is taken before the arming time is set (as the Python path records it)
            arm_mode[i] = 0
            direc[i] = 0
            event_row(i, EV_ARMED, t[i], y, lp, P, c, atm, aero_full, aero_nose, evbuf, ev_flag, dyq, auxq)
            n_rhs[i] += 1
            t_arm[i] = t[i]
            due = fire_times(t[i], tclk[0, i], tclk[1, i], tclk[2, i], tclk[3, i])
            commit_lane(i, due[2], due[3], phase, c, cmd_sep, cmd_cd)
            lp = lane_params(i, phase, mass, area, dscale, t_dls, t_dfill, t_mls, t_mfill, t_arm, t_sep, level, hkind, hoff)
            continue
        return which


@njit(inline="always", **JIT)
def lane_rows(fb, ib, bb, sb, phase, evbuf, nbuf, hkind, hoff, P, c, atm, aero_full, aero_nose, outbuf, recbuf):
    """The arguments of :func:`advance_lane` after the lane, from a flight's blocks (``fb``
    floats, ``ib`` integers, ``bb`` flags, ``sb`` staging floats; rows: kernel.layout F_*, I_*,
    B_*, S_*) and its other arrays: rows of the blocks (views, no copy)."""
    return (fb[F_T], fb[F_Y:F_Y + 4], fb[F_H], fb[F_K1:F_K1 + 4], bb[B_K1_OK], fb[F_C_AX], fb[F_C_QDOT], phase,
            bb[B_DONE], bb[B_PEAK], sb[S_MASS], sb[S_AREA], fb[F_DSCALE], sb[S_T_DLS], sb[S_T_DFILL], sb[S_T_MLS],
            sb[S_T_MFILL], sb[S_FILL_STEP], fb[F_T_ARM], fb[F_T_SEP], fb[F_LEVEL], ib[I_DIREC], fb[F_T_STOP],
            fb[F_CMD_SEP], fb[F_CMD_CD], sb[S_M_NOSE], evbuf, ib[I_EV_FLAG], ib[I_ARM_MODE], fb[F_TCLK:F_TCLK + 4],
            ib[I_SINT:I_SINT + 4], fb[F_SFLT:F_SFLT + 4], nbuf, hkind, hoff, P, c, atm, aero_full, aero_nose,
            fb[F_MAX_AX:F_MAX_AX + 4], fb[F_MAX_AX_CANOPY:F_MAX_AX_CANOPY + 4], fb[F_MAX_Q], fb[F_T_OUT], ib[I_OUT_K],
            outbuf, ib[I_OUT_N], recbuf, ib[I_REC_N], ib[I_STEPS], ib[I_RHS])


@njit(parallel=True, **JIT)
def advance(idx, fb, ib, bb, sb, phase, evbuf, nbuf, hkind, hoff, P, c, atm, aero_full, aero_nose, outbuf, recbuf):
    """Advance the lanes ``idx`` (in parallel) until each must go back to Python; the lane's row of
    ``ib[I_REASON]`` says why (R_*). The flight's per-lane quantities come as its blocks
    (:func:`lane_rows`), read here by row."""
    rows = lane_rows(fb, ib, bb, sb, phase, evbuf, nbuf, hkind, hoff, P, c, atm, aero_full, aero_nose, outbuf, recbuf)
    reason = ib[I_REASON]
    for j in prange(idx.shape[0]):
        i = idx[j]
        reason[i] = advance_lane(i, *rows)


@njit(**JIT)
def advance_serial(idx, fb, ib, bb, sb, phase, evbuf, nbuf, hkind, hoff, P, c, atm, aero_full, aero_nose, outbuf, recbuf):
    """:func:`advance` on one thread (small batches: no thread start-up; the same result)."""
    rows = lane_rows(fb, ib, bb, sb, phase, evbuf, nbuf, hkind, hoff, P, c, atm, aero_full, aero_nose, outbuf, recbuf)
    reason = ib[I_REASON]
    for j in range(idx.shape[0]):
        i = idx[j]
        reason[i] = advance_lane(i, *rows)


@njit(**JIT)
def aux_at(idx, t_eval, y, phase, mass, area, dscale, t_dls, t_dfill, t_mls, t_mfill, t_arm, t_sep, level, hkind, hoff, P, c, atm, aero_full, aero_nose, need_qdot, dy_out, out):
    """Derivatives and auxiliary quantities of lanes idx at (t_eval[j], y[:, j]) into dy_out[:, j]
    and out[j, :] (y holds the states of the lanes idx, in that order)."""
    dy = np.empty(4)
    aux = np.empty(N_AUX)
    for j in range(idx.shape[0]):
        lp = lane_params(idx[j], phase, mass, area, dscale, t_dls, t_dfill, t_mls, t_mfill, t_arm, t_sep, level, hkind, hoff)
        rhs(t_eval[j], y[0, j], y[1, j], y[2, j], lp, P, c, atm, aero_full, aero_nose, dy, aux, need_qdot)
        for s in range(4):
            dy_out[s, j] = dy[s]
        for a in range(N_AUX):
            out[j, a] = aux[a]
