"""T1 and T3 as direct multiple-shooting NLPs in CasADi, solved by IPOPT.

The paper's method (direct transcription, CasADi) with an open solver, as a
reference for the AL-iLQR planner of :mod:`vlwip_jax.ocp`. The equations of
motion are written here again in CasADi symbols, from the paper's appendix
(independently of :mod:`vlwip_jax.model.dynamics`; ``tests/reference`` checks they
agree to round-off):

* ``q = [x, z, phi, l, theta]``, the body a point mass ``m_b`` at
  ``(x + l sin theta, z + l cos theta)``, the wheel ``m_w`` with inertia
  ``I_w`` about its axle; ``M(q) qdd + C(q, qd) qd + G(q) = S^T u + J_c^T lam``,
  ``S^T u = [0, 0, tau, f, -tau]``, ``J_c = [[1, 0, -R_w, 0, 0], [0, 1, 0, 0, 0]]``.
* Ground (rolling without slip, ``J_c qdd = 0``): by projection onto the
  admissible motions ``qd = P rd``, ``r = [x, l, theta]`` (``P^T J_c^T = 0``),
  ``(P^T M P) rdd = P^T (S^T u - C qd - G)``, ``qdd = P rdd``, and the
  contact force from the first two rows of ``M qdd - (S^T u - C qd - G)``.
* Flight: ``M qdd = S^T u - C qd - G``.
* Touchdown: plastic, non-slipping impact ``qd+ = qd- + M^-1 J^T P``,
  ``P = -(J M^-1 J^T)^-1 J qd-``.

Transcription: one classical RK4 step per interval (zero-order-hold
controls), the state at every knot a decision variable (multiple shooting),
the same cost ``sum dt u^T W u`` and constraint rows as the problems of
:mod:`vlwip_jax.tasks` (contact rows scaled by ``1 / (m_t g)``).

Needs ``casadi`` (the ``reference`` extra). Inputs and outputs are NumPy.
"""

from __future__ import annotations

import dataclasses
import time

import casadi as ca
import numpy as np

from vlwip_jax.tasks import CostWeights, DriveTask, JumpTask

_DRIVE, _JUMP, _W = DriveTask(), JumpTask(), CostWeights().matrix()

__all__ = ["Model", "model_from_params", "DriveNLP", "JumpNLP", "SwingUpNLP", "IpoptResult",
           "drive_nlp", "jump_nlp", "swingup_nlp"]


@dataclasses.dataclass(frozen=True)
class Model:
    """Robot numbers (floats) and the CasADi functions of the VL-WIP."""

    m_b: float
    m_w: float
    R_w: float
    I_w: float
    g: float
    mu: float
    l_min: float
    l_max: float
    l_nominal: float
    theta_min: float
    theta_max: float
    tau_max: float
    f_max: float
    support_distance: float

    @property
    def m_t(self) -> float:
        return self.m_b + self.m_w

    # -- matrices of the appendix (SX) ------------------------------------------

    def M(self, q):
        l, th = q[3], q[4]
        s, c = ca.sin(th), ca.cos(th)
        mb, mt = self.m_b, self.m_t
        return ca.vertcat(
            ca.horzcat(mt, 0, 0, mb * s, mb * l * c),
            ca.horzcat(0, mt, 0, mb * c, -mb * l * s),
            ca.horzcat(0, 0, self.I_w, 0, 0),
            ca.horzcat(mb * s, mb * c, 0, mb, 0),
            ca.horzcat(mb * l * c, -mb * l * s, 0, 0, mb * l**2))

    def Cqd(self, q, qd):
        """``C(q, qd) qd``: derived from the Lagrangian (Christoffel symbols)."""
        l, th = q[3], q[4]
        ld, thd = qd[3], qd[4]
        s, c = ca.sin(th), ca.cos(th)
        mb = self.m_b
        return ca.vertcat(2 * mb * c * ld * thd - mb * l * s * thd**2,
                          -2 * mb * s * ld * thd - mb * l * c * thd**2,
                          0,
                          -mb * l * thd**2,
                          2 * mb * l * ld * thd)

    def G(self, q):
        l, th = q[3], q[4]
        return ca.vertcat(0, self.g * self.m_t, 0, self.g * self.m_b * ca.cos(th),
                          -self.g * self.m_b * l * ca.sin(th))

    def STu(self, u):
        return ca.vertcat(0, 0, u[0], u[1], -u[0])

    def J(self):
        return ca.DM([[1, 0, -self.R_w, 0, 0], [0, 1, 0, 0, 0]])

    def P(self):
        """Admissible motions on the ground, ``qd = P [xd, ld, thetad]``."""
        return ca.DM([[1, 0, 0], [0, 0, 0], [1 / self.R_w, 0, 0], [0, 1, 0], [0, 0, 1]])

    # -- dynamics ---------------------------------------------------------------

    def rhs(self, q, qd, u):
        return self.STu(u) - self.Cqd(q, qd) - self.G(q)

    def ground(self, q, qd, u):
        """``(qdd (5,), lam (2,))`` on rigid flat ground, no slip."""
        P = self.P()
        M, f = self.M(q), self.rhs(q, qd, u)
        rdd = ca.solve(P.T @ M @ P, P.T @ f)
        qdd = P @ rdd
        res = M @ qdd - f  # = J^T lam = [lam_x, lam_z, -R lam_x, 0, 0]
        return qdd, res[:2]

    def flight(self, q, qd, u):
        return ca.solve(self.M(q), self.rhs(q, qd, u))

    def impact(self, s):
        q, qd = s[:5], s[5:]
        M, J = self.M(q), self.J()
        MiJT = ca.solve(M, J.T)
        Pimp = -ca.solve(J @ MiJT, J @ qd)
        return ca.vertcat(q, qd + MiJT @ Pimp), Pimp

    # reduced ground state y = [x, l, theta, xd, ld, thetad]
    def lift(self, y):
        x, l, th, xd, ld, thd = (y[i] for i in range(6))
        return ca.vertcat(x, self.R_w, x / self.R_w, l, th), \
            ca.vertcat(xd, 0, xd / self.R_w, ld, thd)

    def ground_ode_reduced(self, y, u):
        q, qd = self.lift(y)
        qdd, _ = self.ground(q, qd, u)
        return ca.vertcat(y[3:], qdd[0], qdd[3], qdd[4])

    def ground_force_reduced(self, y, u):
        q, qd = self.lift(y)
        return self.ground(q, qd, u)[1]

    def lying(self, y, u):
        """On the support wheels, ``thetadd = 0``: ``(qdd (5,), lam (2,), lam_s)``
        from the KKT system of the ground constraints plus the support force
        ``lam_s`` through the Jacobian of ``z + d cos(theta)``."""
        q, qd = self.lift(y)
        P, M, f = self.P(), self.M(q), self.rhs(q, qd, u)
        Js = ca.vertcat(0, 1, 0, 0, -self.support_distance * ca.sin(q[4]))
        A = ca.vertcat(ca.horzcat(P.T @ M @ P, -P.T @ Js), ca.DM([[0, 0, 1, 0]]))
        sol = ca.solve(A, ca.vertcat(P.T @ f, 0))
        qdd = P @ sol[:3]
        res = M @ qdd - f - Js * sol[3]
        return qdd, res[:2], sol[3]

    def lying_ode_reduced(self, y, u):
        qdd, _, _ = self.lying(y, u)
        return ca.vertcat(y[3], y[4], 0, qdd[0], qdd[3], 0)

    def ground_ode10(self, s, u):
        return ca.vertcat(s[5:], self.ground(s[:5], s[5:], u)[0])

    def flight_ode10(self, s, u):
        return ca.vertcat(s[5:], self.flight(s[:5], s[5:], u))

    def cone(self, lam):
        """``lam_z >= 0``, ``|lam_x| <= mu lam_z`` as ``<= 0`` rows / (m_t g)."""
        sc = 1.0 / (self.m_t * self.g)
        return sc * ca.vertcat(-lam[1], lam[0] - self.mu * lam[1], -lam[0] - self.mu * lam[1])

    def limits(self, l, th):
        return ca.vertcat(self.l_min - l, l - self.l_max, self.theta_min - th, th - self.theta_max)


def rk4(f, s, u, dt):
    k1 = f(s, u)
    k2 = f(s + 0.5 * dt * k1, u)
    k3 = f(s + 0.5 * dt * k2, u)
    k4 = f(s + dt * k3, u)
    return s + dt / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)


def model_from_params(params) -> Model:
    """A :class:`Model` from any object with the fields of ``VLWIPParams``."""
    names = [f.name for f in dataclasses.fields(Model)]
    return Model(**{n: float(np.asarray(getattr(params, n))) for n in names})


def step_functions(model: Model) -> dict[str, ca.Function]:
    """CasADi functions of one RK4 step (and forces), for checks:
    ``rk4_reduced(y, u, dt)``, ``force_reduced(y, u)``, ``rk4_ground10(s, u, dt)``,
    ``rk4_flight10(s, u, dt)``, ``impact(s) -> (s+, P)``."""
    y, s = ca.SX.sym("y", 6), ca.SX.sym("s", 10)
    u, dt = ca.SX.sym("u", 2), ca.SX.sym("dt")
    sp, P = model.impact(s)
    return {
        "rk4_reduced": ca.Function("rk4_reduced", [y, u, dt],
                                   [rk4(model.ground_ode_reduced, y, u, dt)]),
        "force_reduced": ca.Function("force_reduced", [y, u], [model.ground_force_reduced(y, u)]),
        "rk4_ground10": ca.Function("rk4_ground10", [s, u, dt], [rk4(model.ground_ode10, s, u, dt)]),
        "rk4_flight10": ca.Function("rk4_flight10", [s, u, dt], [rk4(model.flight_ode10, s, u, dt)]),
        "impact": ca.Function("impact", [s], [sp, P]),
    }


@dataclasses.dataclass
class IpoptResult:
    """One IPOPT solve: ``X (N+1, n)``, ``U (N, m)``, cost, IPOPT's status,
    iterations, wall time [s] of the solver call, and IPOPT's own primal
    infeasibility of the NLP (max bound/constraint violation)."""

    X: np.ndarray
    U: np.ndarray
    cost: float
    success: bool
    status: str
    iterations: int
    solve_time: float
    nlp_violation: float
    durations: np.ndarray | None = None  # free phase durations [s] (JumpNLP(free_durations=True))


class _NLP:
    """Shared: variables ``w = [x_0..x_N, u_0..u_{N-1}]`` (x_0 fixed by bounds)."""

    n: int
    N: int

    @staticmethod
    def _rows():
        """``(g, lbg, ubg, add)``: the constraint rows and ``add(expr, lo, hi)``."""
        g, lbg, ubg = [], [], []

        def add(expr, lo, hi):
            g.append(expr)
            lbg.append(np.broadcast_to(lo, expr.shape[0]).astype(float))
            ubg.append(np.broadcast_to(hi, expr.shape[0]).astype(float))

        return g, lbg, ubg, add

    def _build(self, w, f, g, lbg, ubg, lbw, ubw, ipopt_options):
        opts = {"ipopt.print_level": 0, "print_time": False, "ipopt.max_iter": 3000,
                "ipopt.tol": 1e-8, "ipopt.constr_viol_tol": 1e-8}
        opts.update({k if k.startswith("ipopt.") or k == "print_time" else "ipopt." + k: v
                     for k, v in (ipopt_options or {}).items()})
        g = ca.vertcat(*g)
        self.solver = ca.nlpsol("solver", "ipopt", {"x": w, "f": f, "g": g}, opts)
        self.lbg, self.ubg = np.concatenate(lbg), np.concatenate(ubg)
        self.lbw, self.ubw = lbw, ubw

    def solve(self, X0: np.ndarray, U0: np.ndarray, extra0=None,
              start: np.ndarray | None = None) -> IpoptResult:
        """Solve from the guess ``X0 (N+1, n)``, ``U0 (N, m)``; ``start`` (n,)
        is the start state, fixed (default ``X0[0]``: a guess whose first knot
        is not the task's start state solves another problem); ``extra0``: the
        guess of further variables after the controls (e.g. free phase
        durations), returned as ``durations``."""
        N, n = self.N, self.n
        X0 = np.array(X0, float)
        if start is not None:
            X0[0] = np.asarray(start, float)
        lbw, ubw = self.lbw.copy(), self.ubw.copy()
        lbw[:n] = ubw[:n] = X0[0]
        extra0 = np.zeros(0) if extra0 is None else np.asarray(extra0, float).ravel()
        w0 = np.concatenate([np.asarray(X0, float).ravel(), np.asarray(U0, float).ravel(),
                             extra0])
        t0 = time.perf_counter()
        r = self.solver(x0=w0, lbx=lbw, ubx=ubw, lbg=self.lbg, ubg=self.ubg)
        t = time.perf_counter() - t0
        st = self.solver.stats()
        wopt = np.asarray(r["x"]).ravel()
        gv = np.asarray(r["g"]).ravel()
        viol = max(float(np.max(np.maximum(self.lbg - gv, 0.0), initial=0.0)),
                   float(np.max(np.maximum(gv - self.ubg, 0.0), initial=0.0)))
        X = wopt[: (N + 1) * n].reshape(N + 1, n)
        U = wopt[(N + 1) * n: wopt.size - extra0.size].reshape(N, -1)
        return IpoptResult(X=X, U=U, cost=float(r["f"]), success=bool(st["success"]),
                           status=str(st["return_status"]), iterations=int(st["iter_count"]),
                           solve_time=t, nlp_violation=viol,
                           durations=wopt[wopt.size - extra0.size:] if extra0.size else None)


class DriveNLP(_NLP):
    """T1: reduced ground state (6,), ``N`` intervals of ``dt = T / N``, or of
    the lengths ``dts`` (N,) [s] where given (an MPC's graded knots)."""

    def __init__(self, model: Model, N: int = _DRIVE.intervals, T: float = _DRIVE.horizon,
                 x_goal: float = _DRIVE.x_goal, W=_W, ipopt_options=None, dts=None):
        self.model, self.N, self.n = model, N, 6
        m = model
        dts = np.full(N, T / N) if dts is None else np.asarray(dts, float)
        if dts.shape != (N,):
            raise ValueError(f"dts must have one length per interval ({N},), got {dts.shape}")
        fns = step_functions(m)
        F, lam = fns["rk4_reduced"], fns["force_reduced"]
        X = [ca.SX.sym(f"x{k}", 6) for k in range(N + 1)]
        U = [ca.SX.sym(f"u{k}", 2) for k in range(N)]
        Wd = ca.DM(np.asarray(W, float))
        f = 0
        g, lbg, ubg, add = self._rows()

        for k in range(N):
            dt = float(dts[k])
            f += dt * ca.mtimes([U[k].T, Wd, U[k]])
            add(F(X[k], U[k], dt) - X[k + 1], 0.0, 0.0)
            add(m.cone(lam(X[k], U[k])), -np.inf, 0.0)
        add(ca.vertcat(X[N][0] - x_goal, X[N][2], X[N][3], X[N][4], X[N][5]), 0.0, 0.0)
        # simple bounds: l, theta on knots 1..N; the box on u
        lbx = np.full((N + 1, 6), -np.inf)
        ubx = np.full((N + 1, 6), np.inf)
        lbx[:, 1], ubx[:, 1] = m.l_min, m.l_max
        lbx[:, 2], ubx[:, 2] = m.theta_min, m.theta_max
        lbu = np.tile([-m.tau_max, -m.f_max], (N, 1))
        w = ca.vertcat(*X, *U)
        self._build(w, f, g, lbg, ubg, np.concatenate([lbx.ravel(), lbu.ravel()]),
                    np.concatenate([ubx.ravel(), -lbu.ravel()]), ipopt_options)


class JumpNLP(_NLP):
    """T3: full state (10,), ``(n_pre, n_flight, n_post)`` intervals with the
    phase steps ``durations / counts``; the constraints of :func:`vlwip_jax.tasks.jump_problem`.

    ``free_durations``: the three phase durations are decision variables as
    well (each ``>= min_phase``, their sum within ``horizon_bounds``; the
    per-phase mode of :func:`vlwip_jax.tasks.jump_timing.optimize_jump_timing`),
    started at ``durations``; :meth:`solve` returns IPOPT's in ``durations``."""

    def __init__(self, model: Model,
                 intervals=(_JUMP.intervals_pre, _JUMP.intervals_flight, _JUMP.intervals_post),
                 durations=None, gap=(_JUMP.gap_start, _JUMP.gap_end), x_goal: float = _JUMP.x_goal,
                 z_max: float = _JUMP.z_max, W=_W, ipopt_options=None,
                 free_durations: bool = False, min_phase: float = 0.05,
                 horizon_bounds=_JUMP.horizon_bounds):
        n_pre, n_fl, n_post = intervals
        N = n_pre + n_fl + n_post
        self.model, self.N, self.n = model, N, 10
        self.free_durations = free_durations
        m = model
        k_to, k_td = n_pre, n_pre + n_fl
        if durations is None:  # the task's T split in proportion to the interval counts
            durations = _JUMP.horizon * np.asarray(intervals, float) / N
        self.durations = np.asarray(durations, float)
        if free_durations:  # the phase durations are decision variables too
            Dv = ca.SX.sym("D", 3)
            dts = [Dv[i] / intervals[i] for i in range(3)]
        else:
            dts = self.durations / np.asarray(intervals, float)
        fns = step_functions(m)
        Fg, Ff, imp = fns["rk4_ground10"], fns["rk4_flight10"], fns["impact"]
        s_, u_ = ca.SX.sym("s", 10), ca.SX.sym("u", 2)
        lam10 = ca.Function("lam10", [s_, u_], [m.ground(s_[:5], s_[5:], u_)[1]])
        X = [ca.SX.sym(f"x{k}", 10) for k in range(N + 1)]
        U = [ca.SX.sym(f"u{k}", 2) for k in range(N)]
        Wd = ca.DM(np.asarray(W, float))
        f = 0
        g, lbg, ubg, add = self._rows()

        lbx = np.full((N + 1, 10), -np.inf)
        ubx = np.full((N + 1, 10), np.inf)
        lbx[1:, 3], ubx[1:, 3] = m.l_min, m.l_max
        lbx[1:, 4], ubx[1:, 4] = m.theta_min, m.theta_max
        ubx[1:k_to + 1, 0] = gap[0]          # x <= g- on pre-takeoff knots 1..N_pre
        lbx[k_td:, 0] = gap[1]               # x >= g+ on knots K_td..N
        lbx[k_to + 1:k_td, 1] = m.R_w        # R_w <= z in flight
        ubx[k_to + 1:k_td + 1, 1] = z_max    # z <= z_max (also at K_td)
        lbx[k_td, 1] = ubx[k_td, 1] = m.R_w  # touchdown: z = R_w
        for k in range(N):
            dt = dts[0] if k < k_to else (dts[1] if k < k_td else dts[2])
            f += dt * ca.mtimes([U[k].T, Wd, U[k]])
            if k_to <= k < k_td:
                nxt = Ff(X[k], U[k], dt)
            else:
                s_in = X[k]
                if k == k_td:
                    s_in, P = imp(X[k])
                    add(m.g * m.cone(P), -np.inf, 0.0)   # impulse in the cone, per kg
                add(m.cone(lam10(s_in, U[k])), -np.inf, 0.0)
                nxt = Fg(s_in, U[k], dt)
            add(nxt - X[k + 1], 0.0, 0.0)
        sN = X[N]
        add(ca.vertcat(sN[0] - x_goal, sN[4], sN[5], sN[8], sN[9]), 0.0, 0.0)
        lbu = np.tile([-m.tau_max, -m.f_max], (N, 1))
        w = ca.vertcat(*X, *U)
        lbw = np.concatenate([lbx.ravel(), lbu.ravel()])
        ubw = np.concatenate([ubx.ravel(), -lbu.ravel()])
        if free_durations:  # each phase >= min_phase, the total within the bounds
            add(Dv[0] + Dv[1] + Dv[2], horizon_bounds[0], horizon_bounds[1])
            w = ca.vertcat(w, Dv)
            lbw = np.concatenate([lbw, np.full(3, min_phase)])
            ubw = np.concatenate([ubw, np.full(3, np.inf)])
        self._build(w, f, g, lbg, ubg, lbw, ubw, ipopt_options)

    def solve(self, X0: np.ndarray, U0: np.ndarray, durations0=None,
              start: np.ndarray | None = None) -> IpoptResult:
        """As :meth:`_NLP.solve`; with ``free_durations`` the durations start
        at ``durations0`` (default: those given to the constructor) and the
        result's ``durations`` are IPOPT's."""
        if not self.free_durations:
            return super().solve(X0, U0, start=start)
        D0 = self.durations if durations0 is None else np.asarray(durations0, float)
        if D0.shape != (3,):
            raise ValueError(f"durations0 must be (3,) phase durations [s], got shape {D0.shape}")
        return super().solve(X0, U0, extra0=D0, start=start)


class SwingUpNLP(_NLP):
    """T2: reduced ground state (6,), ``n_lying`` intervals on the support over
    ``durations[0]`` then ``n_free`` free ones over ``durations[1]``; the rows
    of :func:`vlwip_jax.tasks.swingup_problem` (support force >= 0 at both ends
    of every lying interval, the body rising at the lift-off knot, ``theta >=
    theta0`` after it, the friction cone, the goal)."""

    def __init__(self, model: Model, n_lying: int, n_free: int, durations, theta0: float,
                 W=_W, ipopt_options=None):
        N = n_lying + n_free
        self.model, self.N, self.n = model, N, 6
        m = model
        y_, u_, dt_ = ca.SX.sym("y", 6), ca.SX.sym("u", 2), ca.SX.sym("dt")
        F_lie = ca.Function("lie", [y_, u_, dt_], [rk4(m.lying_ode_reduced, y_, u_, dt_)])
        F_free = ca.Function("free", [y_, u_, dt_], [rk4(m.ground_ode_reduced, y_, u_, dt_)])
        lam_lie = ca.Function("lam_lie", [y_, u_], list(m.lying(y_, u_)[1:]))
        lam_free = ca.Function("lam_free", [y_, u_], [m.ground_force_reduced(y_, u_)])
        thdd_free = ca.Function("thdd", [y_, u_], [m.ground_ode_reduced(y_, u_)[5]])
        dts = np.repeat(np.asarray(durations, float) / [n_lying, n_free], [n_lying, n_free])
        X = [ca.SX.sym(f"x{k}", 6) for k in range(N + 1)]
        U = [ca.SX.sym(f"u{k}", 2) for k in range(N)]
        Wd = ca.DM(np.asarray(W, float))
        wg = m.m_t * m.g
        f = 0
        g, lbg, ubg, add = self._rows()

        for k in range(N):
            dt = float(dts[k])
            f += dt * ca.mtimes([U[k].T, Wd, U[k]])
            if k < n_lying:
                nxt = F_lie(X[k], U[k], dt)
                lam, lam_s = lam_lie(X[k], U[k])
                _, lam_s_end = lam_lie(X[k + 1], U[k])
                add(ca.vertcat(lam_s, lam_s_end) / wg, 0.0, np.inf)
            else:
                nxt = F_free(X[k], U[k], dt)
                lam = lam_free(X[k], U[k])
                if k == n_lying:
                    add(thdd_free(X[k], U[k]), 0.0, np.inf)
                if k > n_lying:
                    add(X[k][2] - theta0, 0.0, np.inf)
            add(m.cone(lam), -np.inf, 0.0)
            add(nxt - X[k + 1], 0.0, 0.0)
        add(ca.vertcat(X[N][2], X[N][3], X[N][4], X[N][5]), 0.0, 0.0)
        lbx = np.full((N + 1, 6), -np.inf)
        ubx = np.full((N + 1, 6), np.inf)
        lbx[:, 1], ubx[:, 1] = m.l_min, m.l_max
        lbx[:, 2], ubx[:, 2] = max(m.theta_min, theta0), m.theta_max
        lbu = np.tile([-m.tau_max, -m.f_max], (N, 1))
        w = ca.vertcat(*X, *U)
        self._build(w, f, g, lbg, ubg, np.concatenate([lbx.ravel(), lbu.ravel()]),
                    np.concatenate([ubx.ravel(), -lbu.ravel()]), ipopt_options)


def swingup_nlp(params, task=None, liftoff_time: float | None = None, **kw) -> SwingUpNLP:
    """T2's NLP for ``task`` (default :class:`vlwip_jax.tasks.SwingUpTask`) with
    the lift-off at ``liftoff_time`` [s] (default the task's first guess)."""
    from vlwip_jax.tasks import SwingUpTask

    task = SwingUpTask() if task is None else task
    t_lo = task.first_liftoff_time() if liftoff_time is None else float(liftoff_time)
    return SwingUpNLP(model_from_params(params), task.intervals_lying, task.intervals_free,
                      (t_lo, task.horizon - t_lo), task.theta0, **kw)


def drive_nlp(params, **kw) -> DriveNLP:
    return DriveNLP(model_from_params(params), **kw)


def jump_nlp(params, **kw) -> JumpNLP:
    return JumpNLP(model_from_params(params), **kw)
