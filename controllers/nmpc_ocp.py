"""The NMPC's optimal control problem: its casadi build and its solvers (:class:`NMPCProblem`).

Single shooting over the route model (:class:`mrinav.controllers.model.RouteModel`): the
OCP's parameters, residuals (least squares), lumen constraints and bounds
(:meth:`NMPCProblem._build`), the real-time iteration through casadi's function buffers
(:meth:`NMPCProblem._build_rti`, :meth:`NMPCProblem._solve_rti`) or casadi's ``sqpmethod``
/ ipopt, and the acceptance of a solution. A mixin of :class:`mrinav.controllers.nmpc.NMPC`
(it reads the controller's settings, model and control blocks).
"""

from __future__ import annotations

import contextlib
import math
import os
import sys

import numpy as np

from .model import ca, route_slots, select_slot

#: Stand-in for an infinite bound in the QP.
BIG = 1e20


@contextlib.contextmanager
def _quiet_stdout():
    """Silence the C-level standard output (qpOASES prints its licence banner when a
    solver instance is made, whatever its print level)."""
    try:
        fd = sys.stdout.fileno()
    except (AttributeError, OSError, ValueError):
        yield
        return
    sys.stdout.flush()
    saved = os.dup(fd)
    try:
        with open(os.devnull, "w") as null:
            os.dup2(null.fileno(), fd)
            yield
    finally:
        os.dup2(saved, fd)
        os.close(saved)


class NMPCProblem:
    """The OCP of :class:`~mrinav.controllers.nmpc.NMPC`: build once, solve per cycle."""

    def _build(self):
        s, m = self.settings, self.model
        d, nx, N, nb, ns = self.dim, self.nx, s.horizon, self.nu_blocks, s.n_slots
        sm = m.scanner
        U = ca.SX.sym("U", d, nb)            # played gradient / G_max per control block
        S = ca.SX.sym("S")                   # lumen slack [R²] (one: an L∞ exact penalty)
        # parameters: x0 (at the start of the past stages), route parameters (slots; t0
        # unused), margins per divider [R], heating e0 (not in the OCP: the heating bounds come per
        # call; kept for checks of the plan), the past stages' commands, times and
        # mask, the current time
        npar = m.n_param
        npast = self.n_past
        P = ca.SX.sym("P", nx + npar + (ns - 1) + d + npast * (d + 2) + 1 + d + 1)
        o = 0
        x0 = P[o:o + nx]; o += nx
        pr = P[o:o + npar]; o += npar
        marg = P[o:o + ns - 1]; o += ns - 1
        e0 = P[o:o + d]; o += d
        u_past = [P[o + i * d:o + (i + 1) * d] for i in range(npast)]; o += npast * d
        t_past = P[o:o + npast]; o += npast
        mask = P[o:o + npast]; o += npast
        t_now = P[o]; o += 1
        w_eff = P[o:o + d]; o += d          # effort weights per axis (heat-priced)
        w_stg = P[o]; o += 1                # stage side weight
        self.n_param = P.shape[0]
        slots = route_slots(pr, d, ns, m.junction)
        a_h = m.hydrodynamic_radius
        isx = m.sidx_index
        last_of_block = set(int(self.block_first[j]) - 1 for j in range(1, nb)) | {N - 1}
        x = x0
        for i in range(npast):      # through the latency with the commands already sent
            x = ca.if_else(mask[i] > 0.5, m.cycle(x, u_past[i], ca.vertcat(t_past[i], pr[1:])), x)
        x_now = x

        g, lbg, ubg = [], [], []
        res = []                    # least-squares residuals: J = Σ r² + w_slack S
        xs = []
        for k in range(N):          # single shooting over the route model
            uk = U[:, int(self.u_index[k])]
            x = m.cycle(x, uk, ca.vertcat(t_now + k * self.tr, pr[1:]))
            xs.append(x)
            if s.lumen_stages == "all" or k in last_of_block:
                geo = select_slot(slots, x[isx])
                rel = x[:d] - geo["start"]
                radial = rel - ca.dot(rel, geo["direc"]) * geo["direc"]
                lim = geo["R"] * (1.0 - s.lumen_margin) - a_h
                g.append((ca.dot(radial, radial) - lim * lim) / (geo["R"] ** 2) - S)
                lbg.append(-ca.inf)
                ubg.append(0.0)
            res.append(ca.sqrt(w_eff) * uk)
            if s.w_stage > 0.0 or s.w_stage_hot > 0.0:
                geo = select_slot(slots, x[isx])
                side = (ca.dot(x[:d] - geo["start"], geo["n"]) - geo["c"]) / geo["R"]
                m_k = sum(geo["w"][j] * marg[j] for j in range(ns - 1))
                res.append(ca.sqrt(w_stg) * geo["active_next"] * ca.fmax(m_k - side, 0.0))
        # crossing sides of the dividers the horizon reaches
        for j in range(ns - 1):
            res.append(math.sqrt(s.w_cross) * ca.fmax(marg[j] - x[isx + 1 + j], 0.0))
        # terminal side in the segment the horizon ends in (if it has a divider on the route)
        geo = select_slot(slots, x[isx])
        side = (ca.dot(x[:d] - geo["start"], geo["n"]) - geo["c"]) / geo["R"]
        m_end = sum(geo["w"][j] * marg[j] for j in range(ns - 1))
        res.append(math.sqrt(s.w_terminal) * geo["active_next"] * ca.fmax(m_end - side, 0.0))
        res.append(S)               # S² (with the L1 term below): a well-conditioned QP in S
        r = ca.vertcat(*res)
        J = ca.sumsqr(r) + s.w_slack * S
        w = ca.vertcat(ca.vec(U), S)
        self.nw = w.shape[0]
        self.predict = ca.Function("predict", [w, P], [ca.horzcat(x_now, *xs)], ["w", "p"], ["X"])
        self.constraints = ca.Function("constraints", [w, P], [ca.vertcat(*g)], ["w", "p"], ["g"])
        self.lbx = np.concatenate([np.full(d * nb, -sm.u_max), [0.0]])
        self.ubx = np.concatenate([np.full(d * nb, sm.u_max), [np.inf]])
        self.lbg, self.ubg = np.array(lbg, dtype=float), np.array(ubg, dtype=float)
        self.lbx_now, self.ubx_now = self.lbx.copy(), self.ubx.copy()
        self.n_res = r.shape[0]
        if s.solver == "rti":
            self._build_rti(w, P, r, ca.vertcat(*g))
            return
        nlp = {"x": w, "p": P, "f": J, "g": ca.vertcat(*g)}
        # Gauss-Newton Hessian of the least-squares cost (convex QPs; constraint curvature
        # ignored): 2 JᵀJ of the residuals, scaled by the objective multiplier
        jr = ca.jacobian(r, w)
        lam_f = ca.SX.sym("lam_f")
        lam_g = ca.SX.sym("lam_g", len(lbg))
        h = 2.0 * lam_f * ca.mtimes(jr.T, jr)
        hess = ca.Function("nlp_hess_l", [w, P, lam_f, lam_g], [h if s.solver == "sqp" else ca.triu(h)],
                           ["x", "p", "lam_f", "lam_g"], ["hess_gamma_x_x"])   # ipopt takes the upper triangle
        if s.solver == "sqp":
            opts = {"qpsol": "qrqp", "max_iter": s.max_iter, "print_header": False, "print_iteration": False,
                    "print_status": False, "print_time": False, "error_on_fail": False,
                    "hess_lag": hess,
                    "qpsol_options": {"print_iter": False, "print_header": False, "print_info": False,
                                      "error_on_fail": False}}
            self.solver = ca.nlpsol("nmpc", "sqpmethod", nlp, opts)
        else:
            opts = {"hess_lag": hess, "ipopt.print_level": 0, "ipopt.sb": "yes", "print_time": False,
                    "error_on_fail": False, "ipopt.max_iter": s.max_iter, "ipopt.tol": 1e-6,
                    "ipopt.warm_start_init_point": "yes", "ipopt.mu_init": s.ipopt_mu_init,
                    "ipopt.mu_strategy": s.ipopt_mu_strategy}
            self.solver = ca.nlpsol("nmpc", "ipopt", nlp, opts)

    def _build_rti(self, w, P, r, gx):
        """The real-time iteration: one casadi function for residuals, constraints and
        their Jacobians, and a dense QP, both called through casadi's function buffers
        (no Python-side conversion; the constraint Jacobian is written where the QP reads
        it)."""
        s = self.settings
        nw, nr, ng = self.nw, self.n_res, gx.shape[0]
        out = ca.vertcat(r, gx)         # one Jacobian: residuals and constraints share the sweep
        self._lin = ca.Function("nmpc_lin", [w, P], [out, ca.densify(ca.jacobian(out, w))])
        qopts = {"qrqp": {"print_iter": False, "print_header": False, "print_info": False},
                 "qpoases": {"printLevel": "none", "sparse": False}, "daqp": {}}[s.qp_solver]
        qopts["error_on_fail"] = False
        with _quiet_stdout():
            self._qp = ca.conic("nmpc_qp", s.qp_solver, {"h": ca.Sparsity.dense(nw, nw),
                                                         "a": ca.Sparsity.dense(ng, nw)}, qopts)
        q = self._q = {"h": np.zeros(nw * nw), "g": np.zeros(nw), "a": np.zeros(ng * nw), "lba": np.zeros(ng),
                       "uba": np.zeros(ng), "lbx": np.zeros(nw), "ubx": np.zeros(nw), "x0": np.zeros(nw),
                       "lam_x0": np.zeros(nw), "lam_a0": np.zeros(ng),
                       "x": np.zeros(nw), "cost": np.zeros(1), "lam_a": np.zeros(ng), "lam_x": np.zeros(nw)}
        self._w = np.zeros(nw)
        self._p = np.zeros(self.n_param)
        self._val = np.zeros(nr + ng)
        self._jac = np.zeros((nr + ng) * nw)
        self._res, self._gv = self._val[:nr], self._val[nr:]
        self._lin_buf, self._lin_run = self._lin.buffer()
        for i, arr in enumerate((self._w, self._p)):
            self._lin_buf.set_arg(i, memoryview(arr))
        for i, arr in enumerate((self._val, self._jac)):   # the Jacobian column-major
            self._lin_buf.set_res(i, memoryview(arr))
        with _quiet_stdout():
            self._qp_buf, self._qp_run = self._qp.buffer()
        for i, name in enumerate(["h", "g", "a", "lba", "uba", "lbx", "ubx", "x0", "lam_x0", "lam_a0"]):
            self._qp_buf.set_arg(i, memoryview(q[name]))
        for i, name in enumerate(["x", "cost", "lam_a", "lam_x"]):
            self._qp_buf.set_res(i, memoryview(q[name]))
        # views: J_r [nr, nw] over the column-major buffer, J_g [ng, nw] the QP's, H [nw, nw]
        J = self._jac.reshape(nw, nr + ng)
        self._JR = J[:, :nr].T
        self._JGsrc = J[:, nr:]
        self._Adst = q["a"].reshape(nw, ng)
        self._JG = self._Adst.T
        self._H = q["h"].reshape(nw, nw)
        self._diag = np.arange(nw) * (nw + 1)
        self._lbg_q = np.maximum(self.lbg, -BIG)
        self.solver = None
        # first calls allocate: run both once here, not in the first decision
        self._lin_run()
        q["h"][self._diag] = 1.0
        q["lba"][:], q["uba"][:], q["lbx"][:], q["ubx"][:] = -1.0, 1.0, -1.0, 1.0
        with _quiet_stdout():
            self._qp_run()

    def _solve_rti(self, w0, par, iters):
        """Gauss-Newton SQP steps from ``w0``: returns ``(w, info)``."""
        s, q = self.settings, self._q
        self._p[:] = par
        w = np.minimum(np.maximum(w0, self.lbx_now), self.ubx_now)     # np.clip, without its overhead
        ok, k = True, 0
        lm = s.levenberg
        for k in range(1, iters + 1):
            self._w[:] = w
            self._lin_run()
            self._Adst[:] = self._JGsrc
            JR = self._JR
            np.dot(JR.T, JR, out=self._H)              # Gauss-Newton: H = 2 JᵀJ (+ Levenberg)
            self._H *= 2.0
            q["h"][self._diag] += lm
            np.dot(JR.T, self._res, out=q["g"])
            q["g"] *= 2.0
            q["g"][-1] += s.w_slack
            np.subtract(self.lbg, self._gv, out=q["lba"])
            np.maximum(q["lba"], -BIG, out=q["lba"])   # the QP solvers want finite bounds
            np.subtract(self.ubg, self._gv, out=q["uba"])
            np.subtract(self.lbx_now, w, out=q["lbx"])
            np.subtract(self.ubx_now, w, out=q["ubx"])
            np.minimum(q["ubx"], BIG, out=q["ubx"])
            self._qp_run()
            dw = q["x"]
            lin = self._JG @ dw
            # the QP's own feasibility (a failed QP returns its last iterate)
            if not (np.isfinite(dw).all() and (lin <= q["uba"] + 1e-6).all() and (lin >= q["lba"] - 1e-6).all()
                    and (dw >= q["lbx"] - 1e-8).all() and (dw <= q["ubx"] + 1e-8).all()):
                ok = False
                break
            w = np.minimum(np.maximum(w + dw, self.lbx_now), self.ubx_now)
            if np.abs(dw[:-1]).max() < s.rti_tol:
                break
        return w, {"success": ok, "iter_count": k, "return_status": "rti" if ok else "qp_failed"}

    def _accept(self, info, w, par) -> bool:
        """A usable solution: finite, and converged, or stopped at the iteration limit with
        the constraints met (a real-time iterate: the plan improves over the cycles)."""
        if not np.all(np.isfinite(w)):
            return False
        if bool(info.get("success", False)):
            return True
        if "max" in str(info.get("return_status", "")).lower():
            gv = np.asarray(self.constraints(w, par)).ravel()
            viol = np.maximum(self.lbg - gv, 0.0) + np.maximum(gv - self.ubg, 0.0)
            return bool(np.all(np.nan_to_num(viol, nan=1.0) <= 1e-6))
        return False


__all__ = ["NMPCProblem", "BIG"]
