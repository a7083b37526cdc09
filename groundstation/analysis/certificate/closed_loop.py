"""The numerical answer of the gain certificate: the full nonlinear closed loop (rigid plant
P&D (6)-(7), attitude loop (35)-(36), the law as implemented) in minimal coordinates, its
equilibrium, its Jacobian by Richardson-extrapolated central differences, its eigenvalues by
motion of Remark 3, and its nonlinear simulation (for the tests' confirmation).
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from groundstation.analysis.certificate.inputs import CertInputs
from groundstation.analysis.certificate.results import MOTIONS, Mode
from groundstation.control.pid_law import (
    PidLaw,
    PidState,
    setpoint_frame,
)
from groundstation.signals import Setpoint, SystemState
from sitl.kernels import bound
from sitl.model.rigid import RigidParams, RigidState, derivative, equilibrium
from sitl.model.rk4 import rk4_step

__all__ = [
    "ClosedLoop",
    "Law",
    "Plant",
    "jacobian",
    "modes_from_jacobian",
    "numerical_modes",
    "pid_law_callable",
    "simulate",
]

E3 = np.array([0.0, 0.0, 1.0])

Law = Callable[[RigidState, np.ndarray], tuple[np.ndarray, np.ndarray]]
"""A law as a callable: (plant state, integral xi (2,)) -> (forces (2, 3) N, xi' (2,))."""

Plant = Callable[[float, RigidState, np.ndarray, RigidParams], RigidState]
"""A plant vector field with the signature of `sitl.model.rigid.derivative`."""


def pid_law_callable(law: PidLaw, sp: Setpoint) -> Law:
    """The implemented law (43) as a `Law`: force from `PidLaw.step` (dt = 0, integral
    frozen, so only the force is evaluated) and xi' = e3^T (p_i* - p_i) (errata sign)."""

    def f(state: RigidState, xi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        x = SystemState(
            t=0.0,
            capture_time=0.0,
            p=state.p,
            v=state.v,
            n=state.n,
            omega=state.omega,
            p_uav=state.p_uav,
            v_uav=state.v_uav,
            yaw_uav=np.zeros(2),
            cable_dirs=np.zeros((2, 3)),
            valid=True,
        )
        _, out = law.step(PidState(xi=np.asarray(xi, float)), x, sp, 0.0, integrate=False)
        return out.force, -out.position_error[:, 2]

    return f


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a x b for 3-vectors (np.cross is slow on single vectors)."""
    return np.array(
        [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]
    )


def _unit(base: np.ndarray, basis: np.ndarray, a: np.ndarray) -> np.ndarray:
    """The unit vector sqrt(1 - |a|^2) base + basis a (a chart of S^2 about base)."""
    return math.sqrt(max(1.0 - float(a @ a), 0.0)) * base + basis @ a


def _tangent(nu: np.ndarray, base: np.ndarray, basis: np.ndarray, w: np.ndarray) -> np.ndarray:
    """The vector perpendicular to nu whose components along `basis` are w."""
    t = basis @ w
    return t - (nu @ t) / (nu @ base) * base


class ClosedLoop:
    """Rigid plant + attitude loop (35)-(36) + law, in 24 minimal coordinates about the
    set-point's hanging pose (fewer without the attitude loop or the integral).

    q = (R^T p, R^T v, B_n^T n, B_n^T omega, B_h^T n_1, B_h^T omega_1, B_h^T n_2,
    B_h^T omega_2, [B_h^T r_1, B_h^T r_2], [xi_1, xi_2]) with R = [n*, S(e3) n*, e3] (Remark 1),
    B_n = R[:, 1:3] (tangent to n*), B_h = R[:, 0:2] (tangent to e3). The map q -> state is an
    exact chart of the constraint set (1) (the cable lengths, n^T omega = 0, |r_i| = 1 hold by
    construction), so no projection and no Section VI term is needed.
    """

    def __init__(
        self,
        inp: CertInputs,
        attitude_loop: bool = True,
        integral: bool | None = None,
        law: Law | None = None,
        plant: Plant | None = None,
    ) -> None:
        self.inp = inp
        self.params = inp.rigid_params()
        self.attitude_loop = attitude_loop
        self.integral = inp.ki_z > 0.0 if integral is None else integral
        self.pid = inp.law()
        self.sp = inp.setpoint()
        self.law = law or pid_law_callable(self.pid, self.sp)
        self.plant = plant or derivative
        self.R = setpoint_frame(np.asarray(inp.n_star, float))
        self.n_star = self.R[:, 0]
        self.Bn = self.R[:, 1:3]
        self.Bh = self.R[:, 0:2]
        self.d = np.asarray(inp.attachments, float)
        self.l = np.asarray(inp.cable_lengths, float)
        self.size = 18 + 4 * attitude_loop + 2 * self.integral

    # chart ---------------------------------------------------------------------------------
    def to_state(self, q: np.ndarray) -> tuple[RigidState, np.ndarray, np.ndarray]:
        """q -> (plant state, thrust directions r (2, 3), xi (2,))."""
        R, Bn, Bh, d, ell = self.R, self.Bn, self.Bh, self.d, self.l
        p, v = R @ q[0:3], R @ q[3:6]
        n = _unit(self.n_star, Bn, q[6:8])
        w = _tangent(n, self.n_star, Bn, q[8:10])
        pu, vu = np.empty((2, 3)), np.empty((2, 3))
        for i, k in enumerate((10, 14)):
            ni = _unit(E3, Bh, q[k : k + 2])
            wi = _tangent(ni, E3, Bh, q[k + 2 : k + 4])
            pu[i] = p + d[i] * n + ell[i] * ni
            vu[i] = v + d[i] * _cross(w, n) + ell[i] * _cross(wi, ni)
        k = 18
        if self.attitude_loop:
            r = np.stack([_unit(E3, Bh, q[k : k + 2]), _unit(E3, Bh, q[k + 2 : k + 4])])
            k += 4
        else:
            r = np.tile(E3, (2, 1))
        xi = q[k : k + 2].copy() if self.integral else np.zeros(2)
        return RigidState(p=p, v=v, n=n, omega=w, p_uav=pu, v_uav=vu), r, xi

    def to_minimal(self, state: RigidState, r: np.ndarray, xi: np.ndarray) -> np.ndarray:
        """The inverse chart: (state, r, xi) -> q."""
        R, Bn, Bh = self.R, self.Bn, self.Bh
        parts = [R.T @ state.p, R.T @ state.v, Bn.T @ state.n, Bn.T @ state.omega]
        for i in (0, 1):
            ni = (state.p_uav[i] - state.p - self.d[i] * state.n) / self.l[i]
            rel = state.v_uav[i] - state.v - self.d[i] * _cross(state.omega, state.n)
            parts += [Bh.T @ ni, Bh.T @ (_cross(ni, rel) / self.l[i])]
        if self.attitude_loop:
            parts += [Bh.T @ r[0], Bh.T @ r[1]]
        if self.integral:
            parts.append(np.asarray(xi, float))
        return np.concatenate(parts)

    # vector field --------------------------------------------------------------------------
    def rate(self, q: np.ndarray) -> np.ndarray:
        """q' of the closed loop: plant (6)-(7) with forces (u_i^T r_i) r_i (35), r_i' of
        (36), xi' of the law; mapped through the derivative of the inverse chart."""
        state, r, xi = self.to_state(q)
        u, xi_dot = self.law(state, xi)
        u = np.asarray(u, float)
        if self.attitude_loop:
            f = np.einsum("ij,ij->i", u, r)[:, None] * r
            uh = u / np.linalg.norm(u, axis=1, keepdims=True)
            r_dot = self.inp.attitude_gain * (uh - np.einsum("ij,ij->i", uh, r)[:, None] * r)
        else:
            f, r_dot = u, None
        z = self.plant(0.0, state, f, self.params)
        R, Bn, Bh = self.R, self.Bn, self.Bh
        n, w, n_dot, w_dot = state.n, state.omega, z.n, z.omega
        parts = [R.T @ z.p, R.T @ z.v, Bn.T @ n_dot, Bn.T @ w_dot]
        for i in (0, 1):
            di, li = self.d[i], self.l[i]
            ni = (state.p_uav[i] - state.p - di * n) / li
            rel = state.v_uav[i] - state.v - di * _cross(w, n)
            ni_dot = rel / li
            rel_dot = z.v_uav[i] - z.v - di * (_cross(w_dot, n) + _cross(w, n_dot))
            wi_dot = (_cross(ni_dot, rel) + _cross(ni, rel_dot)) / li
            parts += [Bh.T @ ni_dot, Bh.T @ wi_dot]
        if self.attitude_loop:
            parts += [Bh.T @ r_dot[0], Bh.T @ r_dot[1]]
        if self.integral:
            parts.append(np.asarray(xi_dot, float))
        return np.concatenate(parts)

    # equilibrium ---------------------------------------------------------------------------
    def equilibrium(self, tol: float = 1e-10) -> np.ndarray:
        """q* of the TRUE bar mass: the bar hanging at p* along n*, cables and thrust vertical,
        xi* = the law's steady integral (Theorem 5, generalised); refined by Newton steps on
        the numerical Jacobian if the residual is not already below tol (e.g. no integral
        and a wrong law mass: the PD's offset equilibrium). ValueError if none is found."""
        state, _forces = equilibrium(self.params, np.asarray(self.inp.p_star), self.n_star)
        xi = np.zeros(2)
        if self.integral:
            xi = np.asarray(self.pid.steady_integral(self.inp.true_bar_mass), float)
        q = self.to_minimal(state, np.tile(E3, (2, 1)), xi)
        for _ in range(20):
            res = self.rate(q)
            if not np.all(np.isfinite(res)):
                break
            if np.max(np.abs(res)) < tol:
                return q
            try:
                q = q - np.linalg.solve(jacobian(self.rate, q), res)
            except np.linalg.LinAlgError:
                break
        raise ValueError("no equilibrium of the closed loop near the set-point's hanging pose")

    def motion_transform(self) -> tuple[np.ndarray, dict[str, list[int]]]:
        """T with rows the motion coordinates (Remark 3) in terms of q, and each motion's rows.

        z: (p_z, v_z, xi1+xi2); theta: (n_z, omega_y, xi1-xi2); x: (p_x, v_x, sums over the
        cables of n_ix, omega_iy, r_ix); delta: differences of those; y: (p_y, v_y, sums of
        n_iy, omega_ix, r_iy); psi: (n_y, omega_z, differences of those) -- all components in
        the set-point frame R."""
        cols: dict[str, list[dict[int, float]]] = {k: [] for k in MOTIONS}
        cols["z"] += [{2: 1.0}, {5: 1.0}]
        cols["theta"] += [{7: 1.0}, {8: 1.0}]
        cols["x"] += [{0: 1.0}, {3: 1.0}]
        cols["y"] += [{1: 1.0}, {4: 1.0}]
        cols["psi"] += [{6: 1.0}, {9: 1.0}]
        pairs_x = [(10, 14), (13, 17)]
        pairs_y = [(11, 15), (12, 16)]
        k = 18
        if self.attitude_loop:
            pairs_x.append((k, k + 2))
            pairs_y.append((k + 1, k + 3))
            k += 4
        for a, b in pairs_x:
            cols["x"].append({a: 1.0, b: 1.0})
            cols["delta"].append({a: 1.0, b: -1.0})
        for a, b in pairs_y:
            cols["y"].append({a: 1.0, b: 1.0})
            cols["psi"].append({a: 1.0, b: -1.0})
        if self.integral:
            cols["z"].append({k: 1.0, k + 1: 1.0})
            cols["theta"].append({k: 1.0, k + 1: -1.0})
        rows: list[np.ndarray] = []
        groups: dict[str, list[int]] = {}
        for mname in MOTIONS:
            groups[mname] = list(range(len(rows), len(rows) + len(cols[mname])))
            for entry in cols[mname]:
                row = np.zeros(self.size)
                for j, s in entry.items():
                    row[j] = s
                rows.append(row)
        return np.array(rows), groups


def jacobian(
    f: Callable[[np.ndarray], np.ndarray], q: np.ndarray, h: float = 1e-3, richardson: bool = True
) -> np.ndarray:
    """Df(q) by central differences with one Richardson step, (4 D(h/2) - D(h))/3: error
    O(h^4) ~ 1e-12 for h = 1e-3 on the closed loop's scales, round-off ~ 1e-13. Without
    `richardson`: D(h/2) alone, half the evaluations, error O(h^2) ~ 1e-6."""
    q = np.asarray(q, float)
    n = q.size
    cols = []
    for j in range(n):
        e = np.zeros(n)
        e[j] = 1.0
        if not richardson:
            cols.append((f(q + 0.5 * h * e) - f(q - 0.5 * h * e)) / h)
            continue
        d1 = (f(q + h * e) - f(q - h * e)) / (2 * h)
        d2 = (f(q + 0.5 * h * e) - f(q - 0.5 * h * e)) / h
        cols.append((4.0 * d2 - d1) / 3.0)
    return np.column_stack(cols)


def modes_from_jacobian(
    A: np.ndarray, T: np.ndarray, groups: dict[str, list[int]], block_tol: float = 1e-7
) -> tuple[list[Mode], bool]:
    """Eigenvalues of A grouped by motion. In the motion coordinates (T A T^-1) the loop is
    block diagonal under Assumption 2: then each block's eigenvalues are its motion's
    (exact). Otherwise every eigenvector goes to the motion holding the largest part of its
    norm in the motion coordinates. Returns (modes, block_diagonal)."""
    At = T @ A @ np.linalg.inv(T)
    mask = np.zeros_like(At, dtype=bool)
    for idx in groups.values():
        mask[np.ix_(idx, idx)] = True
    off = np.max(np.abs(At[~mask])) if (~mask).any() else 0.0
    modes: list[Mode] = []
    if off <= block_tol * max(1.0, np.max(np.abs(At))):
        for mname, idx in groups.items():
            for lam in np.linalg.eigvals(At[np.ix_(idx, idx)]):
                modes.append(Mode.of(mname, lam))
        return modes, True
    lams, vecs = np.linalg.eig(At)
    for lam, vec in zip(lams, vecs.T, strict=True):
        share = {mname: float(np.sum(np.abs(vec[idx]) ** 2)) for mname, idx in groups.items()}
        modes.append(Mode.of(max(share, key=share.__getitem__), lam))
    return modes, False


def numerical_modes(loop: ClosedLoop) -> tuple[list[Mode], np.ndarray, np.ndarray]:
    """(modes, Jacobian A, q*) of the closed loop at its equilibrium."""
    q_star = loop.equilibrium()
    A = jacobian(loop.rate, q_star)
    T, groups = loop.motion_transform()
    modes, _ = modes_from_jacobian(A, T, groups)
    return modes, A, q_star


def simulate(
    loop: ClosedLoop, q0: np.ndarray, t_end: float, dt: float = 0.01, every: int = 10
) -> tuple[np.ndarray, np.ndarray]:
    """Integrate the nonlinear closed loop q' = loop.rate(q) with fixed-step RK4 (the plants'
    one RK4, sitl/model/rk4.py, on q as one row; the coordinates are an exact chart, so
    nothing drifts off the constraint set). Returns
    (t, q) sampled every `every` steps; stops early if the state leaves the chart (a unit
    vector tilts past ~64 degrees from its reference) or stops being finite."""
    q = np.asarray(q0, float).copy()
    ts, qs = [0.0], [q.copy()]
    steps = round(t_end / dt)
    f = loop.rate
    unit_slots = [slice(6, 8), slice(10, 12), slice(14, 16)]
    if loop.attitude_loop:
        unit_slots += [slice(18, 20), slice(20, 22)]
    step = bound(rk4_step, derivative=lambda x, u, c: f(x[0])[None])
    for k in range(1, steps + 1):
        q = step(q[None], None, None, None, dt, None)[0]
        bad = not np.all(np.isfinite(q)) or any(float(q[s] @ q[s]) > 0.81 for s in unit_slots)
        if k % every == 0 or bad:
            ts.append(k * dt)
            qs.append(q.copy())
        if bad:
            break
    return np.array(ts), np.array(qs)
