"""A law written as one numba kernel: the contract a law plugin fulfils (docs/extending.md).

A law plugin is a subclass of :class:`KernelLaw` registered in the entry-point group ``smc.laws``
(:mod:`smc_plant_sim.registry`). It controls one joint, and gives, as class attributes:

* ``name`` (its entry point's name), ``params_type`` (its gains: a :class:`~smc_msgs_py.schema.ParamSet`, every
  field with its unit, doc and closed range), ``needs_model`` and ``surfaces`` (the ``surface`` settings it
  accepts; a law with a sliding variable of its own ignores the setting);
* ``state_names``: its own states, the columns of a joint's state row from :data:`OWN_STATE` on;
* ``reported``: the names of the (up to two) gains its kernel reports;
* ``kernel(st, p, q, r0, r1, r2, dt) -> (command, s, s', saturated, gain_a, gain_b)``: one period, a numba
  function that creates no arrays: ``st`` the joint's state row (in place), ``p`` the parameter vector, ``q`` the
  measured position, ``r0, r1, r2`` the reference and its first two derivatives, ``dt`` the period (s);

and the method ``gains() -> tuple`` (the values of ``p`` from :data:`OWN_PARAMS` on, floats or (B,) arrays).

The rest of both vectors is the project's (the ``K_*`` and ``P_*`` columns below): Levant's differentiator, the
bumpless transfer, the output limits, the surface settings and the plant's nominal model
``q'' = -w_n^2 q - d dq - c + g u``. Three kernels compose a step from them as the built-ins do:
:func:`estimate` (the differentiator and the tracking errors), :func:`model` (f and g of the nominal model) and
:func:`finish` (the transfer offset, the clamp, the last command kept). The law object (the controller node's
path), the batch rows and the offline simulator's compiled closed loop (:func:`smc_control.closed_loop.kernel_loops`)
call the same kernel.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any, ClassVar

import numpy as np

from smc_control.kernels import SURFACE_IDS, batch_inputs, hand_over, kernel_rows, levant
from smc_control.laws.base import ControllerConfig, Law, LawContext, LawOutput, check_period
from smc_msgs_py.schema import ParameterError, ParamSet
from smc_plant_sim.kernel_plant import check_class, compile_problem, is_kernel
from smc_plant_sim.kernels.common import borrowed, compose, source_hash
from smc_plant_sim.plants.base import LinearModel, Vector

if TYPE_CHECKING:
    from smc_plant_sim.registry import Entry

__all__ = ["K_OFFSET", "OWN_PARAMS", "OWN_STATE", "P_LAM", "P_SURFACE", "KernelLaw", "check_law_class", "estimate",
           "finish", "model"]

# a joint's state row: the differentiator z_0..z_5 and its started flag (smc_control.kernels.levant), the transfer
# offset, the last command, a transfer pending (smc_control.kernels.hand_over); the law's own states after them
K_Z0, K_Z1, K_Z2, K_INIT, K_OFFSET, K_U_PREV, K_TRANSFER = 0, 1, 2, 6, 7, 8, 9
OWN_STATE = 10
# the parameter vector: the differentiator's order and gains, the surface id and its slope lambda, the output
# limits, the transfer's time constant, the nominal model (1 when there is one: w_n^2, d, c, g); the law's gains after
(P_ORDER, P_DG, P_SURFACE, P_LAM, P_LO, P_HI, P_TAU, P_MODEL, P_WN2, P_DAMP, P_OFF, P_GAIN) = (
    0, 1, 7, 8, 9, 10, 11, 12, 13, 14, 15, 16)
OWN_PARAMS = 17


@borrowed
def estimate(st: np.ndarray, p: np.ndarray, q: float, r0: float, r1: float, r2: float,
             dt: float) -> tuple[float, float, float, float, float]:
    """Levant's differentiator on the measured position ``q`` (``st`` in place) and the tracking errors:
    (e, e', e'', q estimate, q' estimate)."""
    levant(st, K_Z0, int(p[P_ORDER]), q, dt, p, P_DG)
    z0, z1 = st[K_Z0], st[K_Z1]
    return z0 - r0, z1 - r1, st[K_Z2] - r2, z0, z1


@borrowed
def model(p: np.ndarray, z0: float, z1: float) -> tuple[float, float]:
    """(f, g) of the nominal model q'' = f + g u at the estimates (f = 0, g = 1 without a model)."""
    if p[P_MODEL] == 0.0:
        return 0.0, 1.0
    return -p[P_WN2] * z0 - p[P_DAMP] * z1 - p[P_OFF], p[P_GAIN]


@borrowed
def finish(st: np.ndarray, p: np.ndarray, raw: float, dt: float) -> tuple[float, bool]:
    """(command, saturated) of the law's raw command: the bumpless-transfer offset, the clamp to the output limits,
    the command kept for the next transfer."""
    cmd, total = hand_over(st, K_OFFSET, raw, dt, p[P_LO], p[P_HI], p[P_TAU])
    st[K_U_PREV] = cmd
    return cmd, (total < p[P_LO]) or (total > p[P_HI])


def _law_rows(st: np.ndarray, p: np.ndarray, q: np.ndarray, ref: np.ndarray, dt: float, out: np.ndarray) -> None:
    """A plugin's ``kernel`` (``KERNEL``) on every scenario of a batch: ``st`` (B, 1, N), ``p`` (B, P), ``q`` (B, 1),
    ``ref`` (B, 1, 3), ``out`` (B, 1, 6) (composed per law class)."""
    for b in range(st.shape[0]):
        cmd, s, ds, sat, ga, gb = KERNEL(st[b, 0], p[b], q[b, 0], ref[b, 0, 0], ref[b, 0, 1],  # type: ignore  # noqa: F821
                                         ref[b, 0, 2], dt)
        out[b, 0, 0], out[b, 0, 1], out[b, 0, 2], out[b, 0, 3], out[b, 0, 4], out[b, 0, 5] = (
            cmd, s, ds, 1.0 if sat else 0.0, ga, gb)


_ROWS: dict[Any, Any] = {}


class KernelLaw(Law):
    """A law of one joint whose period is one numba kernel (module docstring)."""

    state_names: ClassVar[tuple[str, ...]] = ()
    reported: ClassVar[tuple[str, ...]] = ()
    transfer_column = K_OFFSET
    kernel: ClassVar[Any]

    def __init__(self, params: ParamSet | None = None, *, context: LawContext, batch: int | None = None) -> None:
        if context.n_joints != 1:
            raise ParameterError(f"law {self.name} controls one joint; the plant has {context.n_joints}")
        model = context.model
        if model is not None and getattr(model, "linear_coefficients", None) is None:
            raise ParameterError(f"law {self.name} compensates a linear nominal model; {type(model).__name__} is not")
        super().__init__(params, context=context, batch=batch)
        self._p = self.kernel_params()

    def gains(self) -> tuple[Any, ...]:
        """The law's own columns of its parameter vector (from :data:`OWN_PARAMS`)."""
        return ()

    def reset(self) -> None:
        width = OWN_STATE + len(self.state_names)
        self._st = np.zeros((1, width) if self.batch is None else (self.batch, 1, width))
        self._row0 = self._st[0]
        self.reset_states()

    def reset_states(self) -> None:
        """Initial values of the law's own states (``self._st[..., 0, OWN_STATE + i]``); zero by default."""

    def kernel_params(self) -> np.ndarray:
        """The parameter vector ((P,), or (B, P) for a batch)."""
        ctx, cfg = self.context, self.context.config
        cols: dict[int, Any] = {P_ORDER: self.diff_order, P_SURFACE: SURFACE_IDS[cfg.surface],
                                P_LAM: cfg.lambda_per_s, P_LO: ctx.u_min, P_HI: ctx.u_max, P_TAU: cfg.transfer_tau_s,
                                P_GAIN: 1.0}
        cols.update({P_DG + i: g for i, g in enumerate(self.diff_gains)})
        if ctx.model is not None:
            cols[P_MODEL] = 1.0
            cols[P_WN2], cols[P_DAMP], cols[P_OFF], cols[P_GAIN] = ctx.model.linear_coefficients()  # type: ignore
        own = self.gains()
        cols.update({OWN_PARAMS + i: v for i, v in enumerate(own)})
        return kernel_rows(cols, OWN_PARAMS + len(own), self.batch)

    # -- the compiled closed loop's view (smc_control.simulator) ------------------------------------------------
    def loop_params(self) -> np.ndarray:
        return self._p

    def kernel_state(self) -> np.ndarray:
        return np.ascontiguousarray(self._st[..., 0, :])

    def load_kernel_state(self, st: np.ndarray) -> None:
        self._st[..., 0, :] = st

    @classmethod
    def rows(cls) -> Any:
        """``kernel`` over the scenarios of a batch, compiled once per law class."""
        rows = _ROWS.get(cls)
        if rows is None:
            rows = _ROWS[cls] = compose(_law_rows, {"KERNEL": cls.kernel}, f"{cls.name}_{source_hash(cls.kernel)}")
        return rows

    # -- one period ----------------------------------------------------------------------------------------------
    def step(self, t_s: float, position: Vector, reference: tuple[tuple[Any, ...], ...], dt_s: float) -> LawOutput:
        if not 0.0 < dt_s < math.inf:
            check_period(dt_s)
        j = self._joint0
        if self.batch is None:
            r = reference[0]
            nr = len(r)
            out = type(self).kernel(self._row0, self._p, float(position[j]), r[0], r[1] if nr > 1 else 0.0,
                                    r[2] if nr > 2 else 0.0, dt_s)
            if len(out) != 6:
                raise ValueError(f"law {self.name}: its kernel returned {len(out)} values; expected 6 (command, s, "
                                 "s', saturated, gain_a, gain_b)")
            cmd, s, ds, sat, ga, gb = out
            return LawOutput((float(cmd),), (s,), (ds,), (bool(sat),), self._report(ga, gb))
        q, ref = batch_inputs(self.batch, position, (j,), reference, 3)
        res = np.empty((self.batch, 1, 6))
        self.rows()(self._st, self._p, q, ref, dt_s, res)
        per = res.transpose(2, 1, 0)  # (6, 1, B)
        return LawOutput(tuple(per[0]), tuple(per[1]), tuple(per[2]), tuple(per[3] > 0.0),
                         self._report(per[4][0], per[5][0]))

    def _report(self, ga: Any, gb: Any) -> dict[str, Vector]:
        return {name: (value,) for name, value in zip(self.reported, (ga, gb), strict=False)}


def check_law_class(entry: Entry, cls: Any) -> None:
    """A law plugin against the contract (module docstring), its kernel compiled and called once on its defaults
    for a unit double integrator: ParameterError in one line naming the plugin and what is wrong."""
    who = entry.describe()
    check_class(entry, cls, KernelLaw)
    if len(cls.reported) > 2:
        raise ParameterError(f"{who}: reports {len(cls.reported)} gains; a kernel reports at most two")
    if not is_kernel(getattr(cls, "kernel", None)):
        raise ParameterError(f"{who}: kernel is not a numba kernel (decorate it with numba's @njit)")
    try:
        context = LawContext(n_joints=1, dt_s=1.0e-3, model=LinearModel((0.0, 1.0, 0.0, 1.0), "voltage"),
                             u_min=-10.0, u_max=10.0, config=ControllerConfig(surface=cls.surfaces[-1]))
        law = cls(context=context)
        st = law._row0.copy()
        out = cls.kernel(st, law._p, 0.0, 0.1, 0.0, 0.0, 1.0e-3)
        out = cls.kernel(st, law._p, 0.0, 0.1, 0.0, 0.0, 1.0e-3)
    except ParameterError as err:
        raise ParameterError(f"{who}: {err}") from None
    except Exception as err:
        if type(err).__module__.startswith("numba"):
            raise ParameterError(f"{who}: {compile_problem('kernel', err)}") from None
        raise ParameterError(f"{who}: kernel fails on the defaults: {type(err).__name__}: {err}") from None
    if not isinstance(out, tuple) or len(out) != 6:
        raise ParameterError(f"{who}: kernel returns {out!r}; expected 6 values (command, s, s', saturated, "
                             "gain_a, gain_b)")
    if not all(math.isfinite(float(v)) for v in out):
        raise ParameterError(f"{who}: kernel returns non-finite values {out!r} on its defaults")
