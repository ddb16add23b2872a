"""Nonlinear multimodal free-surface model of water in an upright circular cylinder.

The liquid (ideal, incompressible, irrotational flow; the tank translates along x, no rotation)
is described in the tank frame by the free-surface elevation and the velocity potential, each
expanded in the natural sloshing modes of the cylinder (Bessel-Fourier modes (m, n)):

    zeta(r, th, t) = sum_i beta_i(t) f_i(r, th),     f_i = J_m(k_i r) / J_m(xi_i) {cos, sin}(m th)
    phi(r, th, z, t) = sum_n R_n(t) f_n(r, th) cosh(k_n (z + h)) / cosh(k_n h)

with k_i = xi_i / R, xi_i the n-th root of J_m'(xi) = 0, z = 0 the still surface. The
Bateman-Luke variational principle gives the modal system of Lukovsky / Faltinsen, Rognebakke,
Lukovsky & Timokha (J. Fluid Mech. 407, 2000, eqs. for the general multimodal system):

    kinematic:  J(beta) beta' = A(beta) R,            A_n = rho int_Q phi_n dQ,  J = dA_n/dbeta_i
    dynamic:    J(beta)^T R' + 1/2 R^T (dA/dbeta_i) R + dPi/dbeta_i = 0,
                A_nk = rho int_Q grad phi_n . grad phi_k dQ,  Pi = rho int_Q (g z + a x) dQ

where Q(t) is the liquid domain and a the tank's x acceleration (inertial body force in the tank
frame). A_n is kept to third order and A_nk to second order in beta, which is the Narimanov-Moiseev
third-order level of the Faltinsen-Timokha multimodal theory; unlike the steady-state asymptotic
systems all retained modes keep their full dynamics (no ordering is imposed on the coordinates),
so secondary resonances with the (0,2) and (2,2) modes, which sit near 2 omega_11 at the bench's
depths, are resolved (the "adaptive" idea). Coefficients are computed here by quadrature over the
disc, not typed in from tables. The truncated system conserves the tank-frame energy exactly
(see docs/fluid_cfd.md). Time stepping: variable-step Adams-Bashforth 2 at the caller's step
(one evaluation per step; 'midpoint' and 'rk4' for checks). By default only the cos members of
the modes are kept (planar waves, exact under x excitation from a planar state); planar=False
adds the sin members for 3-D (swirling) waves.

Loads (what the liquid exerts on the tank, gravity included; force() is the mean over the last
step from momentum differences, force_instantaneous() the value at the instant):
    Fx = -m a - m x_C''                  (m x_C = rho int x zeta dA, linear in beta)
    Fz = -m g - m z_C''                  (m z_C = rho int zeta^2 / 2 dA + const)
    My = m (g x_C - a z'_C) - dH_y/dt    (about the bottom centre; H_y relative angular momentum)

Damping is a linear modal term (-2 zeta_i omega_i R_i in the dynamic equation), the case's
viscous first-mode ratio scaled like the plant case does for higher modes; zeta=0 makes it
conservative.
"""
from dataclasses import dataclass
import math

import numpy as np
from scipy.linalg import lapack
from scipy.special import jv, jvp, jnp_zeros

from slosh_sim.fluid import FluidTruth, FluidModelError as _FluidModelError


# (m, n) families kept by default: dominant (1,1); secondary (0,1), (2,1) and the near-2:1
# resonant (0,2), (2,2); tertiary (1,2), (3,1). m > 0 families get a cos and a sin member.
DEFAULT_FAMILIES = ((1, 1), (1, 2), (0, 1), (0, 2), (2, 1), (2, 2), (3, 1))


class FluidModelError(_FluidModelError):
    """A bad argument, or the multimodal state left the model's range (non-finite state)."""


@dataclass(frozen=True)
class Mode:
    m: int
    n: int
    kind: str      # 'c' (cos m th) or 's' (sin m th)
    xi: float      # n-th root of J_m'
    k: float       # xi / R, 1/m
    omega: float   # linear natural frequency, rad/s

    @property
    def label(self):
        return f'({self.m},{self.n}){self.kind}'


def cylinder_mode_roots(m, n):
    """n-th positive root of J_m'(x) = 0 (m = 0 excludes the trivial root 0)."""
    return float(jnp_zeros(m, n)[-1])


class _Multimodal:
    """Geometry-independent machinery of the multimodal system (see the module docstring).

    A subclass sets ``depth, rho, g, m_liquid, modes`` (first = the dominant x mode) and provides
    ``_quadrature()`` -> (w, x, y) points over the base and ``_basis_xy(x, y)`` -> (f, df/dx,
    df/dy) of every mode, and ``_wall_points()`` -> (x, y) on the wall.
    """

    name = 'multimodal'

    def _setup(self, zeta, k_ref, integrator):
        if not (math.isfinite(zeta) and zeta >= 0):
            raise FluidModelError(f'zeta must be >= 0, got {zeta!r}')
        if integrator not in ('ab2', 'midpoint', 'rk4'):
            raise FluidModelError(f"integrator must be 'ab2', 'midpoint' or 'rk4', "
                                  f"got {integrator!r}")
        self.integrator = integrator
        self._nm = len(self.modes)
        self._build()
        omega = np.array([md.omega for md in self.modes])
        self.zeta = float(zeta)
        # viscous boundary-layer scaling for the higher modes, as the plant case does:
        # zeta_i = zeta_1 sqrt(omega_1 / omega_i)
        self._damp = 2.0 * zeta * math.sqrt(omega[0]) * np.sqrt(omega)
        # first-mode equivalent mechanical model (exact linear theory)
        self._lam1 = float(self.lam[0])
        # the modes with a horizontal force (the (1, n) family); the others move no liquid
        # along x, lambda = 0 by symmetry (round-off of the quadrature aside)
        self.x_coupled = (np.abs(self.lam) > 1e-9 * abs(self.lam[0])).astype(float)
        self.m1 = float(self.lam[0] ** 2 * self._kt[0] / (self.rho * self.nrm[0]))
        self.omega1 = float(omega[0])
        self.k1 = self.m1 * self.omega1 ** 2
        self.k_ref = float(k_ref) if k_ref else self.k1
        self.reset()

    # ------------------------------------------------------------------ coefficients
    def _build(self):
        w, x, yq = self._quadrature()
        F, gx, gy = self._basis_xy(x, yq)
        Fw = F * w
        k = np.array([md.k for md in self.modes])
        h, rho = self.depth, self.rho
        T = np.tanh(k * h)
        kt = k * T
        nm = len(self.modes)

        gram = Fw @ F.T
        nrm = np.diag(gram).copy()
        off = gram - np.diag(nrm)
        if np.max(np.abs(off)) > 1e-9 * np.max(nrm):
            raise FluidModelError('mode basis not orthogonal: quadrature too coarse')
        t3 = np.einsum('iq,jq,kq->ijk', Fw, F, F)
        t4 = np.einsum('iq,jq,kq,lq->ijkl', Fw, F, F, F)
        gg = np.einsum('nq,kq->nkq', gx, gx) + np.einsum('nq,kq->nkq', gy, gy)
        g3 = np.einsum('nkq,iq->nki', gg * w, F)
        g4 = np.einsum('nkq,iq,jq->nkij', gg * w, F, F)

        self.nrm = nrm
        self._kt = kt
        self.lam = rho * (Fw @ x)                          # rho int x f_i dA
        self._mlam = -self.lam
        self._gN = rho * self.g_wave * nrm                 # dPi_grav / dbeta = gN * beta
        self._rhoN = rho * nrm
        # A_nk(beta) = A0 + A1 . beta + A2 : beta beta   (A1 [n,k,i], A2 [n,k,i,j])
        self._A0 = np.diag(rho * kt * nrm)
        a1 = rho * (g3 + np.einsum('n,k,nki->nki', kt, kt, t3))
        a2 = 0.5 * rho * (np.add.outer(kt, kt)[:, :, None, None] * g4
                          + (np.einsum('n,k,k->nk', k * k, k, T)
                             + np.einsum('n,k,n->nk', k, k * k, T))
                          [:, :, None, None] * t4)
        # J_ni(beta) = dA_n/dbeta_i = J0 + J1 . beta + J2 : beta beta   (J1 [n,i,j], J2 [n,i,j,l])
        self._J0 = np.diag(rho * nrm)
        j1 = rho * kt[:, None, None] * t3
        j2 = 0.5 * rho * (k ** 2)[:, None, None, None] * t4
        # One product M @ z, z = [beta, beta (x) beta, 1], gives all of J and A (the constant
        # J0, A0 in the last column). With a handful of modes the arithmetic is negligible and
        # the cost is the number of numpy calls, so the products are not compressed.
        n2 = nm * nm
        rows_j = np.hstack((j1.reshape(n2, nm), j2.reshape(n2, n2), self._J0.reshape(n2, 1)))
        rows_a = np.hstack((a1.reshape(n2, nm), a2.reshape(n2, n2), self._A0.reshape(n2, 1)))
        self._M = np.ascontiguousarray(np.vstack((rows_j, rows_a)))
        self._nj = n2
        # -q_i = -1/2 R^T dA/dbeta_i R = [R (x) R, R (x) R (x) beta] @ Qn
        self._Qn = -np.ascontiguousarray(np.vstack(
            (0.5 * a1.reshape(n2, nm), a2.transpose(0, 1, 3, 2).reshape(n2 * nm, nm))))
        self._y = np.empty(n2 * (nm + 1))
        self._y1 = self._y[:n2].reshape(nm, nm)            # view: R (x) R
        self._y1c = self._y[:n2, None]
        self._y2 = self._y[n2:].reshape(n2, nm)            # view: (R (x) R) (x) beta
        self._z = np.zeros(nm + n2 + 1)
        self._z[-1] = 1.0
        self._zb = self._z[nm:nm + n2].reshape(nm, nm)     # view: beta (x) beta
        # relative angular momentum about the bottom centre: H_y = sum_n R_n (G0_n + G1_ni beta_i)
        sech = 1.0 / np.cosh(k * h)
        dx_int = gx @ w
        self._G0 = rho * ((h * T / k - (1.0 - sech) / k ** 2) * dx_int - (1.0 - sech) * (Fw @ x))
        self._G1 = rho * np.einsum('iq,nq->ni', Fw, h * gx - kt[:, None] * x[None, :] * F)
        self._w, self._F, self._x = w, F, x
        self._LN = np.vstack((self.lam, self._rhoN))            # [lambda; rho N]
        self._G01 = np.column_stack((self._G0, self._G1))       # H_y = R (G0 + G1 beta)
        self._V = np.empty((4, nm))
        self._zeros = np.zeros(nm)
        self._half_width = float(np.max(self._wall_points()[0]))
        self._wall_pm = self._basis_xy(np.array([self._half_width, -self._half_width]),
                                       np.zeros(2))[0]
        self._wall_basis = self._basis_xy(*self._wall_points())[0]

    # ------------------------------------------------------------------ dynamics
    def _assemble(self, beta):
        """J and A at beta (views into one product)."""
        nm, nj, z = self._nm, self._nj, self._z
        z[:nm] = beta
        np.multiply(beta[:, None], beta, out=self._zb)
        lin = self._M @ z
        return lin[:nj].reshape(nm, nm), lin[nj:].reshape(nm, nm)

    def _core(self, y):
        """Everything at state y = [beta, R] that does not depend on the acceleration:
        (LU of J, A, y' at a = 0, dy'/da, A R, [y'; dy'/da])."""
        nm = self._nm
        beta, rr = y[:nm], y[nm:]
        jm, am = self._assemble(beta)
        lu, piv, _ = lapack.dgetrf(jm)
        np.multiply(rr[:, None], rr, out=self._y1)
        np.multiply(self._y1c, beta, out=self._y2)
        d = np.empty((2, 2 * nm))
        ar = am @ rr
        d[0, :nm] = lapack.dgetrs(lu, piv, ar)[0]
        np.subtract(lapack.dgetrs(lu, piv, self._y @ self._Qn - self._gN * beta, trans=1)[0],
                    self._damp * rr, out=d[0, nm:])
        d[1, :nm] = 0.0
        d[1, nm:] = lapack.dgetrs(lu, piv, self._mlam, trans=1)[0]
        return (lu, piv), am, d[0], d[1], ar, d

    def reset(self, displacement=0.0, velocity=0.0):
        """Rest, or a first-mode initial condition: equivalent slosh-mass displacement (m) and
        velocity (m/s) of the (1,1) mode, i.e. wall elevation m1 Delta / lambda_1."""
        nm = self._nm
        beta = np.zeros(nm)
        bdot = np.zeros(nm)
        beta[0] = self.m1 * float(displacement) / self.lam[0]
        bdot[0] = self.m1 * float(velocity) / self.lam[0]
        jm, am = self._assemble(beta)
        self.y = np.concatenate((beta, np.linalg.solve(am, jm @ bdot)))
        self.time = 0.0
        self._a = 0.0
        self._prev = None
        self._mom = None
        self._dt = None
        self.max_wall_elevation = 0.0
        self._check()

    @property
    def beta(self):
        """Free-surface generalised coordinates (m), one per mode of ``modes``."""
        return self.y[:self._nm]

    @property
    def R(self):
        """Velocity-potential generalised coordinates (m^2/s)."""
        return self.y[self._nm:]

    def step(self, dt, tank_acceleration):
        """Advance dt (s) with the tank's x acceleration (m/s^2) held."""
        a = float(tank_acceleration)
        dt = float(dt)
        if not (math.isfinite(a) and math.isfinite(dt) and dt > 0):
            raise FluidModelError(f'step needs finite dt > 0 and acceleration, got {dt!r}, {a!r}')
        y0 = self.y
        cache = self._cache
        d0, dd = cache[2], cache[3]
        if self.integrator == 'ab2' and self._prev is not None:
            # variable-step Adams-Bashforth 2 on the acceleration-free part and on dy'/da (both
            # smooth in time); the held acceleration multiplies the extrapolated dy'/da, so a
            # jump of a between steps delivers the exact impulse a dt
            d_prev, h0 = self._prev
            c = 0.5 * dt / h0
            w = dt * (1.0 + c)
            self._prev = (cache[5], dt)
            self.y = y0 + np.array((w, a * w)) @ cache[5] - np.array((dt * c, a * dt * c)) @ d_prev
        elif self.integrator == 'rk4':
            k1 = d0 + a * dd
            c2 = self._core(y0 + (0.5 * dt) * k1)
            k2 = c2[2] + a * c2[3]
            c3 = self._core(y0 + (0.5 * dt) * k2)
            k3 = c3[2] + a * c3[3]
            c4 = self._core(y0 + dt * k3)
            k4 = c4[2] + a * c4[3]
            self.y = y0 + (dt / 6.0) * (k1 + 2.0 * (k2 + k3) + k4)
        else:  # explicit midpoint; also the starter step of AB2
            if self.integrator == 'ab2':
                self._prev = (cache[5], dt)
            cm = self._core(y0 + (0.5 * dt) * (d0 + a * dd))
            self.y = y0 + dt * (cm[2] + a * cm[3])
        self.time += dt
        self._a = a
        self._dt = dt
        self._check()

    def _check(self):
        if not math.isfinite(float(self.y @ self.y)):
            raise FluidModelError(f'multimodal state became non-finite at t = {self.time:.3f} s '
                                  f'(amplitude far outside the model range)')
        self._cache = c = self._core(self.y)
        nm = self._nm
        beta, rr, bdot = self.y[:nm], self.y[nm:], c[2][:nm]
        # momenta whose differences over a step give the step-mean loads (exact impulses)
        self._mom_prev = self._mom
        v = self._V
        v[0, :] = bdot
        v[1, :] = beta
        np.multiply(beta, v[:2], out=v[2:])                     # beta beta', beta^2
        p_x, p_z, m_x, m_z = (self._LN @ v.T).ravel()[[0, 6, 1, 7]].tolist()
        g = rr @ self._G01
        self._mom = (p_x, p_z, float(g[0] + g[1:] @ beta), m_x,
                     0.5 * self.m_liquid * self.depth + 0.5 * m_z)
        wall = float(np.max(np.abs(beta @ self._wall_basis)))
        if wall > self.max_wall_elevation:
            self.max_wall_elevation = wall

    # ------------------------------------------------------------------ outputs
    def _accelerations(self):
        """beta', beta'', R' at the current state with the last held acceleration."""
        (lu, piv), am, d0, dd = self._cache[:4]
        nm = self._nm
        ydot = d0 + self._a * dd
        beta, rr = self.y[:nm], self.y[nm:]
        bdot, rdot = ydot[:nm], ydot[nm:]
        # d/dt of J and A along the motion: the same M on [beta', d/dt (beta (x) beta), 0]
        bb_dot = np.outer(bdot, beta)
        lin = self._M @ np.concatenate((bdot, (bb_dot + bb_dot.T).ravel(), [0.0]))
        jdot = lin[:self._nj].reshape(nm, nm)
        adot = lin[self._nj:].reshape(nm, nm)
        bddot = lapack.dgetrs(lu, piv, adot @ rr + am @ rdot - jdot @ bdot)[0]
        return bdot, bddot, rdot

    def force(self):
        """(Fx, Fz, My): force (N) and moment about the tank bottom centre (N m) that the liquid
        exerts on the tank, gravity included in Fz, as the mean over the last step: momentum
        differences over the step, so the impulse the tank receives is exact (equals the
        instantaneous load at mid-step to O(dt^2)). Before the first step: instantaneous."""
        if self._dt is None or self._mom_prev is None:
            return self.force_instantaneous()
        p0, pz0, h0, mx0, mz0 = self._mom_prev
        p1, pz1, h1, mx1, mz1 = self._mom
        inv = 1.0 / self._dt
        a, m = self._a, self.m_liquid
        return (-m * a - (p1 - p0) * inv,
                -m * self.g - (pz1 - pz0) * inv,
                0.5 * (self.g * (mx0 + mx1) - a * (mz0 + mz1)) - (h1 - h0) * inv)

    def force_instantaneous(self):
        """(Fx, Fz, My) at the current instant from the modal accelerations (beta'', R')."""
        bdot, bddot, rdot = self._accelerations()
        beta, a, m = self.beta, self._a, self.m_liquid
        fx = -m * a - float(self.lam @ bddot)
        fz = -m * self.g - float(self._rhoN @ (bdot ** 2 + beta * bddot))
        mxc = float(self.lam @ beta)
        mzc = 0.5 * m * self.depth + 0.5 * float(self._rhoN @ beta ** 2)
        hdot = float(rdot @ (self._G0 + self._G1 @ beta) + self.R @ (self._G1 @ bdot))
        my = self.g * mxc - a * mzc - hdot
        return fx, fz, my

    def energy(self):
        """Slosh energy in the tank frame: relative kinetic + gravity potential, 0 at rest (J)."""
        beta = self.y[:self._nm]
        return 0.5 * float(self.y[self._nm:] @ self._cache[4] + self._gN @ (beta * beta))

    def mode_energies(self):
        """The energy split over the modes (J), summing to :meth:`energy`: mode i's potential
        and its row of the kinetic term, R_i (A R)_i (the kinetic coupling's cross terms go half
        to each row, as the symmetric A splits them)."""
        nm = self._nm
        beta = self.y[:nm]
        return 0.5 * (self.y[nm:] * self._cache[4] + self._gN * beta * beta)

    def truth(self):
        bdot = self._cache[2][:self._nm]   # beta' does not depend on the acceleration
        parts = self.mode_energies()
        energy = float(np.sum(parts))
        beta1 = float(self.y[0])
        lam1 = self._lam1
        return FluidTruth(displacement=lam1 * beta1 / self.m1,
                          velocity=lam1 * float(bdot[0]) / self.m1,
                          amplitude=math.sqrt(max(2.0 * energy / self.k_ref, 0.0)),
                          wave_angle=math.atan(beta1 / self._half_width), energy=energy,
                          amplitude_x_coupled=math.sqrt(max(
                              2.0 * float(self.x_coupled @ parts) / self.k_ref, 0.0)))

    @property
    def state(self):
        """Copy of the generalised coordinates (beta, R)."""
        return self.beta.copy(), self.R.copy()

    @state.setter
    def state(self, value):
        beta, rr = value
        self.y = np.concatenate((np.asarray(beta, float), np.asarray(rr, float)))
        self._prev = None
        self._mom = None
        self._dt = None
        self._check()

    def elevation_xy(self, x, y):
        """Free-surface elevation above the still level (m) at Cartesian points (arrays)."""
        x = np.asarray(x, dtype=float)
        y = np.asarray(y, dtype=float)
        shape = np.broadcast(x, y).shape
        f = self._basis_xy(np.broadcast_to(x, shape).ravel(), np.broadcast_to(y, shape).ravel())[0]
        return (self.beta @ f).reshape(shape)

    @property
    def in_range(self):
        """False once the largest wall elevation so far exceeded the range in which the
        third-order theory is trusted (0.3 of the half width, or 0.6 of the depth): the results
        are then qualitative (docs/fluid_cfd.md)."""
        return self.max_wall_elevation < min(0.3 * self._half_width, 0.6 * self.depth)

    def wall_heights(self):
        """Elevation (m) at the +x and the -x wall, from a precomputed basis (cheap)."""
        plus, minus = self.y[:self._nm] @ self._wall_pm
        return float(plus), float(minus)

    def volume_change(self):
        """Integral of the elevation over the base (m^3) on the model's quadrature: 0 up to
        round-off (every mode has zero mean). Tests check it on an independent grid."""
        return float((self.beta @ self._F) @ self._w)

    def describe(self):
        return '\n'.join(f'{md.label}: xi={md.xi:.4f} omega={md.omega:.4f} rad/s'
                         for md in self.modes)


class MultimodalCylinder(_Multimodal):
    """Nonlinear multimodal sloshing in an upright circular cylinder under x acceleration.

    Interface of ``slosh_sim.fluid`` models: reset / step / force / truth. Extras:
    ``elevation(r, theta)``, ``wall_elevation(theta)``, ``surface_grid()``, ``energy()``,
    ``volume_change()``, ``modes``, ``beta``, ``R``, ``state``, ``max_wall_elevation``.

    ``planar=True`` (default) keeps the cos members only (7 modes): under x excitation from a
    planar state the sin members stay zero (to round-off), so they only cost time in the rig.
    ``planar=False`` adds them (12 modes) for 3-D (swirling) waves from a perturbed state.
    """

    def __init__(self, case=None, *, radius=None, depth=None, rho=None, g=None, zeta=None,
                 k_ref=None, tank_height=None, families=DEFAULT_FAMILIES, planar=True,
                 n_r=40, n_theta=48, integrator='ab2', follow_case_k=True):
        if case is not None:
            if getattr(case.tank, 'kind', 'cylinder') != 'cylinder':
                raise FluidModelError(f'the multimodal cylinder model needs a cylinder tank, '
                                      f'case {case.name!r} has {case.tank.kind!r}')
            radius = case.tank.radius if radius is None else radius
            depth = case.fill_height if depth is None else depth
            rho = case.rho if rho is None else rho
            g = case.g if g is None else g
            zeta = case.zeta if zeta is None else zeta
            k_ref = case.k if k_ref is None else k_ref
            tank_height = case.tank.height if tank_height is None else tank_height
        rho = 998.0 if rho is None else rho
        g = 9.80665 if g is None else g
        zeta = 0.0 if zeta is None else zeta
        _check_positive(radius=radius, depth=depth, rho=rho, g=g)
        self.radius, self.depth = float(radius), float(depth)
        self.rho, self.g = float(rho), float(g)
        self.tank_height = float(tank_height) if tank_height else math.inf
        self.m_liquid = self.rho * math.pi * self.radius ** 2 * self.depth
        # The case's first-mode spring constant may deviate from the geometry's (case.truth():
        # "Dodge's values are ~10 % off"). The slosh mass is fixed by the geometry, so the
        # deviation is carried by the restoring term of the waves: an effective gravity
        # g_wave = g k_case / k_geometry in the surface's potential energy (all wave frequencies
        # scale by sqrt of it, the dimensionless nonlinearity does not change). The loads use g.
        self.g_wave = self.g
        if case is not None and follow_case_k and getattr(case, 'k', None):
            xi1 = cylinder_mode_roots(1, 1)
            x1 = xi1 * self.depth / self.radius
            k_geometry = (self.m_liquid * 2.0 * math.tanh(x1) / (xi1 * (xi1 ** 2 - 1.0) * x1 / xi1)
                          * self.g * xi1 / self.radius * math.tanh(x1))
            ratio = float(case.k) / k_geometry
            if not 0.5 < ratio < 2.0:
                raise FluidModelError(f'case {case.name!r}: k = {case.k:.1f} N/m is {ratio:.2f} '
                                      f'times the geometry\'s {k_geometry:.1f} N/m; the '
                                      f'multimodal model follows deviations within a factor 2')
            self.g_wave = self.g * ratio
        modes = []
        for m, n in families:
            xi = cylinder_mode_roots(m, n)
            k = xi / self.radius
            omega = math.sqrt(self.g_wave * k * math.tanh(k * self.depth))
            for kind in (('c',) if (m == 0 or planar) else ('c', 's')):
                modes.append(Mode(m, n, kind, xi, k, omega))
        if not modes or (modes[0].m, modes[0].n, modes[0].kind) != (1, 1, 'c'):
            raise FluidModelError('the first family must be the dominant mode (1, 1)')
        self.modes = tuple(modes)
        self._n_r, self._n_theta = int(n_r), int(n_theta)
        self._setup(float(zeta), k_ref, integrator)

    def _quadrature(self):
        R = self.radius
        xg, wg = np.polynomial.legendre.leggauss(self._n_r)
        r1 = 0.5 * R * (xg + 1.0)
        wr = 0.5 * R * wg * r1
        th1 = 2.0 * np.pi * np.arange(self._n_theta) / self._n_theta
        rr, tt = np.meshgrid(r1, th1, indexing='ij')
        w = np.outer(wr, np.full(self._n_theta, 2.0 * np.pi / self._n_theta)).ravel()
        r, th = rr.ravel(), tt.ravel()
        return w, r * np.cos(th), r * np.sin(th)

    def _wall_points(self):
        th = np.linspace(0.0, 2.0 * np.pi, 24, endpoint=False)
        return self.radius * np.cos(th), self.radius * np.sin(th)

    def _basis_polar(self, r, th):
        """f, df/dr, (1/r) df/dth of every mode at the points (r, th) (1-D arrays)."""
        f, fr, ft = [], [], []
        for md in self.modes:
            norm = 1.0 / jv(md.m, md.xi)
            rad = jv(md.m, md.k * r) * norm
            drad = md.k * jvp(md.m, md.k * r) * norm
            if md.kind == 'c':
                ang, dang = np.cos(md.m * th), -md.m * np.sin(md.m * th)
            else:
                ang, dang = np.sin(md.m * th), md.m * np.cos(md.m * th)
            f.append(rad * ang)
            fr.append(drad * ang)
            ft.append(np.divide(rad * dang, r, out=np.zeros_like(r), where=r > 0))
        return np.array(f), np.array(fr), np.array(ft)

    def _basis_xy(self, x, y):
        r, th = np.hypot(x, y), np.arctan2(y, x)
        f, fr, ft = self._basis_polar(r, th)
        c, s = np.cos(th), np.sin(th)
        return f, fr * c - ft * s, fr * s + ft * c

    def elevation(self, r, theta):
        """Free-surface elevation above the still level (m) at polar points (arrays, m / rad)."""
        r = np.asarray(r, dtype=float)
        theta = np.asarray(theta, dtype=float)
        shape = np.broadcast(r, theta).shape
        f = self._basis_polar(np.broadcast_to(r, shape).ravel(),
                              np.broadcast_to(theta, shape).ravel())[0]
        return (self.beta @ f).reshape(shape)

    def wall_elevation(self, theta=0.0):
        """Elevation at the wall r = R (theta = 0 is the +x wall)."""
        return self.elevation(np.full(np.shape(theta), self.radius), theta)

    def surface_grid(self, n=41):
        """(X, Y, Z) on an n x n Cartesian grid over the tank, NaN outside the circle."""
        s = np.linspace(-self.radius, self.radius, n)
        xx, yy = np.meshgrid(s, s, indexing='xy')
        rr = np.hypot(xx, yy)
        zz = self.elevation(np.minimum(rr, self.radius), np.arctan2(yy, xx))
        return xx, yy, np.where(rr < self.radius * (1 - 1e-9), zz, np.nan)


class MultimodalRectangular2D(_Multimodal):
    """The same multimodal system for a rectangular tank of length L along x and width b with
    two-dimensional flow (modes cos(n pi (x + L/2) / L), n = 1..count). Used to check the
    nonlinear machinery against Tadjbakhsh & Keller's (1960) standing-wave frequency, and usable
    for rectangular cases under x excitation."""

    def __init__(self, case=None, *, length=None, width=None, depth=None, rho=None, g=None,
                 zeta=None, k_ref=None, tank_height=None, count=6, n_x=64, integrator='ab2'):
        if case is not None:
            if case.tank.kind != 'rectangular':
                raise FluidModelError(f'case {case.name!r} is not a rectangular tank')
            length = case.tank.length if length is None else length
            width = case.tank.width if width is None else width
            depth = case.fill_height if depth is None else depth
            rho = case.rho if rho is None else rho
            g = case.g if g is None else g
            zeta = case.zeta if zeta is None else zeta
            k_ref = case.k if k_ref is None else k_ref
            tank_height = case.tank.height if tank_height is None else tank_height
        width = 1.0 if width is None else width
        rho = 998.0 if rho is None else rho
        g = 9.80665 if g is None else g
        zeta = 0.0 if zeta is None else zeta
        _check_positive(length=length, width=width, depth=depth, rho=rho, g=g)
        self.length, self.width = float(length), float(width)
        self.depth, self.rho, self.g = float(depth), float(rho), float(g)
        self.g_wave = self.g
        self.tank_height = float(tank_height) if tank_height else math.inf
        self.m_liquid = self.rho * self.length * self.width * self.depth
        modes = []
        for n in range(1, int(count) + 1):
            k = n * math.pi / self.length
            modes.append(Mode(n, 0, 'c', n * math.pi, k,
                              math.sqrt(self.g * k * math.tanh(k * self.depth))))
        self.modes = tuple(modes)
        self._n_x = int(n_x)
        self._setup(float(zeta), k_ref, integrator)

    def _quadrature(self):
        xg, wg = np.polynomial.legendre.leggauss(self._n_x)
        return 0.5 * self.length * wg * self.width, 0.5 * self.length * xg, np.zeros_like(xg)

    def _wall_points(self):
        return np.array([0.5 * self.length, -0.5 * self.length]), np.zeros(2)

    def _basis_xy(self, x, y):
        f, fx = [], []
        for md in self.modes:
            sign = (-1.0) ** md.m          # f = +1 at the +x wall
            arg = md.k * (x + 0.5 * self.length)
            f.append(sign * np.cos(arg))
            fx.append(-sign * md.k * np.sin(arg))
        f, fx = np.array(f), np.array(fx)
        return f, fx, np.zeros_like(f)

    def wall_elevation(self, theta=0.0):
        """Elevation at the +x wall (theta = 0) or the -x wall (theta = pi)."""
        theta = np.asarray(theta, dtype=float)
        return self.elevation_xy(0.5 * self.length * np.sign(np.cos(theta) + 1e-300), 0.0 * theta)


def _check_positive(**values):
    for label, value in values.items():
        if value is None or not math.isfinite(value) or value <= 0:
            raise FluidModelError(f'{label} must be a positive finite number, got {value!r}')


def make_multimodal(case, **options):
    """Factory with the registry's signature (callable(case)): the cylinder or the rectangular
    variant according to the case's tank."""
    if case.tank.kind == 'rectangular':
        return MultimodalRectangular2D(case, **options)
    return MultimodalCylinder(case, **options)
