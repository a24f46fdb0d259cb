"""
Nonlinear model of the Feedback 33-220 twin rotor MIMO system (TRMS), ROS-free.

The model is the Euler-Lagrange model of Tastemirov, Lecchini-Visintini and Morales-Viviescas
(2017), "Complete dynamic model of the Twin Rotor MIMO System (TRMS) with experimental
validation" ("Model A" of ``shared/reference/trms-model.md``).  The parameter values are those
of ``Model/load_TRMS_Model_Parameters.m`` in the MIT-licensed ``oelisei/TRMS`` repository, the
equations were reconstructed from its Simulink diagram (``lib_Lagrangian_Model_Nonlinear``).

States, inputs, outputs
-----------------------
:math:`x = (\\psi, \\dot\\psi, \\phi, \\dot\\phi, \\omega_m, \\omega_t)`: pitch [rad], pitch
rate, yaw [rad], yaw rate, main and tail rotor speeds [rad/s].  Inputs
:math:`u = (u_m, u_t)`, the main and tail motor voltages, saturated to +-2.5 V as on the rig.
Outputs ``('pitch', 'yaw')`` in rad; :meth:`TrmsPlant.velocity` gives the two rates.

Equations
---------
Motors (armature inductance neglected) and the net torque on each rotor:

.. math::

    I_m = \\frac{k_{um} u_m - k_{vm}\\omega_m}{R_m}, \\qquad
    \\tau_m = k_{tm} I_m - f_{vm}\\omega_m - C_{rm}\\omega_m|\\omega_m|

(and the same with index t for the tail).  With :math:`H(\\psi) = H_z\\cos\\psi + H_y\\sin\\psi`,
:math:`M_{11} = I_\\psi - I_{t1}`, :math:`M_{22}(\\psi) = I_\\phi + (I_c - I_{m1})\\cos^2\\psi`,

.. math::

    f_1 &= -\\tfrac12 I_c \\dot\\phi^2 \\sin 2\\psi - I_{m1}\\omega_m\\dot\\phi\\sin\\psi
           + G_z\\sin\\psi - G_y\\cos\\psi + C_{tm}\\omega_m|\\omega_m| l_m
           - f_{v\\psi}\\dot\\psi - f_{c\\psi}\\tanh(20\\dot\\psi)
           - (k_{tt} I_t - f_{vt}\\omega_t) \\\\
    f_2 &= H'(\\psi)\\dot\\psi^2 + I_c\\dot\\phi\\dot\\psi\\sin 2\\psi
           + I_{m1}\\omega_m\\dot\\psi\\sin\\psi + C_{tt}\\omega_t|\\omega_t| l_t\\cos\\psi
           - f_{v\\phi}\\dot\\phi - f_{c\\phi}\\tanh(20\\dot\\phi) - C_c(\\phi - \\phi_0)
           - \\cos\\psi\\,\\bigl(I_{m1}\\dot\\psi\\dot\\phi\\sin\\psi
                            + k_{tm} I_m - f_{vm}\\omega_m\\bigr)

with :math:`H' = -H_z\\sin\\psi + H_y\\cos\\psi`.  The mass matrix couples the two angles,
:math:`M_{11}\\ddot\\psi - H\\ddot\\phi = f_1`, :math:`M_{22}\\ddot\\phi - H\\ddot\\psi = f_2`, so

.. math::

    \\ddot\\psi = \\frac{f_1 + (H / M_{22}) f_2}{M_{11} - H^2 / M_{22}}, \\qquad
    \\ddot\\phi = \\frac{f_2 + H\\ddot\\psi}{M_{22}}, \\\\
    \\dot\\omega_m = \\frac{\\tau_m}{I_{m1}} + \\dot\\psi\\dot\\phi\\sin\\psi
                     - \\ddot\\phi\\cos\\psi, \\qquad
    \\dot\\omega_t = \\frac{\\tau_t}{I_{t1}} - \\ddot\\psi.

Notes on the reconstruction:

* The diagram divides by :math:`M_{11} - H/M_{22}` (one factor of H, dimensionally
  inconsistent); eliminating the 2x2 mass matrix gives :math:`H^2`, which is used here.  The
  equilibria do not depend on the mass matrix at all, so H versus :math:`H^2` only changes the
  transients (the pitch oscillation at rest: 2.19 rad/s with :math:`H^2`, 1.55 rad/s with H).
* The diagram carries the rotor drag :math:`C_{rm}\\omega_m|\\omega_m|` into the yaw equation
  twice with opposite signs (likewise :math:`C_{rt}` into pitch); the pairs cancel and are
  left out above.  The body thus feels the motor torque minus bearing friction as reaction.
* Coulomb friction is smoothed with :math:`\\tanh(20 v)` as in the source implementation
  (:attr:`TrmsParameters.coulomb_slope`).
* Signs: a positive main voltage lifts the nose (pitch up) and turns the beam to negative yaw
  by reaction; a positive tail voltage turns it to positive yaw and tilts the pitch down by the
  tail motor's reaction.  With zero input the beam hangs at
  :math:`\\psi_0 = \\operatorname{atan}(G_y/G_z) \\approx -0.537` rad; the cable spring
  :math:`C_c` gives the yaw an equilibrium for every constant input.
* The model has no mechanical pitch or yaw stops and the cable spring is linear however far
  the beam turns (a constant full tail voltage settles at 11 to 13 rad of yaw).

Numerics
--------
The input is held over each sample (zero-order hold), so the right-hand side is smooth inside
a sample and fixed-step classical RK4 on ``substeps`` equal sub-intervals is accurate.  The
model is not stiff: the largest Jacobian eigenvalue modulus over the equilibria of the input box
(:func:`fastest_rate`) is 4.3 1/s (the tail rotor at full speed, time constant 0.23 s; the main
rotor's is 0.53 s, the pitch pendulum oscillates at 2.2 rad/s, the yaw at 0.35 rad/s).  The
automatic choice (:func:`auto_substeps`) makes every internal step satisfy both
:math:`h_{sub}\\,\\rho \\le 0.05` and :math:`h_{sub} \\le 5` ms, i.e. two RK4 steps per
0.01 s sample.  Measured against a 100-substep run over 30 s of random full-range inputs
(rotors reversing, where :math:`\\omega|\\omega|` is only once differentiable and RK4 loses
order) the output error is 4e-6 rad with one substep, 2e-7 rad with two and 3e-8 with four;
with inputs that keep the rotors turning one way it falls 16-fold per halving of the step
(fourth order), 7e-10 rad at 5 ms.  Every step is plain scalar ``math`` code (measured 35 us
per 0.01 s sample with two substeps, 20 us with one, on a 2-core x86 box; the same RK4 on
NumPy state arrays measured 215 us: for six states the array overhead dominates),
deterministic, and raises
:class:`~trms_sim.linear.PlantDivergedError` instead of returning a non-finite state.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from dataclasses import fields
from typing import Any
from typing import Callable
from typing import Sequence

import numpy as np
from numpy.typing import NDArray

from trms_sim.linear import PlantDivergedError
from trms_sim.linear import PlantInputError

FloatArray = NDArray[np.float64]

__all__ = [
    'DEFAULT_SAMPLE_TIME',
    'INPUT_LIMIT',
    'INPUT_UNITS',
    'MAX_SUBSTEP',
    'OUTPUT_UNITS',
    'PlantDivergedError',
    'PlantInputError',
    'RK4_STEP_BOUND',
    'STATE_NAMES',
    'TrmsParameters',
    'TrmsPlant',
    'auto_substeps',
    'fastest_rate',
    'trms_derivative',
]

#: Default sample time of :class:`TrmsPlant` in seconds.
DEFAULT_SAMPLE_TIME = 0.01
#: Motor voltage limit (both inputs) in volts: "Motors' control voltages range from -2.5V to
#: 2.5V" (``oelisei/TRMS`` ``Model/load_TRMS_Linear_Model.m``; saturation blocks +-2.5).
INPUT_LIMIT = 2.5
#: The units of the outputs (pitch, yaw) and of the inputs (main, tail motor voltage).
OUTPUT_UNITS = ('rad', 'rad')
INPUT_UNITS = ('V', 'V')
#: Bound on :math:`h_{sub}\rho` (internal step times the fastest Jacobian eigenvalue modulus);
#: RK4's relative error per step on :math:`\dot x = \lambda x` is about
#: :math:`(h\lambda)^5/120 \approx 3\cdot 10^{-9}` here.
RK4_STEP_BOUND = 0.05
#: Longest internal RK4 step in seconds, whatever the eigenvalues say (margin for transients
#: far from the equilibria the eigenvalues are taken at).
MAX_SUBSTEP = 0.005
#: Names of the six states, in order.
STATE_NAMES = ('pitch', 'pitch_rate', 'yaw', 'yaw_rate', 'main_rotor_speed', 'tail_rotor_speed')

# Paper pairs (first value, second value) of the thrust and drag coefficients; the reference
# reads the first as omega >= 0 and the second as omega < 0 (not verified against the paper).
_CTM_PAIR = (1.4971e-5, 8.9974e-6)
_CTT_PAIR = (3.7755e-6, 2.3046e-6)
_CRM_PAIR = (5.0582e-7, 4.5047e-7)
_CRT_PAIR = (9.7031e-8, 9.9176e-8)

# Parameters that must be > 0, and those that must be >= 0.
_POSITIVE = ('lm', 'lt', 'rm', 'rt', 'ktm', 'ktt', 'im1', 'it1', 'ipsi', 'iphi', 'coulomb_slope')
_NON_NEGATIVE = ('kvm', 'kvt', 'ic', 'fvpsi', 'fcpsi', 'fvphi', 'fcphi', 'fvm', 'fvt', 'ctm',
                 'ctt', 'crm', 'crt', 'cc', 'ctm_pos', 'ctm_neg', 'ctt_pos', 'ctt_neg',
                 'crm_pos', 'crm_neg', 'crt_pos', 'crt_neg')


@dataclass(frozen=True)
class TrmsParameters:
    """
    Physical parameters of the TRMS (SI units), Tastemirov et al. (2017).

    Defaults are verbatim from ``Model/load_TRMS_Model_Parameters.m`` of ``oelisei/TRMS``
    (MIT), "the nonlinear TRMS model parameters obtained by Tastemirov, Lecchini-Visintini and
    Morales (2017)"; names are the source's symbols in lower case.

    Attributes
    ----------
    lm, lt
        Main and tail arm lengths [m] (0.254, 0.275).
    rm, rt
        Motor armature resistances [ohm] (8, 8).
    kvm, kvt
        Back-EMF constants [V s/rad] (0.0202).
    ktm, ktt
        Torque constants [N m/A] (0.0202).
    kum, kut
        Input gains of the main and tail motor drives (8.5, 6.5).
    im1, it1
        Main and tail rotor inertias [kg m^2] (1.7249e-4, 3.2170e-5).
    ipsi, iphi, ic
        Pitch inertia, yaw inertia and the :math:`\\cos^2\\psi` part of the yaw inertia
        [kg m^2] (6.1644e-2, 2.1117e-2, 8.3286e-2).
    fvpsi, fcpsi, fvphi, fcphi
        Viscous [N m s/rad] and Coulomb [N m] friction of pitch and yaw.
    fvm, fvt
        Viscous friction of the rotor bearings [N m s/rad].
    ctm, ctt, crm, crt
        Thrust (``ct*``) and drag (``cr*``) coefficients [N s^2/rad^2] used when
        ``direction_dependent`` is False (the default): the averages of the paper's pairs for
        the two rotation directions, as the source script uses them.
    cc
        Cable spring stiffness [N m/rad] (9.8664e-3).
    gz, gy
        Gravity torque coefficients [N m] (-0.25254, 0.15032): the gravity torque on pitch
        is :math:`G_z\\sin\\psi - G_y\\cos\\psi`.
    hz, hy
        Pitch-yaw coupling inertia coefficients [kg m^2] (-1.9525e-3, 6.6120e-3).
    ctm_pos, ctm_neg, ctt_pos, ctt_neg, crm_pos, crm_neg, crt_pos, crt_neg
        The paper's direction-dependent coefficients, used instead of the averages when
        ``direction_dependent`` is True: ``*_pos`` for :math:`\\omega \\ge 0`, ``*_neg`` for
        :math:`\\omega < 0`.  **Which value of each published pair belongs to which direction
        is an assumption** (the first to positive rotation, the direction that gives the larger
        main thrust) that has not been checked against the paper.
    direction_dependent
        Use the ``*_pos``/``*_neg`` coefficients (False: the averages).
    coulomb_slope
        Slope of the ``tanh`` that smooths Coulomb friction [s/rad] (20, as in the source).

    Raises
    ------
    ValueError
        If a value is not a finite number, a length, resistance, torque constant or inertia is
        not positive, a back-EMF, friction, thrust, drag or stiffness coefficient is negative
        (zeros are allowed, e.g. for a frictionless energy check), or the mass
        matrix is not positive definite for every pitch angle.
    """

    lm: float = 0.254
    lt: float = 0.275
    rm: float = 8.0
    rt: float = 8.0
    kvm: float = 0.0202
    kvt: float = 0.0202
    ktm: float = 0.0202
    ktt: float = 0.0202
    kum: float = 8.5
    kut: float = 6.5
    im1: float = 1.7249e-4
    it1: float = 3.2170e-5
    ipsi: float = 6.1644e-2
    iphi: float = 2.1117e-2
    ic: float = 8.3286e-2
    fvpsi: float = 4.2150e-4
    fcpsi: float = 4.0548e-4
    fvphi: float = 1.1243e-4
    fcphi: float = 1.1758e-5
    fvm: float = 4.1993e-6
    fvt: float = 3.2498e-6
    ctm: float = (_CTM_PAIR[0] + _CTM_PAIR[1]) / 2
    ctt: float = (_CTT_PAIR[0] + _CTT_PAIR[1]) / 2
    crm: float = (_CRM_PAIR[0] + _CRM_PAIR[1]) / 2
    crt: float = (_CRT_PAIR[0] + _CRT_PAIR[1]) / 2
    cc: float = 9.8664e-3
    gz: float = -0.25254
    gy: float = 0.15032
    hz: float = -1.9525e-3
    hy: float = 6.6120e-3
    ctm_pos: float = _CTM_PAIR[0]
    ctm_neg: float = _CTM_PAIR[1]
    ctt_pos: float = _CTT_PAIR[0]
    ctt_neg: float = _CTT_PAIR[1]
    crm_pos: float = _CRM_PAIR[0]
    crm_neg: float = _CRM_PAIR[1]
    crt_pos: float = _CRT_PAIR[0]
    crt_neg: float = _CRT_PAIR[1]
    direction_dependent: bool = False
    coulomb_slope: float = 20.0

    def __post_init__(self) -> None:
        for item in fields(self):
            name = item.name
            value = getattr(self, name)
            if name == 'direction_dependent':
                if not isinstance(value, (bool, np.bool_)):
                    raise ValueError(f'TrmsParameters.direction_dependent must be a bool, '
                                     f'got {value!r}')
                object.__setattr__(self, name, bool(value))
                continue
            if isinstance(value, (bool, np.bool_)):
                raise ValueError(f'TrmsParameters.{name} must be a number, got {value!r}')
            try:
                number = float(value)
            except (TypeError, ValueError):
                raise ValueError(
                    f'TrmsParameters.{name} must be a number, got {value!r}') from None
            if not math.isfinite(number):
                raise ValueError(f'TrmsParameters.{name} must be finite, got {value!r}')
            object.__setattr__(self, name, number)
        for name in _POSITIVE:
            if not getattr(self, name) > 0.0:
                raise ValueError(f'TrmsParameters.{name} must be > 0, got {getattr(self, name)!r}')
        for name in _NON_NEGATIVE:
            if getattr(self, name) < 0.0:
                raise ValueError(f'TrmsParameters.{name} must be >= 0, '
                                 f'got {getattr(self, name)!r}')
        m11 = self.ipsi - self.it1
        m22_min = min(self.iphi, self.iphi + self.ic - self.im1)
        if m11 <= 0.0 or m22_min <= 0.0 or m11 - (self.hz ** 2 + self.hy ** 2) / m22_min <= 0.0:
            raise ValueError(
                'TrmsParameters: the mass matrix [[ipsi - it1, -H], [-H, iphi + (ic - im1) '
                'cos^2 psi]] must be positive definite for every pitch (needs ipsi > it1, '
                f'iphi + ic > im1 and a small hz, hy); got ipsi={self.ipsi!r}, it1={self.it1!r}, '
                f'iphi={self.iphi!r}, ic={self.ic!r}, im1={self.im1!r}, hz={self.hz!r}, '
                f'hy={self.hy!r}')

    @property
    def rest_pitch(self) -> float:
        """
        Pitch at rest with zero input, :math:`\\operatorname{atan}(G_y/G_z)` [rad].

        The stable branch: the gravity torque :math:`G_z\\sin\\psi - G_y\\cos\\psi =
        -R\\sin(\\psi - \\psi_0)`, :math:`R = \\sqrt{G_z^2 + G_y^2}`, restores towards
        :math:`\\psi_0 = \\operatorname{atan2}(-G_y, -G_z)` (-0.5369 rad for the defaults).
        """
        return math.atan2(-self.gy, -self.gz)

    def coefficients(self) -> tuple[float, float, float, float, float, float, float, float]:
        """
        Thrust and drag coefficients ``(ctm+, ctm-, ctt+, ctt-, crm+, crm-, crt+, crt-)``.

        The ``+`` value applies for :math:`\\omega \\ge 0`, the ``-`` value for
        :math:`\\omega < 0`; both are the averages unless ``direction_dependent``.
        """
        if self.direction_dependent:
            return (self.ctm_pos, self.ctm_neg, self.ctt_pos, self.ctt_neg,
                    self.crm_pos, self.crm_neg, self.crt_pos, self.crt_neg)
        return (self.ctm, self.ctm, self.ctt, self.ctt, self.crm, self.crm, self.crt, self.crt)


# --------------------------------------------------------------------------------------------
# Right-hand side and integrator
# --------------------------------------------------------------------------------------------

def _make_rhs(p: TrmsParameters, phi0: float) -> Callable[..., tuple[float, ...]]:
    """The right-hand side as a closure over the parameters, scalar ``math`` only."""
    sin, cos, tanh = math.sin, math.cos, math.tanh
    lm, lt = p.lm, p.lt
    kvm, kvt, ktm, ktt = p.kvm, p.kvt, p.ktm, p.ktt
    gm, gt = p.kum / p.rm, p.kut / p.rt          # I = gm um - km wm
    km, kt = kvm / p.rm, kvt / p.rt
    im1, it1, ic = p.im1, p.it1, p.ic
    icm = p.ic - p.im1
    iphi = p.iphi
    m11 = p.ipsi - p.it1
    fvpsi, fcpsi, fvphi, fcphi = p.fvpsi, p.fcpsi, p.fvphi, p.fcphi
    fvm, fvt = p.fvm, p.fvt
    ctm_p, ctm_n, ctt_p, ctt_n, crm_p, crm_n, crt_p, crt_n = p.coefficients()
    cc, gz, gy, hz, hy = p.cc, p.gz, p.gy, p.hz, p.hy
    slope = p.coulomb_slope

    def rhs(psi: float, dpsi: float, phi: float, dphi: float, wm: float, wt: float,
            um: float, ut: float) -> tuple[float, float, float, float, float, float]:
        s = sin(psi)
        c = cos(psi)
        i_m = gm * um - km * wm
        i_t = gt * ut - kt * wt
        if wm >= 0.0:
            wm2 = wm * wm
            ctm, crm = ctm_p, crm_p
        else:
            wm2 = -wm * wm
            ctm, crm = ctm_n, crm_n
        if wt >= 0.0:
            wt2 = wt * wt
            ctt, crt = ctt_p, crt_p
        else:
            wt2 = -wt * wt
            ctt, crt = ctt_n, crt_n
        # Motor torque minus bearing friction: drives the rotor, reacts on the body.
        qm = ktm * i_m - fvm * wm
        qt = ktt * i_t - fvt * wt
        h = hz * c + hy * s
        m22 = iphi + icm * c * c
        dpsi_dphi_s = dpsi * dphi * s
        f1 = (-ic * dphi * dphi * s * c - im1 * wm * dphi * s + gz * s - gy * c
              + ctm * wm2 * lm - fvpsi * dpsi - fcpsi * tanh(slope * dpsi) - qt)
        f2 = ((hy * c - hz * s) * dpsi * dpsi + 2.0 * ic * dpsi_dphi_s * c
              + im1 * wm * dpsi * s + ctt * wt2 * lt * c - fvphi * dphi
              - fcphi * tanh(slope * dphi) - cc * (phi - phi0) - c * (im1 * dpsi_dphi_s + qm))
        h_m22 = h / m22
        ddpsi = (f1 + h_m22 * f2) / (m11 - h * h_m22)
        ddphi = (f2 + h * ddpsi) / m22
        dwm = (qm - crm * wm2) / im1 + dpsi_dphi_s - ddphi * c
        dwt = (qt - crt * wt2) / it1 - ddpsi
        return dpsi, ddpsi, dphi, ddphi, dwm, dwt

    return rhs


def _make_integrator(rhs: Callable[..., tuple[float, ...]], sample_time: float,
                     substeps: int) -> Callable[..., tuple[float, ...]]:
    """Classical RK4 over one sample with ``substeps`` equal steps and the input held."""
    dt = sample_time / substeps
    half = 0.5 * dt
    sixth = dt / 6.0
    count = range(substeps)

    def advance(x0: float, x1: float, x2: float, x3: float, x4: float, x5: float,
                um: float, ut: float) -> tuple[float, float, float, float, float, float]:
        for _ in count:
            a0, a1, a2, a3, a4, a5 = rhs(x0, x1, x2, x3, x4, x5, um, ut)
            b0, b1, b2, b3, b4, b5 = rhs(x0 + half * a0, x1 + half * a1, x2 + half * a2,
                                         x3 + half * a3, x4 + half * a4, x5 + half * a5, um, ut)
            c0, c1, c2, c3, c4, c5 = rhs(x0 + half * b0, x1 + half * b1, x2 + half * b2,
                                         x3 + half * b3, x4 + half * b4, x5 + half * b5, um, ut)
            d0, d1, d2, d3, d4, d5 = rhs(x0 + dt * c0, x1 + dt * c1, x2 + dt * c2,
                                         x3 + dt * c3, x4 + dt * c4, x5 + dt * c5, um, ut)
            x0 += sixth * (a0 + 2.0 * (b0 + c0) + d0)
            x1 += sixth * (a1 + 2.0 * (b1 + c1) + d1)
            x2 += sixth * (a2 + 2.0 * (b2 + c2) + d2)
            x3 += sixth * (a3 + 2.0 * (b3 + c3) + d3)
            x4 += sixth * (a4 + 2.0 * (b4 + c4) + d4)
            x5 += sixth * (a5 + 2.0 * (b5 + c5) + d5)
        return x0, x1, x2, x3, x4, x5

    return advance


def trms_derivative(state: Any, u: Any, parameters: TrmsParameters | None = None,
                    phi0: float = 0.0) -> FloatArray:
    """
    :math:`\\dot x = f(x, u)` of the TRMS (no input saturation), shape (6,).

    Parameters
    ----------
    state
        :math:`(\\psi, \\dot\\psi, \\phi, \\dot\\phi, \\omega_m, \\omega_t)`.
    u
        :math:`(u_m, u_t)` in volts, used as given.
    parameters
        :class:`TrmsParameters` (None: the defaults).
    phi0
        Cable-neutral yaw [rad].

    Raises
    ------
    PlantInputError
        If ``state`` does not hold six finite numbers or ``u`` two.
    """
    p = TrmsParameters() if parameters is None else parameters
    x = _check_vector('state', state, 6)
    v = _check_vector('u', u, 2)
    return np.array(_make_rhs(p, _finite_float('phi0', phi0))(*x, *v))


def _jacobian(rhs: Callable[..., tuple[float, ...]], x: Sequence[float],
              u: Sequence[float]) -> FloatArray:
    """Central-difference Jacobian of ``rhs`` with respect to the state at (x, u)."""
    jac = np.empty((6, 6))
    for j in range(6):
        step = 1e-6 * max(1.0, abs(x[j]))
        up = list(x)
        down = list(x)
        up[j] += step
        down[j] -= step
        jac[:, j] = (np.array(rhs(*up, *u)) - np.array(rhs(*down, *u))) / (2.0 * step)
    return jac


def fastest_rate(parameters: TrmsParameters | None = None, phi0: float = 0.0) -> float:
    """
    Largest eigenvalue modulus [1/s] of the Jacobian over the corners of the input box.

    The Jacobian is taken at the equilibria for :math:`u \\in \\{-2.5, 0, 2.5\\}^2` (nine
    points: rotors at rest and at full speed in both directions, the pitch and the Coulomb
    friction at their rest values).  4.29 1/s for the default parameters (tail rotor at full
    speed).
    """
    p = TrmsParameters() if parameters is None else parameters
    rhs = _make_rhs(p, phi0)
    rate = 0.0
    for um in (-INPUT_LIMIT, 0.0, INPUT_LIMIT):
        for ut in (-INPUT_LIMIT, 0.0, INPUT_LIMIT):
            try:
                x = _equilibrium(p, phi0, um, ut)
            except ValueError:
                continue  # no pitch equilibrium at this corner: nothing to linearise about
            rate = max(rate, float(np.max(np.abs(np.linalg.eigvals(_jacobian(rhs, x,
                                                                              (um, ut)))))))
    return rate


def auto_substeps(sample_time: float, parameters: TrmsParameters | None = None,
                  phi0: float = 0.0) -> int:
    """
    Number of RK4 steps per sample chosen from the fastest Jacobian eigenvalue.

    The fewest with :math:`h_{sub}\\rho \\le` :data:`RK4_STEP_BOUND` and
    :math:`h_{sub} \\le` :data:`MAX_SUBSTEP`, with :math:`\\rho` from :func:`fastest_rate`.
    For the default parameters the bound on :math:`h_{sub}` is 5 ms (the eigenvalue bound
    allows 11.7 ms), so 2 substeps at 0.01 s.
    """
    h = _check_sample_time(sample_time)
    rate = fastest_rate(parameters, phi0)
    longest = MAX_SUBSTEP if rate == 0.0 else min(MAX_SUBSTEP, RK4_STEP_BOUND / rate)
    return max(1, math.ceil(h / longest * (1.0 - 1e-12)))


def _equilibrium(p: TrmsParameters, phi0: float, um: float,
                 ut: float) -> tuple[float, float, float, float, float, float]:
    """
    Stable equilibrium for a constant (already saturated) input, in closed form.

    At rest (:math:`\\dot\\psi = \\dot\\phi = 0`, all accelerations 0) the rotor equations
    give :math:`\\tau = 0`, a quadratic in :math:`\\omega`; then :math:`f_1 = 0` is
    :math:`-R\\sin(\\psi - \\psi_0) + C_{tm}\\omega_m|\\omega_m| l_m -
    C_{rt}\\omega_t|\\omega_t| = 0` and :math:`f_2 = 0` is linear in :math:`\\phi`.
    """
    ctm_p, ctm_n, ctt_p, ctt_n, crm_p, crm_n, crt_p, crt_n = p.coefficients()

    def rotor_speed(v: float, gain: float, r: float, kv: float, kt: float, fv: float,
                    cr_p: float, cr_n: float) -> float:
        # kt (gain v - kv w) / r - fv w - cr w|w| = 0; sign(w) = sign(v), stable root.
        drive = kt * gain * abs(v) / r
        damping = kt * kv / r + fv
        cr = cr_p if v >= 0.0 else cr_n
        if drive == 0.0:
            return 0.0
        if damping == 0.0 and cr == 0.0:
            raise ValueError(f'no rotor equilibrium for u=({um!r}, {ut!r}): a rotor has '
                             'neither back-EMF, friction nor drag')
        speed = 2.0 * drive / (damping + math.sqrt(damping * damping + 4.0 * cr * drive))
        return math.copysign(speed, v)

    wm = rotor_speed(um, p.kum, p.rm, p.kvm, p.ktm, p.fvm, crm_p, crm_n)
    wt = rotor_speed(ut, p.kut, p.rt, p.kvt, p.ktt, p.fvt, crt_p, crt_n)
    wm2 = wm * abs(wm)
    wt2 = wt * abs(wt)
    ctm = ctm_p if wm >= 0.0 else ctm_n
    ctt = ctt_p if wt >= 0.0 else ctt_n
    crm = crm_p if wm >= 0.0 else crm_n
    crt = crt_p if wt >= 0.0 else crt_n
    reach = math.hypot(p.gz, p.gy)
    torque = ctm * wm2 * p.lm - crt * wt2
    if reach == 0.0 or abs(torque) > reach:
        raise ValueError(f'no pitch equilibrium for u=({um!r}, {ut!r}): rotor torque '
                         f'{torque:.6g} N m exceeds the largest gravity torque {reach:.6g} N m')
    psi = p.rest_pitch + math.asin(torque / reach)
    c = math.cos(psi)
    yaw_torque = c * (ctt * wt2 * p.lt - crm * wm2)
    if p.cc == 0.0:
        if yaw_torque != 0.0:
            raise ValueError(f'no yaw equilibrium for u=({um!r}, {ut!r}) without a cable spring '
                             f'(cc = 0): net yaw torque {yaw_torque:.6g} N m')
        phi = phi0
    else:
        phi = phi0 + yaw_torque / p.cc
    return psi, 0.0, phi, 0.0, wm, wt


# --------------------------------------------------------------------------------------------
# Validation helpers
# --------------------------------------------------------------------------------------------

def _finite_float(name: str, value: Any) -> float:
    if isinstance(value, (str, bytes)):
        raise ValueError(f'{name} must be a finite number, got {value!r}')
    try:
        number = float(value)
    except (TypeError, ValueError):
        raise ValueError(f'{name} must be a finite number, got {value!r}') from None
    if not math.isfinite(number):
        raise ValueError(f'{name} must be finite, got {value!r}')
    return number


def _check_sample_time(sample_time: Any) -> float:
    try:
        h = _finite_float('sample_time', sample_time)
    except ValueError:
        raise ValueError(f'sample_time must be a finite number of seconds > 0, '
                         f'got {sample_time!r}') from None
    if h <= 0.0:
        raise ValueError(f'sample_time must be > 0 s, got {sample_time!r}')
    return h


def _check_vector(name: str, value: Any, size: int) -> tuple[float, ...]:
    """``value`` as ``size`` finite floats, or PlantInputError naming the bad value."""
    if isinstance(value, (str, bytes)):
        raise PlantInputError(f'{name} must be {size} numbers, got {value!r}')
    try:
        array = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise PlantInputError(f'{name} must be {size} numbers, got {value!r}') from None
    if array.shape != (size,):
        raise PlantInputError(f'{name} must have shape ({size},), got shape {array.shape}: '
                              f'{value!r}')
    items = tuple(float(v) for v in array)
    if not all(math.isfinite(v) for v in items):
        raise PlantInputError(f'{name} must be finite, got {list(items)!r}')
    return items


# --------------------------------------------------------------------------------------------
# The plant
# --------------------------------------------------------------------------------------------

class TrmsPlant:
    """
    The nonlinear TRMS, stepped with a zero-order-hold input (the plant stepping protocol).

    ``step(u)`` saturates :math:`u` to +-2.5 V, holds it over :math:`[t_k, t_{k+1})`,
    integrates the model (module docstring) with ``substeps`` classical RK4 steps and returns
    :math:`(\\psi, \\phi)(t_{k+1})`.  The run is deterministic: the same inputs give
    bit-identical states.

    Parameters
    ----------
    sample_time
        :math:`h > 0` in seconds (default 0.01).
    parameters
        :class:`TrmsParameters` (None: Tastemirov et al. 2017, averaged thrust/drag).
    initial_state
        Six finite numbers :math:`(\\psi, \\dot\\psi, \\phi, \\dot\\phi, \\omega_m,
        \\omega_t)` that :meth:`reset` returns to; None: the rest state with zero input,
        :math:`(\\operatorname{atan}(G_y/G_z), 0, \\phi_0, 0, 0, 0)`,
        :math:`\\psi \\approx -0.537` rad.
    substeps
        RK4 steps per sample (a positive int); None chooses them with :func:`auto_substeps`
        (internal step at most 5 ms and at most 0.05 over the fastest Jacobian eigenvalue:
        2 at the default sample time).
    phi0
        Cable-neutral yaw [rad]: the cable spring pulls towards it.

    Raises
    ------
    ValueError
        For a bad sample time, parameters, substeps or phi0.
    PlantInputError
        (a ValueError) for an initial state that is not six finite numbers.

    Attributes
    ----------
    saturation_count : int
        Number of :meth:`step` calls since the last reset in which at least one input was
        clipped to the limits (:attr:`saturation_counts` per input).
    """

    def __init__(self, sample_time: float = DEFAULT_SAMPLE_TIME,
                 parameters: TrmsParameters | None = None,
                 initial_state: Any = None, substeps: int | None = None,
                 phi0: float = 0.0) -> None:
        self._sample_time = _check_sample_time(sample_time)
        if parameters is None:
            parameters = TrmsParameters()
        if not isinstance(parameters, TrmsParameters):
            raise ValueError(f'parameters must be a TrmsParameters, got {parameters!r}')
        self._parameters = parameters
        self._phi0 = _finite_float('phi0', phi0)
        if substeps is None:
            substeps = auto_substeps(self._sample_time, parameters, self._phi0)
        elif (isinstance(substeps, (bool, np.bool_))
              or not isinstance(substeps, (int, np.integer)) or substeps < 1):
            raise ValueError(f'substeps must be a positive int or None, got {substeps!r}')
        self._substeps = int(substeps)
        if initial_state is None:
            self._initial_state = (parameters.rest_pitch, 0.0, self._phi0, 0.0, 0.0, 0.0)
        else:
            self._initial_state = _check_vector('initial_state', initial_state, 6)
        self._rhs = _make_rhs(parameters, self._phi0)
        self._advance = _make_integrator(self._rhs, self._sample_time, self._substeps)
        self.reset()

    # -- protocol ----------------------------------------------------------------------------

    @property
    def sample_time(self) -> float:
        """Sample time :math:`h` in seconds."""
        return self._sample_time

    @property
    def output_names(self) -> tuple[str, str]:
        """``('pitch', 'yaw')``, both in rad."""
        return ('pitch', 'yaw')

    @property
    def input_limits(self) -> tuple[tuple[float, float], tuple[float, float]]:
        """``((-2.5, 2.5), (-2.5, 2.5))`` V: main, tail motor voltage."""
        return ((-INPUT_LIMIT, INPUT_LIMIT), (-INPUT_LIMIT, INPUT_LIMIT))

    @property
    def time(self) -> float:
        """:math:`t_k = k h` in seconds."""
        return self._k * self._sample_time

    def reset(self) -> None:
        """Return to the initial state at t = 0 (input and saturation counts cleared)."""
        self._k = 0
        self._x = self._initial_state
        self._u = (0.0, 0.0)
        self.saturation_count = 0
        self._saturations = [0, 0]

    def output(self) -> FloatArray:
        """:math:`(\\psi, \\phi)(t_k)` in rad, shape (2,)."""
        x = self._x
        return np.array((x[0], x[2]))

    def step(self, u: Any) -> FloatArray:
        """
        Hold ``u`` over :math:`[t_k, t_{k+1})`, advance to :math:`k+1`, return the output.

        Parameters
        ----------
        u
            :math:`(u_m, u_t)` in volts, two finite numbers; clipped to :attr:`input_limits`
            (counted in :attr:`saturation_count`).

        Returns
        -------
        numpy.ndarray
            :math:`(\\psi, \\phi)(t_{k+1})`, shape (2,).

        Raises
        ------
        PlantInputError
            (a ValueError) if ``u`` does not hold two finite numbers.
        PlantDivergedError
            If the state becomes non-finite; the plant then stays at step k.
        """
        um, ut = self._check_u(u)
        clipped = False
        if um > INPUT_LIMIT or um < -INPUT_LIMIT:
            um = INPUT_LIMIT if um > 0.0 else -INPUT_LIMIT
            self._saturations[0] += 1
            clipped = True
        if ut > INPUT_LIMIT or ut < -INPUT_LIMIT:
            ut = INPUT_LIMIT if ut > 0.0 else -INPUT_LIMIT
            self._saturations[1] += 1
            clipped = True
        if clipped:
            self.saturation_count += 1
        try:
            x = self._advance(*self._x, um, ut)
            # A sum is finite iff every term is (inf - inf is nan); one check instead of six.
            finite = math.isfinite(x[0] + x[1] + x[2] + x[3] + x[4] + x[5])
        except (ValueError, OverflowError):  # math.sin(inf) and friends
            finite = False
        if not finite:
            raise PlantDivergedError(
                f'TRMS state became non-finite at t={(self._k + 1) * self._sample_time:g} s '
                f'(step {self._k + 1}) from state {dict(zip(STATE_NAMES, self._x))} with '
                f'u=({um!r}, {ut!r})')
        self._x = x
        self._u = (um, ut)
        self._k += 1
        return np.array((x[0], x[2]))

    # -- extras ------------------------------------------------------------------------------

    @property
    def parameters(self) -> TrmsParameters:
        """The physical parameters."""
        return self._parameters

    @property
    def phi0(self) -> float:
        """Cable-neutral yaw [rad]."""
        return self._phi0

    @property
    def substeps(self) -> int:
        """RK4 steps per sample."""
        return self._substeps

    @property
    def step_count(self) -> int:
        """Number :math:`k` of steps taken since the last reset."""
        return self._k

    @property
    def saturation_counts(self) -> tuple[int, int]:
        """Per input, the number of steps since the last reset in which it was clipped."""
        return (self._saturations[0], self._saturations[1])

    @property
    def last_input(self) -> FloatArray:
        """Input applied over the last sample after saturation ((0, 0) before any step)."""
        return np.array(self._u)

    @property
    def state(self) -> FloatArray:
        """:math:`x(t_k)`, shape (6,) (a copy; order :data:`STATE_NAMES`)."""
        return np.array(self._x)

    @property
    def initial_state(self) -> FloatArray:
        """The state :meth:`reset` returns to, shape (6,)."""
        return np.array(self._initial_state)

    def velocity(self) -> FloatArray:
        """:math:`(\\dot\\psi, \\dot\\phi)(t_k)` in rad/s, shape (2,)."""
        x = self._x
        return np.array((x[1], x[3]))

    def set_state(self, state: Any) -> None:
        """
        Overwrite the current state (time and counters are kept).

        Raises
        ------
        PlantInputError
            If ``state`` is not six finite numbers.
        """
        self._x = _check_vector('state', state, 6)

    def derivative(self, state: Any = None, u: Any = (0.0, 0.0)) -> FloatArray:
        """:math:`f(x, u)`, shape (6,), at ``state`` (None: the current state), ``u`` as given."""
        x = self._x if state is None else _check_vector('state', state, 6)
        return np.array(self._rhs(*x, *_check_vector('u', u, 2)))

    def jacobian(self, state: Any = None, u: Any = (0.0, 0.0)) -> FloatArray:
        """Central-difference :math:`\\partial f / \\partial x`, shape (6, 6)."""
        x = self._x if state is None else _check_vector('state', state, 6)
        return _jacobian(self._rhs, x, _check_vector('u', u, 2))

    def steady_state(self, u: Any) -> FloatArray:
        """
        Stable equilibrium state for the constant input ``u`` (saturated as :meth:`step` does).

        In closed form (see the module docstring): rotor speeds from :math:`\\tau = 0`,
        :math:`\\psi = \\psi_0 + \\arcsin\\bigl((C_{tm}\\omega_m|\\omega_m| l_m -
        C_{rt}\\omega_t|\\omega_t|)/R\\bigr)` on the stable branch, and the yaw where the cable
        spring balances the tail thrust and the main rotor's drag reaction,
        :math:`\\phi = \\phi_0 + \\cos\\psi\\,(C_{tt}\\omega_t|\\omega_t| l_t -
        C_{rm}\\omega_m|\\omega_m|)/C_c`.  The residual of :meth:`derivative` there is at
        round-off level.  "Stable" refers to the pitch branch; at large inputs the
        gyroscopic coupling can make the slow yaw mode weakly unstable (check
        :meth:`jacobian`).

        Returns
        -------
        numpy.ndarray
            :math:`(\\psi, 0, \\phi, 0, \\omega_m, \\omega_t)`, shape (6,).

        Raises
        ------
        PlantInputError
            If ``u`` is not two finite numbers.
        ValueError
            If the rotor torque exceeds the gravity torque (no pitch equilibrium) or there is
            no cable spring and a net yaw torque.
        """
        um, ut = _check_vector('u', u, 2)
        um = min(max(um, -INPUT_LIMIT), INPUT_LIMIT)
        ut = min(max(ut, -INPUT_LIMIT), INPUT_LIMIT)
        return np.array(_equilibrium(self._parameters, self._phi0, um, ut))

    # -- internals ---------------------------------------------------------------------------

    @staticmethod
    def _check_u(u: Any) -> tuple[float, float]:
        """``u`` as two finite floats; fast path for tuples, lists and 1-D arrays."""
        if isinstance(u, np.ndarray):
            if u.shape != (2,):
                raise PlantInputError(f'u must have shape (2,), got shape {u.shape}: {u!r}')
            try:
                um = float(u[0])
                ut = float(u[1])
            except (TypeError, ValueError):
                raise PlantInputError(f'u must be 2 numbers, got {u!r}') from None
        elif isinstance(u, (tuple, list)) and len(u) == 2:
            try:
                um = float(u[0])
                ut = float(u[1])
            except (TypeError, ValueError):
                raise PlantInputError(f'u must be 2 numbers, got {u!r}') from None
            if isinstance(u[0], (str, bytes)) or isinstance(u[1], (str, bytes)):
                raise PlantInputError(f'u must be 2 numbers, got {u!r}')
        else:
            um, ut = _check_vector('u', u, 2)
        if not (math.isfinite(um) and math.isfinite(ut)):
            raise PlantInputError(f'u must be finite, got [{um!r}, {ut!r}]')
        return um, ut

    def __repr__(self) -> str:
        return (f'TrmsPlant(sample_time={self._sample_time!r}, substeps={self._substeps!r}, '
                f'phi0={self._phi0!r}, t={self.time:g})')
