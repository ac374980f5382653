"""A single-input single-output linear time-invariant system as a value.

After python-control: an :class:`Lti` is built from a transfer function (:func:`tf`), can be
inspected (poles, zeros, DC gain, stability, frequency response, equivalent delay), and
:meth:`Lti.sample` returns a new, discrete system and never changes the original. The timebase
is data: ``dt == 0`` is continuous time, ``dt > 0`` a system sampled every ``dt`` seconds.

Two ways to run a discrete system:

- :func:`simulate` (offline, a whole input sequence) returns a :class:`LtiResponse`;
- :class:`LtiStepper` (in the loop) holds the state in preallocated arrays and advances one
  sample per :meth:`LtiStepper.step` call, with one small matrix-vector product and no array
  allocation.

Internally the system is a state-space realisation ``(A, B, C, D)``, balanced by a diagonal
similarity transform so that transfer functions with widely spread coefficients (the
servo-hydraulic benchmark plant has a constant term of 2e13) discretise accurately.

Discrete-time convention (as :func:`scipy.signal.dlsim`): ``y[k] = C x[k] + D u[k]``,
``x[k+1] = A x[k] + B u[k]``. For a strictly proper system ``y[k]`` therefore depends on
inputs up to ``u[k-1]`` only: the output of sample ``k`` can be read before the input of sample
``k`` is applied, as in a loop that writes a command and reads a measurement every tick.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
import scipy.linalg
from numpy.typing import ArrayLike, NDArray

from substructures.controller.kernels import lti_step

__all__ = ["Lti", "LtiResponse", "LtiStepper", "simulate", "tf"]

FloatArray = NDArray[np.float64]


def _frozen(a: ArrayLike, shape: tuple[int, ...]) -> FloatArray:
    out = np.array(a, dtype=np.float64).reshape(shape)
    out.setflags(write=False)
    return out


def _trim(p: FloatArray) -> FloatArray:
    """Drop exactly zero leading coefficients (at least one coefficient is kept)."""
    nz = np.flatnonzero(p)
    return p[nz[0] :] if nz.size else np.zeros(1)


# The three conversions below are scipy.signal's (tf2ss, ss2tf, cont2discrete's "zoh") for a
# SISO system, term for term; the tests hold them equal to scipy.signal's. They are here, not
# imported, because importing scipy.signal costs about 1 s of CPU (scipy 1.17: it imports
# scipy.stats and scipy.ndimage and rewrites docstrings), once in each of the loop's rig and
# controller processes at every start, for these few lines of linear algebra.


def _tf2ss(num: FloatArray, den: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray, float]:
    """Controllable canonical realisation of ``num/den`` (trimmed, proper, ``deg den >= 1``),
    as :func:`scipy.signal.tf2ss`: ``A`` (n×n), ``B`` (n), ``C`` (n), ``D``."""
    n, d = num / den[0], den / den[0]
    k = d.size
    n = np.concatenate((np.zeros(k - n.size), n))
    A = np.vstack((-d[1:][None, :], np.eye(k - 2, k - 1)))
    B = np.eye(k - 1, 1)[:, 0]
    C = n[1:] - n[0] * d[1:]
    return A, B, C, float(n[0])


def _ss2tf(A: FloatArray, B: FloatArray, C: FloatArray, D: float) -> tuple[FloatArray, FloatArray]:
    """``(num, den)`` of a SISO realisation, as :func:`scipy.signal.ss2tf`: ``den`` the
    characteristic polynomial of ``A``, ``num = poly(A − B C) + (D − 1)·den``."""
    den = np.poly(A)
    return np.poly(A - np.outer(B, C)) + (D - 1.0) * den, den


def _zoh(A: FloatArray, B: FloatArray, dt: float) -> tuple[FloatArray, FloatArray]:
    """Zero-order-hold ``(Ad, Bd)`` over ``dt`` (s), as :func:`scipy.signal.cont2discrete`'s
    ``"zoh"``: the exponential of ``[[A, B], [0, 0]]·dt``."""
    n = A.shape[0]
    em = np.zeros((n + 1, n + 1))
    em[:n, :n] = A
    em[:n, n] = B
    ms = scipy.linalg.expm(dt * em)
    return ms[:n, :n], ms[:n, n]


@dataclass(frozen=True, eq=False)
class Lti:
    """A SISO linear time-invariant system ``(A, B, C, D)`` with timebase ``dt``.

    Build one with :func:`tf` or :meth:`Lti.from_tf`; the constructor takes a state-space
    realisation. Instances are immutable (their arrays are read-only).

    Parameters
    ----------
    A
        State matrix, shape (n, n).
    B
        Input vector, shape (n,).
    C
        Output vector, shape (n,).
    D
        Feed-through (-: output unit per input unit).
    dt
        Sample time (s); ``0`` for a continuous-time system.
    """

    A: FloatArray
    B: FloatArray
    C: FloatArray
    D: float
    dt: float = 0.0

    def __post_init__(self) -> None:
        A = np.atleast_2d(np.asarray(self.A, dtype=np.float64))
        n = A.shape[0]
        if A.shape != (n, n):
            raise ValueError(f"A must be square, got shape {A.shape}")
        object.__setattr__(self, "A", _frozen(A, (n, n)))
        object.__setattr__(self, "B", _frozen(self.B, (n,)))
        object.__setattr__(self, "C", _frozen(self.C, (n,)))
        object.__setattr__(self, "D", float(self.D))
        if not (np.isfinite(self.dt) and self.dt >= 0):
            raise ValueError(f"dt must be 0 (continuous) or a positive sample time, got {self.dt}")
        object.__setattr__(self, "dt", float(self.dt))
        if not (
            np.all(np.isfinite(self.A))
            and np.all(np.isfinite(self.B))
            and np.all(np.isfinite(self.C))
            and np.isfinite(self.D)
        ):
            raise ValueError("system matrices must be finite")

    # ------------------------------------------------------------------ construction
    @classmethod
    def from_tf(cls, num: ArrayLike, den: ArrayLike, dt: float = 0.0) -> Lti:
        """A system from transfer-function coefficients, highest power first.

        Parameters
        ----------
        num, den
            Numerator and denominator polynomials in ``s`` (continuous) or ``z`` (discrete),
            highest power first. The system must be proper: ``deg num <= deg den``.
        dt
            Sample time (s); ``0`` for continuous time.

        Raises
        ------
        ValueError
            Empty, non-finite or all-zero denominator, or an improper transfer function.
        """
        n = np.atleast_1d(np.asarray(num, dtype=np.float64))
        d = np.atleast_1d(np.asarray(den, dtype=np.float64))
        if n.ndim != 1 or d.ndim != 1 or n.size == 0 or d.size == 0:
            raise ValueError("num and den must be non-empty 1-D coefficient sequences")
        if not (np.all(np.isfinite(n)) and np.all(np.isfinite(d))):
            raise ValueError("transfer function coefficients must be finite")
        n, d = _trim(n), _trim(d)
        if not np.any(d):
            raise ValueError("the denominator of a transfer function cannot be zero")
        if n.size > d.size:
            raise ValueError(
                f"improper transfer function: numerator degree {n.size - 1} exceeds "
                f"denominator degree {d.size - 1}"
            )
        if d.size == 1:  # a static gain
            return cls(np.zeros((0, 0)), np.zeros(0), np.zeros(0), float(n[-1] / d[0]), dt)
        A, B, C, D = _tf2ss(n, d)
        # Balance A by a diagonal similarity T (A -> T^-1 A T): keeps expm accurate for badly
        # scaled coefficients; the transfer function is unchanged.
        _, (scale, _perm) = scipy.linalg.matrix_balance(A, permute=False, separate=True)
        T = scale
        A = A * (1.0 / T)[:, None] * T[None, :]
        return cls(A, B / T, C * T, D, dt)

    # ------------------------------------------------------------------ inspection
    @property
    def order(self) -> int:
        """Number of states (-)."""
        return self.A.shape[0]

    @property
    def is_discrete(self) -> bool:
        """True for a sampled system (``dt > 0``)."""
        return self.dt > 0

    def tf(self) -> tuple[FloatArray, FloatArray]:
        """Transfer-function coefficients ``(num, den)``, highest power first, ``den`` monic.

        Leading numerator coefficients that are round-off (below 1e-9 of the denominator
        coefficient of the same power) are dropped.
        """
        if self.order == 0:
            return np.array([self.D]), np.array([1.0])
        num, den = _ss2tf(self.A, self.B, self.C, self.D)
        keep = np.flatnonzero(np.abs(num) > 1e-9 * np.maximum(np.abs(den), 1e-300))
        return (num[keep[0] :] if keep.size else np.zeros(1)), den

    def poles(self) -> NDArray[np.complex128]:
        """Poles: eigenvalues of ``A`` (rad/s for continuous time, ``z`` for discrete)."""
        return np.linalg.eigvals(self.A) if self.order else np.zeros(0, dtype=complex)

    def zeros(self) -> NDArray[np.complex128]:
        """Transmission zeros: the finite generalised eigenvalues of the system pencil.

        ``det([[A − λI, B], [C, D]]) = 0``; computed from the realisation, not from polynomial
        roots, so widely spread coefficients do not spoil them.
        """
        n = self.order
        if n == 0:
            return np.zeros(0, dtype=complex)
        M = np.zeros((n + 1, n + 1))
        M[:n, :n] = self.A
        M[:n, n] = self.B
        M[n, :n] = self.C
        M[n, n] = self.D
        N = np.zeros((n + 1, n + 1))
        N[:n, :n] = np.eye(n)
        alpha, beta = scipy.linalg.eigvals(M, N, homogeneous_eigvals=True)
        scale = max(1.0, float(np.max(np.abs(self.A))))
        finite = np.abs(beta) * 1e12 * scale > np.abs(alpha)
        return alpha[finite] / beta[finite]

    def is_stable(self) -> bool:
        """Asymptotic stability: all poles in the open left half plane / inside the unit circle."""
        p = self.poles()
        if p.size == 0:
            return True
        if self.is_discrete:
            return bool(np.all(np.abs(p) < 1.0))
        return bool(np.all(p.real < 0.0))

    def require_stable(self, what: str = "system") -> Lti:
        """Return ``self``, or raise ``ValueError`` naming the unstable poles.

        Parameters
        ----------
        what
            Name of the system in the message, e.g. ``"actuator plant"``.
        """
        if not self.is_stable():
            p = self.poles()
            bad = p[np.abs(p) >= 1.0] if self.is_discrete else p[p.real >= 0.0]
            where = "on or outside the unit circle" if self.is_discrete else "in the closed RHP"
            listed = ", ".join(f"{z:.4g}" for z in bad)
            raise ValueError(f"{what} is unstable: pole(s) {listed} {where}")
        return self

    def natural_frequencies(self) -> tuple[FloatArray, FloatArray]:
        """Natural frequencies (Hz) and damping ratios (-) of the poles, ascending frequency.

        For a discrete system the poles are mapped to continuous time by ``s = ln(z)/dt``.
        Each complex pair is reported once (the member with positive imaginary part).
        """
        p = self.poles()
        if self.is_discrete:
            p = np.log(p.astype(complex)) / self.dt
        p = p[p.imag >= -1e-9 * np.maximum(1.0, np.abs(p))]
        wn = np.abs(p)
        zeta = np.where(wn > 0, -p.real / np.where(wn > 0, wn, 1.0), -1.0)
        order = np.argsort(wn)
        return wn[order] / (2 * np.pi), zeta[order]

    def freq_response(self, f_hz: ArrayLike) -> NDArray[np.complex128]:
        """Complex frequency response at frequencies ``f_hz`` (Hz).

        ``G(j 2πf)`` for continuous time, ``G(exp(j 2πf dt))`` for discrete time.
        """
        f = np.atleast_1d(np.asarray(f_hz, dtype=np.float64))
        w = 2 * np.pi * f
        s = np.exp(1j * w * self.dt) if self.is_discrete else 1j * w
        if self.order == 0:
            return np.full(f.shape, self.D, dtype=complex)
        n = self.order
        eye = np.eye(n)
        out = np.empty(f.shape, dtype=complex)
        for i, si in enumerate(s):
            out[i] = self.C @ np.linalg.solve(si * eye - self.A, self.B) + self.D
        return out

    def dc_gain(self) -> float:
        """Steady-state gain G(0) (continuous) or G(1) (discrete) (-).

        Raises
        ------
        ValueError
            The system has a pole at s = 0 (z = 1): no finite DC gain.
        """
        if self.order == 0:
            return self.D
        n = self.order
        M = (np.eye(n) - self.A) if self.is_discrete else -self.A
        if abs(np.linalg.det(M)) < 1e-300 or np.linalg.cond(M) > 1e14:
            raise ValueError("system has a pole at DC: no finite DC gain")
        return float(self.C @ np.linalg.solve(M, self.B) + self.D)

    def phase(self, f_hz: float, n_grid: int = 4000) -> float:
        """Phase of the response at ``f_hz`` (rad), unwrapped continuously from DC.

        The phase is tracked on a grid from near 0 Hz up to ``f_hz`` so that lags beyond -π are
        reported as such (e.g. a 5th-order plant at 60 Hz). A negative DC gain starts at -π.
        """
        if f_hz <= 0:
            raise ValueError(f"frequency must be positive, got {f_hz}")
        grid = np.linspace(f_hz * 1e-4, f_hz, n_grid)
        ph = np.unwrap(np.angle(self.freq_response(grid)))
        # pin the start to 0 (positive DC gain) or -π (negative) instead of an arbitrary 2πk
        start = 0.0 if self.freq_response([f_hz * 1e-4])[0].real >= 0 else -np.pi
        ph += start - 2 * np.pi * np.round((ph[0] - start) / (2 * np.pi))
        return float(ph[-1])

    def equivalent_delay(self, f_hz: float) -> float:
        """Phase delay at ``f_hz``: ``τ = −∠G(j2πf) / (2πf)`` (s).

        For a sampled system this includes the half-sample lag of the zero-order hold.
        """
        return -self.phase(f_hz) / (2 * np.pi * f_hz)

    # ------------------------------------------------------------------ transformation
    def sample(self, dt: float, method: str = "zoh") -> Lti:
        """Discretise a continuous system with sample time ``dt`` (s); returns a new system.

        ``method="zoh"`` (zero-order hold) is exact at the sample instants for an input held
        constant over each sample. Other methods of :func:`scipy.signal.cont2discrete`
        (``"foh"``, ``"bilinear"``, ...) are passed through.

        Raises
        ------
        ValueError
            The system is already discrete, or ``dt`` is not positive.
        """
        if self.is_discrete:
            raise ValueError("system is already discrete; sample() needs a continuous system")
        if not (np.isfinite(dt) and dt > 0):
            raise ValueError(f"sample time must be positive, got {dt}")
        if self.order == 0:
            return Lti(self.A, self.B, self.C, self.D, dt)
        if method == "zoh":
            Ad, Bd = _zoh(self.A, self.B, dt)
            return Lti(Ad, Bd, self.C, self.D, dt)
        import scipy.signal  # the other methods: rarely used, and the import is slow (above)

        Ad, Bd, Cd, Dd, _ = scipy.signal.cont2discrete(
            (self.A, self.B[:, None], self.C[None, :], np.array([[self.D]])), dt, method=method
        )
        return Lti(Ad, Bd[:, 0], Cd[0, :], float(Dd[0, 0]), dt)

    def stepper(self) -> LtiStepper:
        """A stateful single-step simulator of this (discrete) system, state at zero."""
        return LtiStepper(self)

    def __repr__(self) -> str:
        kind = f"dt={self.dt:g} s" if self.is_discrete else "continuous"
        return f"Lti(order={self.order}, {kind})"


def tf(num: ArrayLike, den: ArrayLike, dt: float = 0.0) -> Lti:
    """Shorthand for :meth:`Lti.from_tf`: a system from ``num/den``, highest power first.

    Examples
    --------
    >>> g = tf([1.0], [1.0, 1.0])
    >>> round(g.dc_gain(), 12)
    1.0
    >>> gd = g.sample(0.1)
    >>> round(float(gd.poles()[0].real), 6)  # exp(-0.1)
    0.904837
    """
    return Lti.from_tf(num, den, dt)


class LtiResponse(NamedTuple):
    """Result of :func:`simulate`: arrays over the samples ``k = 0 … n-1``."""

    time: FloatArray
    """Sample instants ``k·dt`` (s), shape (n,)."""
    inputs: FloatArray
    """Input ``u[k]``, shape (n,)."""
    outputs: FloatArray
    """Output ``y[k] = C x[k] + D u[k]``, shape (n,)."""
    states: FloatArray
    """State ``x[k]`` before sample ``k`` is applied, shape (n, order)."""


def simulate(sys: Lti, u: ArrayLike, x0: ArrayLike | None = None) -> LtiResponse:
    """Run a discrete system over an input sequence (offline).

    Parameters
    ----------
    sys
        A discrete system (``dt > 0``); sample a continuous one first.
    u
        Input samples, shape (n,), held constant over each sample.
    x0
        Initial state, shape (order,); zero if omitted.

    Returns
    -------
    LtiResponse
        Time, inputs, outputs and states.
    """
    if not sys.is_discrete:
        raise ValueError("simulate() needs a discrete system: call sys.sample(dt) first")
    uu = np.asarray(u, dtype=np.float64).ravel()
    n, m = uu.size, sys.order
    x = np.zeros(m) if x0 is None else np.array(x0, dtype=np.float64).reshape(m)
    X = np.empty((n, m))
    for k in range(n):
        X[k] = x
        x = sys.A @ x + sys.B * uu[k]
    y = X @ sys.C + sys.D * uu
    return LtiResponse(np.arange(n) * sys.dt, uu, y, X)


class LtiStepper:
    """Advances a discrete :class:`Lti` one sample per :meth:`step`, without allocating arrays.

    The state and the input share one preallocated vector ``z = [x; u]``; a step is one
    matrix-vector product ``w = M z`` with ``M = [[A, B], [C, D]]``, giving ``x[k+1]`` and
    ``y[k]`` together in ``w = [x[k+1]; y[k]]``, which becomes ``z`` (the next input
    overwrites ``y[k]``): one compiled kernel on the two preallocated buffers.

    Parameters
    ----------
    sys
        A discrete system.
    """

    __slots__ = ("_M", "_n", "_w", "_z", "sys")

    def __init__(self, sys: Lti) -> None:
        if not sys.is_discrete:
            raise ValueError("LtiStepper needs a discrete system: call sys.sample(dt) first")
        self.sys = sys
        n = sys.order
        self._n = n
        M = np.empty((n + 1, n + 1))
        M[:n, :n] = sys.A
        M[:n, n] = sys.B
        M[n, :n] = sys.C
        M[n, n] = sys.D
        self._M = M
        self._z = np.zeros(n + 1)
        self._w = np.zeros(n + 1)
        # compile the step's kernel (or load it from numba's cache) now, not in a loop's step
        self.step(0.0)
        self.reset()

    @property
    def state(self) -> FloatArray:
        """A copy of the current state ``x[k]``, shape (order,)."""
        return self._z[: self._n].copy()

    def reset(self, x0: ArrayLike | None = None) -> None:
        """Set the state to ``x0`` (zero if omitted)."""
        self._z[:] = 0.0
        self._w[:] = 0.0
        if x0 is not None:
            self._z[: self._n] = np.asarray(x0, dtype=np.float64).reshape(self._n)

    def output(self, u: float = 0.0) -> float:
        """``y[k] = C x[k] + D u`` without advancing the state."""
        n = self._n
        return float(self._M[n, :n] @ self._z[:n]) + self.sys.D * u

    def step(self, u: float) -> float:
        """Apply input ``u[k]``; return ``y[k]`` and advance the state to ``x[k+1]``.

        The compiled kernel :func:`~substructures.controller.kernels.lti_step`.
        """
        return lti_step(self._M, self._z, self._w, float(u))
