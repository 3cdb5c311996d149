"""Identification of the plant of eq. 1 from a recorded run: the output-error fit of free
entries of A and Bu on the sampled-data model.

The data are what a run records: the voltage u_k held over [t_k, t_k+1) (zero-order hold) and
one or more measured outputs y_i,k = c_i x_k (theta; alpha where the flexgauge was recorded).
For a parameter vector p the model x' = A(p) x + Bu(p) u is discretised exactly for the hold,

    x_(k+1) = Ad x_k + Bd u_k,    Ad = e^(A dt),  Bd = int_0^dt e^(A s) ds Bu,

and simulated from u alone (an output-error model, no measured state enters the prediction).
The fit minimises sum_i sum_k (y_i,k - c_i x_k(p, x_0))^2 / s_i^2 over p with
``scipy.optimize.least_squares``; for each p the initial state x_0 enters linearly and is
solved for exactly (variable projection), so a run need not start at rest. The scale s_i of
each output is its RMS residual from a first, unweighted pass (the maximum-likelihood weights
for white Gaussian noise of unknown variance per output). Standard errors come from the
Jacobian at the optimum, with the noise variance estimated from the residuals and corrected
for their autocorrelation (Newey-West), since quantisation noise of a slowly moving encoder is
not white. The fit uses the first part of the run; the held-out rest is predicted by the same
simulation and scored by the NRMSE fit (:func:`nrmse_fit`).

Model structures:

- :func:`slfm_structure`: the independent entries of eq. 42, a32 = A[3,2], a33 = A[3,3],
  a42 = A[4,2], b3 = Bu[3] (1-based as in the paper) with A[4,3] = -a33 and Bu[4] = -b3 tied;
  :func:`slfm_constants` says which eq. 40-41 constants they fix.
- :func:`free_entries_structure`: any entries of A and Bu marked free (``A[2,1]``, ``Bu[2]``,
  0-based numpy indices as in a scenario's ``uncertainty.matrices``), the others kept.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace

import numpy as np
from scipy.linalg import expm
from scipy.optimize import least_squares

from .errors import ConfigurationError
from .plant import SLFM_STATE_NAMES, LinearPlant, QuanserFlexLinkConstants
from .uncertainty import matrix_entry

#: The shortest record identified [s] (fit and held-out parts together).
MIN_DURATION = 2.0
#: A parameter whose standard error exceeds this fraction of its estimate is not identified (5 %:
#: well inside the +7 % of Km at which the paper's SLFM design goes unstable).
MAX_RELATIVE_SE = 0.05
#: Model structures by name (the ``--model`` of ``identify``).
MODELS = ("slfm", "state_space")


class IdentificationError(ConfigurationError):
    """The data cannot identify the model; the message is one line saying what is missing."""


# ---------------------------------------------------------------- model structures
@dataclass(frozen=True)
class Parameter:
    """One free parameter and the matrix entries it sets: (matrix, row, column, sign)."""

    name: str
    entries: tuple[tuple[str, int, int, float], ...]


@dataclass(frozen=True)
class ModelStructure:
    """A(p), Bu(p): the nominal plant with the parameters' entries set to sign * p_i."""

    nominal: LinearPlant
    parameters: tuple[Parameter, ...]
    model: str

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(p.name for p in self.parameters)

    def initial(self) -> np.ndarray:
        """The nominal values of the parameters (the starting point of the fit)."""
        firsts = (p.entries[0] for p in self.parameters)
        return np.array([sign * getattr(self.nominal, m)[i, j] for m, i, j, sign in firsts])

    def matrices(self, p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(A(p), Bu(p))."""
        mats = {"A": self.nominal.A.copy(), "Bu": self.nominal.Bu.copy()}
        for value, param in zip(p, self.parameters, strict=True):
            for m, i, j, sign in param.entries:
                mats[m][i, j] = sign * value
        return mats["A"], mats["Bu"]

    def plant(self, p: np.ndarray) -> LinearPlant:
        """The nominal plant with A(p), Bu(p) (its Bf, C, names and internal term kept)."""
        A, Bu = self.matrices(p)
        return replace(self.nominal, A=A, Bu=Bu, name="identified")


def slfm_structure(nominal: LinearPlant) -> ModelStructure:
    """The four independent entries of eq. 42 (x = [theta, alpha, theta', alpha']):
    a32 = A[3,2], a33 = A[3,3] = -A[4,3], a42 = A[4,2], b3 = Bu[3] = -Bu[4] (1-based)."""
    if nominal.state_names != SLFM_STATE_NAMES:
        raise ConfigurationError(
            f"model slfm: the base plant's states are {list(nominal.state_names)}, not the SLFM's "
            f"{list(SLFM_STATE_NAMES)}; use the state_space model with the entries you mark free"
        )
    params = (
        Parameter("a32", (("A", 2, 1, 1.0),)),
        Parameter("a33", (("A", 2, 2, 1.0), ("A", 3, 2, -1.0))),
        Parameter("a42", (("A", 3, 1, 1.0),)),
        Parameter("b3", (("Bu", 2, 0, 1.0), ("Bu", 3, 0, -1.0))),
    )
    return ModelStructure(nominal, params, "slfm")


def free_entries_structure(nominal: LinearPlant, keys: Sequence[str]) -> ModelStructure:
    """Each entry key (``A[i,j]``, ``Bu[i]``, 0-based) its own free parameter."""
    if not keys:
        raise ConfigurationError("model state_space: mark at least one entry free (--free 'A[2,1]')")
    params: list[Parameter] = []
    seen: set[str] = set()
    for key in keys:
        m, i, j, canonical = matrix_entry(str(key), nominal, "--free")
        if m not in ("A", "Bu"):
            # Bf is excited by the unknown disturbance only; C fixes the units of the state.
            raise ConfigurationError(f"--free {key}: only entries of A and Bu are identified from u and y")
        if canonical in seen:
            raise ConfigurationError(f"--free {key}: given twice")
        seen.add(canonical)
        params.append(Parameter(str(key).replace(" ", ""), ((m, i, j, 1.0),)))
    return ModelStructure(nominal, tuple(params), "state_space")


# ---------------------------------------------------------------- the sampled model
def zoh(A: np.ndarray, Bu: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Exact discretisation for a held input: (Ad, Bd) from one matrix exponential."""
    n = A.shape[0]
    M = np.zeros((n + 1, n + 1))
    M[:n, :n], M[:n, n:] = A, Bu
    E = expm(M * dt)
    return E[:n, :n], E[:n, n]


@dataclass(frozen=True)
class Response:
    """Outputs of the sampled model: forced by u (N x m) and the free-response basis
    (N x m x n, y_free = basis @ x_0)."""

    forced: np.ndarray
    basis: np.ndarray

    def outputs(self, x0: np.ndarray) -> np.ndarray:
        return self.forced + self.basis @ x0


def response(A: np.ndarray, Bu: np.ndarray, dt: float, u: np.ndarray, rows: np.ndarray) -> Response:
    """y_k = rows x_k of x_(k+1) = Ad x_k + Bd u_k, in modal coordinates.

    With Ad = V diag(lambda) V^-1 each mode is a first-order recursion, run by
    ``scipy.signal.lfilter`` (accurate to ~1e-13 where the transfer function's polynomial
    coefficients, with every pole near z = 1, lose six digits). A defective or nearly defective
    Ad falls back to the plain state recursion (exact, slower).
    """
    from scipy.signal import lfilter

    Ad, Bd = zoh(A, Bu, dt)
    lam, V = np.linalg.eig(Ad)
    N, n = len(u), A.shape[0]
    if np.linalg.cond(V) > 1e8:
        return _response_by_recursion(Ad, Bd, u, rows)
    Vi = np.linalg.inv(V)
    g = Vi @ Bd
    modes = np.empty((N, n), dtype=complex)
    with np.errstate(over="ignore", invalid="ignore"):  # a diverging trial model: inf, refused later
        for i in range(n):
            modes[:, i] = lfilter([0.0, g[i]], [1.0, -lam[i]], u)
        # lambda^k as exp(k log lambda): five times faster than complex powers, as accurate
        # (Ad = e^(A dt) is never singular, so log lambda is finite).
        powers = np.exp(np.arange(N)[:, None] * np.log(lam.astype(complex))[None, :])
        cV = rows @ V  # (m, n)
        forced = (modes @ cV.T).real
        m = rows.shape[0]
        # basis[k, i, :] = sum_j lambda_j^k (c_i V)_j (V^-1)_j,: as one product.
        W = (cV[:, :, None] * Vi[None, :, :]).transpose(1, 0, 2).reshape(n, m * n)
        basis = (powers @ W).real.reshape(N, m, n)
    return Response(forced, basis)


def _response_by_recursion(Ad: np.ndarray, Bd: np.ndarray, u: np.ndarray, rows: np.ndarray) -> Response:
    N, n = len(u), Ad.shape[0]
    x = np.zeros(n)
    Phi = np.eye(n)
    forced = np.empty((N, rows.shape[0]))
    basis = np.empty((N, rows.shape[0], n))
    for k in range(N):
        forced[k], basis[k] = rows @ x, rows @ Phi
        x = Ad @ x + Bd * u[k]
        Phi = Ad @ Phi
    return Response(forced, basis)


def nrmse_fit(y: np.ndarray, y_hat: np.ndarray) -> float:
    """The NRMSE fit in %: 100 (1 - ||y - y_hat|| / ||y - mean(y)||) (100 = exact, 0 = no better
    than the mean; MATLAB's ``compare``)."""
    spread = float(np.linalg.norm(y - np.mean(y)))
    if spread == 0.0:
        return math.nan
    return 100.0 * (1.0 - float(np.linalg.norm(y - y_hat)) / spread)


def initial_state(resp: Response, y: np.ndarray, scale: np.ndarray, stop: int) -> np.ndarray:
    """The x_0 that fits the samples before ``stop`` best (weighted linear least squares)."""
    B = (resp.basis[:stop] / scale[None, :, None]).reshape(-1, resp.basis.shape[2])
    r = ((y[:stop] - resp.forced[:stop]) / scale[None, :]).reshape(-1)
    return np.linalg.lstsq(B, r, rcond=None)[0]


# ---------------------------------------------------------------- the fit
@dataclass(frozen=True)
class Record:
    """A run as identification sees it: sample period, held voltage, measured outputs.

    ``rows[i]`` maps the state to output ``names[i]`` (theta = e1, alpha = e2 for the SLFM);
    ``y`` is N x m, ``u`` has N samples (u_k held over [t_k, t_k+1)).
    """

    dt: float
    u: np.ndarray
    y: np.ndarray
    rows: np.ndarray
    names: tuple[str, ...]

    @property
    def duration(self) -> float:
        return len(self.u) * self.dt


@dataclass
class Fit:
    """The result of :func:`identify`."""

    structure: ModelStructure
    estimates: np.ndarray
    standard_errors: np.ndarray
    covariance: np.ndarray
    x0: np.ndarray
    fit_samples: int
    #: NRMSE fit [%] of each output on the held-out samples (and on the fitted ones).
    holdout_fit: dict[str, float]
    training_fit: dict[str, float]
    residual_rms: dict[str, float]
    nfev: int
    message: str
    #: The sample period the model was fitted at [s].
    dt: float

    @property
    def plant(self) -> LinearPlant:
        return self.structure.plant(self.estimates)

    def as_dict(self) -> dict[str, dict[str, float]]:
        return {
            name: {"estimate": float(v), "standard_error": float(s)}
            for name, v, s in zip(self.structure.names, self.estimates, self.standard_errors, strict=True)
        }


def check_record(record: Record, holdout: float) -> int:
    """The number of samples to fit; IdentificationError for a record that cannot be used."""
    if not 0.0 <= holdout < 1.0:
        raise ConfigurationError(f"holdout: a fraction in [0, 1), got {holdout}")
    if not np.all(np.isfinite(record.u)):
        missing = np.count_nonzero(~np.isfinite(record.u))
        raise IdentificationError(f"no voltage: {missing} samples without one")
    if record.duration < MIN_DURATION:
        raise IdentificationError(
            f"run too short: {record.duration:.3f} s recorded, at least {MIN_DURATION:g} s needed"
        )
    if not np.all(np.isfinite(record.y)):
        bad = [n for n, col in zip(record.names, record.y.T, strict=True) if not np.all(np.isfinite(col))]
        raise IdentificationError(f"outputs {bad} have samples missing")
    if np.ptp(record.u) == 0.0:
        raise IdentificationError(f"excitation too weak: the voltage is constant ({record.u[0]:g} V)")
    return round(len(record.u) * (1.0 - holdout))


def identify(
    structure: ModelStructure,
    record: Record,
    holdout: float = 0.3,
    max_nfev: int = 200,
    max_relative_se: float = MAX_RELATIVE_SE,
) -> Fit:
    """Fit the structure's parameters to the first ``1 - holdout`` of the record.

    Raises
    ------
    IdentificationError
        One line: no voltage, a run too short, a constant voltage, a fit that did not converge
        within ``max_nfev`` evaluations, or a parameter whose standard error exceeds
        ``max_relative_se`` of its estimate (the excitation too weak to identify it).
    """
    stop = check_record(record, holdout)
    p0 = structure.initial()
    scale = np.sqrt(np.mean((record.y[:stop] - record.y[:stop].mean(axis=0)) ** 2, axis=0))
    scale = np.where(scale > 0, scale, 1.0)
    for _ in range(2):  # first pass: scaled by each output's spread; second: by its residual
        result = _least_squares(structure, record, stop, scale, p0, max_nfev)
        if result.status <= 0 or not result.success:
            raise IdentificationError(
                f"the fit did not converge: {result.message.rstrip('.')} ({result.nfev} evaluations, "
                f"max_nfev {max_nfev})"
            )
        p0 = result.x
        resp = _response(structure, record, result.x)
        x0 = initial_state(resp, record.y, scale, stop)
        res = (record.y - resp.outputs(x0))[:stop]
        rms = np.sqrt(np.mean(res**2, axis=0))
        scale = np.maximum(rms, 1e-12 * scale)
    cov = parameter_covariance(result.jac, result.fun, len(res), res.shape[1])
    se = np.sqrt(np.maximum(np.diag(cov), 0.0))
    _check_identified(structure.names, result.x, se, max_relative_se)
    y_hat = resp.outputs(x0)
    return Fit(
        structure=structure,
        estimates=result.x,
        standard_errors=se,
        covariance=cov,
        x0=x0,
        fit_samples=stop,
        holdout_fit={
            n: nrmse_fit(record.y[stop:, i], y_hat[stop:, i]) if stop < len(record.u) else math.nan
            for i, n in enumerate(record.names)
        },
        training_fit={n: nrmse_fit(record.y[:stop, i], y_hat[:stop, i]) for i, n in enumerate(record.names)},
        residual_rms={n: float(r) for n, r in zip(record.names, rms, strict=True)},
        nfev=int(result.nfev),
        message=str(result.message),
        dt=record.dt,
    )


def validation_fit(fit: Fit, record: Record) -> dict[str, float]:
    """NRMSE fit [%] of each output of another run (not used in the fit), predicted by the
    identified model from that run's voltage alone; its initial state is fitted to the run
    (as MATLAB's ``compare`` does), weighted by the fit's residual RMS of each output."""
    if not math.isclose(record.dt, fit.dt, rel_tol=1e-6):
        raise IdentificationError(
            f"the validation run is sampled at {1 / record.dt:.6g} Hz, the fit's at {1 / fit.dt:.6g} Hz"
        )
    check_record(record, 0.0)
    resp = _response(fit.structure, record, fit.estimates)
    scale = np.array([fit.residual_rms.get(n, 1.0) or 1.0 for n in record.names])
    y_hat = resp.outputs(initial_state(resp, record.y, scale, len(record.u)))
    return {n: nrmse_fit(record.y[:, i], y_hat[:, i]) for i, n in enumerate(record.names)}


def _response(structure: ModelStructure, record: Record, p: np.ndarray) -> Response:
    A, Bu = structure.matrices(p)
    return response(A, Bu, record.dt, record.u, record.rows)


def _least_squares(
    structure: ModelStructure, record: Record, stop: int, scale: np.ndarray, p0: np.ndarray, max_nfev: int
) -> object:
    """scipy's trust-region least squares on the scaled output error, x_0 projected out."""
    u_fit = record.u[:stop]
    y_fit = record.y[:stop]

    def residuals(p: np.ndarray) -> np.ndarray:
        A, Bu = structure.matrices(p)
        resp = response(A, Bu, record.dt, u_fit, record.rows)
        x0 = initial_state(resp, y_fit, scale, stop)
        r = ((y_fit - resp.outputs(x0)) / scale[None, :]).reshape(-1)
        # A trial p whose model diverges gives a large finite cost, so the step is shrunk.
        return np.nan_to_num(r, nan=1e150, posinf=1e150, neginf=-1e150)

    x_scale = np.where(p0 != 0, np.abs(p0), 1.0)
    return least_squares(residuals, p0, x_scale=x_scale, method="trf", max_nfev=max_nfev)


def parameter_covariance(jac: np.ndarray, fun: np.ndarray, samples: int, outputs: int) -> np.ndarray:
    """Covariance of the estimates from the Jacobian J of the scaled residuals r at the optimum:
    (J'J)^-1 S (J'J)^-1 with S the Newey-West long-run covariance of the scores J_k' r_k
    (Bartlett weights, lag L = 4 N^(2/9)), which for white residuals is s^2 J'J."""
    J = jac.reshape(samples, outputs, -1)
    r = fun.reshape(samples, outputs)
    g = np.einsum("kmp,km->kp", J, r)  # the score of each sample
    S = g.T @ g
    lags = int(4 * (samples / 100.0) ** (2.0 / 9.0))
    for lag in range(1, lags + 1):
        G = g[lag:].T @ g[:-lag]
        S += (1.0 - lag / (lags + 1)) * (G + G.T)
    JtJ = J.reshape(samples * outputs, -1).T @ J.reshape(samples * outputs, -1)
    inv = np.linalg.pinv(JtJ)
    dof = samples * outputs / max(samples * outputs - J.shape[2], 1)
    return dof * inv @ S @ inv


def _check_identified(names: Sequence[str], p: np.ndarray, se: np.ndarray, limit: float) -> None:
    for name, value, error in zip(names, p, se, strict=True):
        if not np.isfinite(error) or error > limit * abs(value):
            ratio = error / abs(value) if value else math.inf
            raise IdentificationError(
                f"excitation too weak to identify {name}: standard error {error:.3g} is "
                f"{100 * ratio:.0f} % of the estimate {value:.6g} (at most {100 * limit:g} %); excite "
                "more of the band (a chirp or PRBS to above the flexible mode) or longer"
            )


# ---------------------------------------------------------------- eq. 40-41
def slfm_constants(
    estimates: Mapping[str, float], covariance: np.ndarray, data_sheet: QuanserFlexLinkConstants
) -> dict[str, tuple[float, float]]:
    """What a32, a33, a42, b3 fix of the eq. 40-41 constants, given the data sheet's Jeq
    (and, for Km, its Kg and Beq): estimate and standard error (delta method) of

    - Ks = a32 Jeq (a32 = Ks / Jeq),
    - Jl = -a32 Jeq / (a32 + a42) (a32 + a42 = -Ks / Jl),
    - the torque per volt eta_g Kg eta_m Kt / Rm = b3 Jeq,
    - the total damping Beq + eta_g eta_m Kt Kg^2 Km / Rm = -a33 Jeq,
    - Km = (-a33 Jeq - Beq) / (b3 Jeq Kg): the back-EMF constant, if Beq and Kg are the data
      sheet's. Rm, Kt, eta_g and eta_m enter only through the torque per volt: one number.
    """
    keys = ("a32", "a33", "a42", "b3")
    p = np.array([estimates[k] for k in keys], dtype=float)
    Jeq, Kg, Beq = data_sheet.Jeq, data_sheet.Kg, data_sheet.Beq

    def combos(q: np.ndarray) -> np.ndarray:
        a32, a33, a42, b3 = q
        return np.array(
            [a32 * Jeq, -a32 * Jeq / (a32 + a42), b3 * Jeq, -a33 * Jeq, (-a33 * Jeq - Beq) / (b3 * Jeq * Kg)]
        )

    value = combos(p)
    step = 1e-6 * np.abs(p)
    steps = np.diag(step)
    grad = np.column_stack([(combos(p + e) - combos(p - e)) / (2 * e[i]) for i, e in enumerate(steps)])
    se = np.sqrt(np.maximum(np.diag(grad @ covariance @ grad.T), 0.0))
    names = ("Ks", "Jl", "torque_per_volt", "damping", "Km")
    return {n: (float(v), float(s)) for n, v, s in zip(names, value, se, strict=True)}
