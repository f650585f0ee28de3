"""QP safety filter on joint velocities: limits and first-order distance barriers.

Each control cycle, :class:`SafetyFilter` returns the joint velocity closest to the
reference that keeps the arm within its limits and slows its approach to the person
(DESIGN.md section 6, layer 4):

.. math::

    \\min_{\\dot q} \\; \\tfrac12 \\lVert \\dot q - \\dot q_{ref} \\rVert^2
    \\quad \\text{s.t.} \\quad
    \\max(-\\dot q_{max}, \\tfrac{q_{min} - q}{\\Delta t}) \\le \\dot q \\le
    \\min(\\dot q_{max}, \\tfrac{q_{max} - q}{\\Delta t}),
    \\qquad n_i^T J_{p_i}(q) \\, \\dot q \\ge -\\gamma \\, (d_i - d_{min}).

The barrier row is the first-order condition ``d_dot >= -gamma (d - d_min)`` for one
arm/person pair (:class:`Barrier`): ``d`` is the distance between the two witness points,
``n`` the unit normal from the person's witness point to the robot's, and ``J_p`` the
linear Jacobian of the robot's witness point (``d_dot = n^T v_robot`` for a still person).
Far from the person the barrier is loose; at ``d = d_min`` the arm may not come closer;
below ``d_min`` it must move away. A joint already outside its range is never pushed
further out (its bound towards the limit is 0), nor forced back in one step.

The default backend uses the ``osqp`` package directly: the problem is set up once with
a fixed number of barrier rows (unused rows are relaxed to ``-inf <= 0 <= inf``), then
each cycle only its vectors and matrix values are updated and the solver warm-starts
from the previous solution. Any other installed `qpsolvers <https://qpsolvers.github.io>`_
backend can be selected by name (one cold ``qpsolvers.solve_problem`` call per cycle).

:meth:`SafetyFilter.filter` never raises: invalid input, an infeasible problem or a
solver failure return ``dq = 0`` (stop) with the reason in the :class:`FilterResult`.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any, Final, Protocol

import numpy as np
import scipy.sparse as sparse
from numpy.typing import ArrayLike, NDArray

from gptally._checks import finite_scalar
from gptally.errors import BackendNotInstalledError, InvalidInputError
from gptally.robot.ur5e import UR5e

__all__ = [
    "DEFAULT_D_MIN",
    "DEFAULT_GAMMA",
    "Barrier",
    "BarrierModel",
    "FilterResult",
    "QPBackendNotInstalledError",
    "SafetyFilter",
]

#: Default barrier gain gamma [1/s]: at 0.30 m from ``d_min`` the arm may close in at
#: 0.6 m/s at most, at 0.05 m at 0.1 m/s.
DEFAULT_GAMMA: Final = 2.0
#: Default minimum separation d_min between the arm's and the person's primitives [m].
DEFAULT_D_MIN: Final = 0.05

# qpsolvers backend name -> the qpsolvers extra (or package) that installs it
_QPSOLVERS_EXTRAS: Final = {
    "clarabel": "qpsolvers[clarabel]",
    "copt": "qpsolvers[copt]",
    "cvxopt": "qpsolvers[cvxopt]",
    "daqp": "qpsolvers[daqp]",
    "ecos": "qpsolvers[ecos]",
    "gurobi": "qpsolvers[gurobi]",
    "highs": "qpsolvers[highs]",
    "hpipm": "hpipm_python",
    "jaxopt_osqp": "qpsolvers[jaxopt]",
    "kvxopt": "qpsolvers[kvxopt]",
    "mosek": "qpsolvers[mosek]",
    "osqp": "qpsolvers[osqp]",
    "piqp": "qpsolvers[piqp]",
    "proxqp": "qpsolvers[proxqp]",
    "pyqpmad": "qpsolvers[pyqpmad]",
    "qpalm": "qpsolvers[qpalm]",
    "qpax": "qpsolvers[qpax]",
    "qpoases": "qpoases",
    "qpswift": "qpswift",
    "qtqp": "qpsolvers[qtqp]",
    "quadprog": "qpsolvers[quadprog]",
    "scs": "qpsolvers[scs]",
    "sip": "qpsolvers[sip]",
}

# OSQP status values (osqp.SolverStatus)
_OSQP_SOLVED: Final = 1
_OSQP_SOLVED_INACCURATE: Final = 2
_OSQP_PRIMAL_INFEASIBLE: Final = (3, 4)
_OSQP_MAX_ITER: Final = 7
_OSQP_TIME_LIMIT: Final = 8


class QPBackendNotInstalledError(BackendNotInstalledError):
    """The selected qpsolvers backend is not installed; the message says what to install.

    Attributes:
        backend: the solver name. extra / package: what ``pip install`` needs.
    """

    def __init__(self, backend: str, package: str) -> None:
        self.backend = backend
        self.extra = package
        self.package = package
        ImportError.__init__(
            self, f"QP solver {backend!r} is not installed: pip install '{package}'"
        )


class BarrierModel(Protocol):
    """What the filter needs from an arm model (:class:`~gptally.robot.UR5e` has it)."""

    @property
    def lower(self) -> NDArray[np.float64]: ...

    @property
    def upper(self) -> NDArray[np.float64]: ...

    @property
    def velocity_limit(self) -> NDArray[np.float64]: ...

    @property
    def joint_names(self) -> tuple[str, ...]: ...

    @property
    def link_names(self) -> tuple[str, ...]: ...

    def projected_point_jacobians(
        self,
        q: ArrayLike,
        link_indices: Sequence[int] | NDArray[np.int_],
        points: ArrayLike,
        directions: ArrayLike,
    ) -> NDArray[np.float64]: ...


@dataclass(frozen=True, slots=True)
class Barrier:
    """One arm/person pair for the distance barrier.

    Attributes:
        link_index: index of the robot primitive (``UR5e.link_names``) carrying the point.
        robot_point: robot witness point in the base frame, shape ``(3,)`` [m].
        normal: unit vector from the person's witness point to the robot's, ``(3,)``.
            It is normalised by the filter; a zero vector is invalid input.
        distance: distance between the two witness points [m] (negative when the
            primitives overlap).
    """

    link_index: int
    robot_point: NDArray[np.float64]
    normal: NDArray[np.float64]
    distance: float


@dataclass(frozen=True, slots=True)
class FilterResult:
    """Outcome of one filter call.

    Attributes:
        dq: the joint velocity to command, shape ``(n,)`` [rad/s]; zeros when not found.
        found: True when ``dq`` satisfies every constraint (reference passed or solved).
        status: found: ``"passthrough"`` (reference already safe, returned unchanged),
            ``"solved"``, ``"scaled"`` (an inaccurate solver answer, scaled down until it
            meets every barrier); not found: ``"infeasible"``, ``"solver_failed"``,
            ``"invalid_input"``, ``"constraint_violation"`` (a solver answer failed the
            check and could not be scaled) or ``"error"``.
        solve_time: wall time of the whole call [s].
        active: names of the constraints at their bound, e.g. ``"velocity:elbow_joint"``,
            ``"position:wrist_1_joint"``, ``"barrier[0]:gripper"``.
        reason: why the arm was stopped (empty when found).
        iterations: solver iterations (0 for passthrough or qpsolvers backends).
        dropped: barriers ignored because more than ``max_barriers`` were given (the
            farthest ones are dropped).
    """

    dq: NDArray[np.float64]
    found: bool
    status: str
    solve_time: float
    active: tuple[str, ...] = ()
    reason: str = ""
    iterations: int = 0
    dropped: int = field(default=0)


class SafetyFilter:
    """Joint-velocity QP filter with limits and distance barriers.

    Args:
        model: the arm model (default ``UR5e()``); limits and point Jacobians come from it.
        dt: control period over which position limits are enforced [s], > 0.
        gamma: barrier gain [1/s], > 0 (default :data:`DEFAULT_GAMMA`).
        d_min: minimum separation [m] (default :data:`DEFAULT_D_MIN`).
        max_barriers: barrier rows built into the problem, >= 0; beyond that the
            closest pairs are kept.
        solver: ``"osqp"`` (warm-started fast path), or the name of any installed
            qpsolvers backend (``"qpsolvers:osqp"`` runs OSQP through qpsolvers too).
        margin: the solver is asked for barrier rates ``margin`` above the bound so that
            its tolerance cannot eat into the bound [m/s], >= 0.
        eps: OSQP absolute and relative tolerance (polishing then makes the active
            set exact).
        max_iter: OSQP iteration cap.
        check_every: OSQP checks termination every this many iterations.
        fast_path: call the compiled OSQP solver object directly (osqp >= 1.0) instead
            of the slower Python wrapper methods; results are the same.

    Raises:
        InvalidInputError: a bad argument or an unknown solver name.
        QPBackendNotInstalledError: a known qpsolvers backend that is not installed.
    """

    def __init__(
        self,
        model: BarrierModel | None = None,
        *,
        dt: float = 0.002,
        gamma: float = DEFAULT_GAMMA,
        d_min: float = DEFAULT_D_MIN,
        max_barriers: int = 8,
        solver: str = "osqp",
        margin: float = 1e-4,
        eps: float = 1e-5,
        max_iter: int = 1000,
        check_every: int = 5,
        fast_path: bool = True,
    ) -> None:
        self.model: Final[BarrierModel] = model if model is not None else UR5e()
        self.dt: Final = _positive("dt", dt)
        self.gamma: Final = _positive("gamma", gamma)
        self.d_min: Final = finite_scalar("d_min", d_min)
        if not isinstance(max_barriers, int) or isinstance(max_barriers, bool) or max_barriers < 0:
            raise InvalidInputError("max_barriers", max_barriers, "expected an integer >= 0")
        self.max_barriers: Final = max_barriers
        self.margin: Final = finite_scalar("margin", margin)
        if self.margin < 0.0:
            raise InvalidInputError("margin", margin, "must be >= 0")
        self.solver: Final = solver
        self._lower = np.array(self.model.lower, dtype=np.float64)
        self._upper = np.array(self.model.upper, dtype=np.float64)
        self._vmax = np.array(self.model.velocity_limit, dtype=np.float64)
        self._n = n = self._lower.size
        self._joint_names = tuple(self.model.joint_names)
        self._link_names = tuple(self.model.link_names)
        self._rows_buffer = np.zeros((max_barriers, n))
        self._neg_vmax = -self._vmax
        self._upper_dt = self._upper / self.dt
        self._lower_dt = self._lower / self.dt
        self._inf = 1e30
        self._l = np.full(n + max_barriers, -self._inf)
        self._u = np.full(n + max_barriers, self._inf)
        self._used_rows = max_barriers
        # UR5e offers an unchecked batch row computation (inputs are checked here)
        self._fast_rows = getattr(self.model, "_projected_rows", None)
        self._qpsolvers_name: str | None = None
        self._osqp: Any = None
        if solver.startswith("qpsolvers:"):
            self._qpsolvers_name = _check_qpsolvers_backend(solver.split(":", 1)[1])
        elif solver == "osqp":
            self._setup_osqp(_positive("eps", eps), int(max_iter), int(check_every), fast_path)
        else:
            self._qpsolvers_name = _check_qpsolvers_backend(solver)

    # ------------------------------------------------------------ setup
    def _setup_osqp(self, eps: float, max_iter: int, check_every: int, fast_path: bool) -> None:
        import osqp

        n, k = self._n, self.max_barriers
        # A = [I; B] with B dense (k x n): column j holds row j, then rows n..n+k-1.
        per_column = 1 + k
        indices = np.empty((n, per_column), dtype=np.int64)
        indices[:, 0] = np.arange(n)
        indices[:, 1:] = n + np.arange(k)[None, :]
        self._a_data = np.zeros((n, per_column))
        self._a_data[:, 0] = 1.0
        # representative (nonzero) values so the pattern keeps every entry at setup
        self._a_data[:, 1:] = 1.0
        matrix = sparse.csc_matrix(
            (self._a_data.ravel(), indices.ravel(), np.arange(n + 1) * per_column),
            shape=(n + k, n),
        )
        hessian = sparse.csc_matrix((np.ones(n), np.arange(n), np.arange(n + 1)), shape=(n, n))
        solver = osqp.OSQP()
        self._inf = float(solver.constant("OSQP_INFTY"))
        self._l[:] = -self._inf
        self._u[:] = self._inf
        self._l[:n] = -self._vmax
        self._u[:n] = self._vmax
        solver.setup(
            hessian,
            np.zeros(n),
            matrix,
            self._l.copy(),
            self._u.copy(),
            verbose=False,
            warm_starting=True,
            polishing=True,
            eps_abs=eps,
            eps_rel=eps,
            max_iter=max_iter,
            check_termination=check_every,
            scaling=0,
            adaptive_rho=True,
        )
        self._a_data[:, 1:] = 0.0
        solver.update(Ax=self._a_data.ravel())
        self._osqp = solver
        # The public OSQP.update()/solve() wrap the compiled solver with copies, clipping
        # and a namespace of every info field (about 40 us per cycle here). When the
        # compiled object is there (osqp >= 1.0), call it directly; our bounds are
        # already within +-OSQP_INFTY.
        raw = getattr(solver, "_solver", None)
        self._raw = (
            raw
            if fast_path
            and raw is not None
            and all(hasattr(raw, name) for name in ("update_data_vec", "update_data_mat", "solve"))
            else None
        )

    # ------------------------------------------------------------ filter
    def filter(
        self,
        q: ArrayLike,
        dq_ref: ArrayLike,
        barriers: Sequence[Barrier] = (),
    ) -> FilterResult:
        """Filter a reference joint velocity. Never raises.

        Args:
            q: current joint positions, shape ``(n,)`` [rad].
            dq_ref: reference joint velocity, shape ``(n,)`` [rad/s].
            barriers: the arm/person pairs of this cycle (see :class:`Barrier`).

        Returns:
            The :class:`FilterResult`; ``dq`` is zero whenever ``found`` is False.
        """
        start = time.perf_counter()
        try:
            return self._filter(q, dq_ref, barriers, start)
        except Exception as error:  # never raise into the control loop
            return self._stop(start, "error", f"{type(error).__name__}: {error}")

    def _stop(self, start: float, status: str, reason: str, dropped: int = 0) -> FilterResult:
        return FilterResult(
            dq=np.zeros(self._n),
            found=False,
            status=status,
            solve_time=time.perf_counter() - start,
            reason=reason,
            dropped=dropped,
        )

    def _filter(
        self, q: ArrayLike, dq_ref: ArrayLike, barriers: Sequence[Barrier], start: float
    ) -> FilterResult:
        # Written for the control loop: few numpy calls, buffers reused. The first n
        # entries of self._l / self._u are the joint box, the next ones the barriers.
        n = self._n
        q_arr = np.asarray(q, dtype=np.float64)
        ref = np.asarray(dq_ref, dtype=np.float64)
        if q_arr.shape != (n,) or ref.shape != (n,):
            return self._stop(start, "invalid_input", f"q and dq_ref must have shape ({n},)")
        if not math.isfinite(float(q_arr @ q_arr + ref @ ref)):
            return self._stop(start, "invalid_input", "q or dq_ref contains NaN or inf")

        # joint box over one step; a joint outside its range may stay or move back
        low, high = self._l, self._u
        box_low, box_high = low[:n], high[:n]
        q_dt = q_arr * (1.0 / self.dt)
        np.subtract(self._lower_dt, q_dt, out=box_low)
        np.minimum(box_low, 0.0, out=box_low)
        np.maximum(box_low, self._neg_vmax, out=box_low)
        np.subtract(self._upper_dt, q_dt, out=box_high)
        np.maximum(box_high, 0.0, out=box_high)
        np.minimum(box_high, self._vmax, out=box_high)

        # barriers -> rows n^T J_p(q) and bounds -gamma (d - d_min)
        count = len(barriers)
        dropped = 0
        if count > self.max_barriers:
            dropped = count - self.max_barriers
            barriers = sorted(barriers, key=lambda b: float(b.distance))[: self.max_barriers]
            count = self.max_barriers
        links: list[int] = []
        if count:
            links = [int(b.link_index) for b in barriers]
            geometry = np.array([(b.robot_point, b.normal) for b in barriers], dtype=np.float64)
            distances = np.array([float(b.distance) for b in barriers])
            if geometry.shape != (count, 2, 3):
                return self._stop(start, "invalid_input", "a barrier field has a wrong shape")
            points, normals = geometry[:, 0], geometry[:, 1]
            lengths2 = np.einsum("ij,ij->i", normals, normals)
            if not math.isfinite(float(np.einsum("ijk,ijk->", geometry, geometry))) or not (
                math.isfinite(float(distances @ distances))
            ):
                return self._stop(start, "invalid_input", "a barrier contains NaN or inf", dropped)
            if float(lengths2.min()) < 1e-18:
                return self._stop(start, "invalid_input", "a barrier normal is zero", dropped)
            if min(links) < 0 or max(links) >= len(self._link_names):
                return self._stop(
                    start, "invalid_input", "a barrier link index is unknown", dropped
                )
            normals = normals / np.sqrt(lengths2)[:, None]
            rows = self._rows(q_arr, links, points, normals)
            bounds = distances - self.d_min
            bounds *= -self.gamma
            # passthrough: the reference already satisfies every constraint
            passes = bool((rows @ ref >= bounds).all())
        else:
            rows = self._rows_buffer[:0]
            bounds = rows[:, 0]
            distances = bounds
            passes = True
        if passes and (ref >= box_low).all() and (ref <= box_high).all():
            return FilterResult(
                dq=ref.copy(),
                found=True,
                status="passthrough",
                solve_time=time.perf_counter() - start,
                dropped=dropped,
            )

        if self._osqp is not None:
            x, status, reason, iterations = self._solve_osqp(ref, rows, bounds)
        else:
            x, status, reason, iterations = self._solve_qpsolvers(
                ref, box_low, box_high, rows, bounds
            )
        if x is None:
            if status == "infeasible" and count:
                closest = int(np.argmin(distances))
                reason += (
                    f" (closest pair: {self._link_names[links[closest]]} at "
                    f"{distances[closest]:.3f} m, d_min {self.d_min:.3f} m)"
                )
            return self._stop(start, status, reason, dropped)

        # enforce the box exactly, then check the barriers on what will be commanded
        np.clip(x, box_low, box_high, out=x)
        rates = rows @ x
        result_status = "solved"
        if count and not (rates >= bounds).all():
            # An inaccurate answer: keep its direction, scaled to the largest t in [0, 1]
            # with t * rates >= bounds (the box holds 0, so t * x stays in the box).
            t = _largest_safe_scale(rates, bounds)
            if t is None:
                violation = float(np.max(bounds - rates))
                return self._stop(
                    start,
                    "constraint_violation",
                    f"solver answer ({status}) misses a barrier by {violation:.3g} m/s "
                    "and no scaling of it is safe",
                    dropped,
                )
            x *= t
            rates *= t
            result_status = "scaled"
        return FilterResult(
            dq=x,
            found=True,
            status=result_status,
            solve_time=time.perf_counter() - start,
            active=self._active(x, box_low, box_high, rates, bounds, links),
            iterations=iterations,
            dropped=dropped,
        )

    def _rows(
        self,
        q: NDArray[np.float64],
        links: list[int],
        points: NDArray[np.float64],
        normals: NDArray[np.float64],
    ) -> NDArray[np.float64]:
        if self._fast_rows is not None:
            rows: NDArray[np.float64] = self._fast_rows(q, links, points, normals)
            return rows
        return np.asarray(
            self.model.projected_point_jacobians(q, links, points, normals), dtype=np.float64
        )

    def _solve_osqp(
        self,
        ref: NDArray[np.float64],
        rows: NDArray[np.float64],
        bounds: NDArray[np.float64],
    ) -> tuple[NDArray[np.float64] | None, str, str, int]:
        n, count = self._n, rows.shape[0]
        low, high, data = self._l, self._u, self._a_data
        if count:
            np.add(bounds, self.margin, out=low[n : n + count])
            data[:, 1 : 1 + count] = rows.T
        if count < self._used_rows:  # relax the rows the last cycle used
            low[n + count : n + self._used_rows] = -self._inf
            data[:, 1 + count : 1 + self._used_rows] = 0.0
        self._used_rows = count
        solver, raw = self._osqp, self._raw
        if raw is not None:
            raw.update_data_vec(q=-ref, l=low, u=high)
            raw.update_data_mat(P_x=None, P_i=None, A_x=data.ravel(), A_i=None)
            raw.solve()
            info = raw.info
            solution = raw.solution.x
        else:
            solver.update(q=-ref, l=low, u=high, Ax=data.ravel())
            result = solver.solve(raise_error=False)
            info = result.info
            solution = result.x
        status = int(info.status_val)
        iterations = int(info.iter)
        if status in (_OSQP_SOLVED, _OSQP_SOLVED_INACCURATE, _OSQP_MAX_ITER, _OSQP_TIME_LIMIT):
            # an unconverged iterate is still checked (and scaled if need be) by _filter
            x = np.array(solution, dtype=np.float64)
            if math.isfinite(float(x @ x)):
                return x, "solved" if status == _OSQP_SOLVED else str(info.status), "", iterations
            reason = "OSQP returned a non-finite solution"
            outcome = "solver_failed"
        elif status in _OSQP_PRIMAL_INFEASIBLE:
            reason = "no joint velocity satisfies the joint limits and the distance barriers"
            outcome = "infeasible"
        else:
            reason = f"OSQP status {info.status!s}"
            outcome = "solver_failed"
        # do not warm-start the next cycle from a failed iterate
        solver.warm_start(x=np.zeros(n), y=np.zeros(n + self.max_barriers))
        return None, outcome, reason, iterations

    def _solve_qpsolvers(
        self,
        ref: NDArray[np.float64],
        box_low: NDArray[np.float64],
        box_high: NDArray[np.float64],
        rows: NDArray[np.float64],
        bounds: NDArray[np.float64],
    ) -> tuple[NDArray[np.float64] | None, str, str, int]:
        import qpsolvers

        n = self._n
        problem = qpsolvers.Problem(
            P=np.eye(n),
            q=-ref,
            G=-rows if rows.shape[0] else None,
            h=-(bounds + self.margin) if rows.shape[0] else None,
            lb=box_low,
            ub=box_high,
        )
        solution = qpsolvers.solve_problem(problem, solver=str(self._qpsolvers_name))
        if solution.found and solution.x is not None and np.isfinite(solution.x).all():
            return np.array(solution.x, dtype=np.float64), "solved", "", 0
        return (
            None,
            "infeasible",
            f"{self._qpsolvers_name} found no joint velocity satisfying the joint limits and "
            "the distance barriers",
            0,
        )

    def _active(
        self,
        x: NDArray[np.float64],
        box_low: NDArray[np.float64],
        box_high: NDArray[np.float64],
        rates: NDArray[np.float64],
        bounds: NDArray[np.float64],
        links: Sequence[int],
    ) -> tuple[str, ...]:
        tol = 1e-6 + 2.0 * self.margin
        names: list[str] = []
        at_low = x <= box_low + tol
        at_high = x >= box_high - tol
        for j in np.flatnonzero(at_low | at_high):
            bound = box_low[j] if at_low[j] else box_high[j]
            kind = "velocity" if abs(abs(bound) - self._vmax[j]) <= tol else "position"
            names.append(f"{kind}:{self._joint_names[j]}")
        for i in np.flatnonzero(rates <= bounds + tol):
            names.append(f"barrier[{i}]:{self._link_names[links[int(i)]]}")
        return tuple(names)

    def __repr__(self) -> str:
        return (
            f"SafetyFilter(solver={self.solver!r}, dt={self.dt!r}, gamma={self.gamma!r}, "
            f"d_min={self.d_min!r}, max_barriers={self.max_barriers!r})"
        )


def _positive(name: str, value: float) -> float:
    number = finite_scalar(name, value)
    if number <= 0.0:
        raise InvalidInputError(name, value, "must be > 0")
    return number


def _largest_safe_scale(rates: NDArray[np.float64], bounds: NDArray[np.float64]) -> float | None:
    """Largest t in [0, 1] with t * rates >= bounds, or None when there is none."""
    high, low = 1.0, 0.0
    for rate, bound in zip(rates.tolist(), bounds.tolist(), strict=True):
        if rate > 0.0:
            low = max(low, bound / rate)
        elif rate < 0.0:
            high = min(high, bound / rate)
        elif bound > 0.0:
            return None
    return high if low <= high else None


def _check_qpsolvers_backend(name: str) -> str:
    import qpsolvers

    if name in qpsolvers.available_solvers:
        return name
    if name in _QPSOLVERS_EXTRAS:
        raise QPBackendNotInstalledError(name, _QPSOLVERS_EXTRAS[name])
    raise InvalidInputError(
        "solver",
        name,
        f"unknown QP solver; installed: {', '.join(sorted(qpsolvers.available_solvers))}",
    )
