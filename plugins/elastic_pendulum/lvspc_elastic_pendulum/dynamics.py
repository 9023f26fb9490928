"""Elastic-pendulum dynamics: a cart on a rail and a point mass on a one-sided spring, written once in CasADi.

State ``z = [p_x_cart, p_x_mass, p_y_mass, v_x_cart, v_x_mass, v_y_mass]``, so ``y = z[:3]`` is the cart-pole's
``y`` and the two models' likelihoods compare like for like. The generalised coordinates are
``q = (p_x_cart, p_x_mass, p_y_mass)`` with the diagonal mass matrix ``M = diag(m_c, m_e, m_e)``; the cart
slides frictionlessly on the rail at ``RAIL_Y`` under ``FORCE_SCALE · u`` (the cart-pole's force and rail),
gravity pulls the mass down, and the tether pulls the mass towards the pivot (and the cart towards the mass)
with the tension

    T = k · stretch(s) + c · ṡ · gate(s),   s = |p_mass − p_pivot| − REST_LENGTH,   c = 2 ζ √(k m_e)

along the unit vector ``n = ∂s/∂q``. The tether never pushes when slack: ``stretch`` is 0 for s ≤ 0, s − ε/2
beyond ε, and a quartic in between; ``gate = stretch'`` is the smoothstep 3x² − 2x³ of x = s/ε. So the spring
force is C² and the damper's C¹ in the state, system identification's and the filter's Jacobians stay finite,
and a slack mass (s ≤ 0) feels gravity alone, exactly.

Why a damping *ratio* ζ and not a coefficient: the rig's tether is a chain of rigid links that absorbs the
snap when it pulls taut (it does not bounce), so what the damping must say is how much of the radial mode
survives a snap, whatever the stiffness; a coefficient in N·s/m would mean critical damping at one end of the
three-decade k box and 30× over-damping at the other.

Integrator: ROS2, the two-stage, second-order, L-stable Rosenbrock-W method (Verwer, Spee, Blom & Hundsdorfer,
SIAM J. Sci. Comput. 20, 1999), with the stiff part of the Jacobian only: ``∂(−M⁻¹ n T)/∂(q, v) ≈
−M⁻¹ n nᵀ (k, c)`` from just before the mass arrives at taut. A W-method keeps order 2 for any Jacobian approximation, and this one is
rank one, so each linear solve is a Sherman–Morrison update on the diagonal M (no matrix inverse, ~20
elementwise ops). Explicit RK4 would need h < 2.8/ω with ω = √(k (1/m_e + 1/m_c)) up to 1.5e3 rad/s at the
box's stiff corner: 28 substeps per control period; L-stability makes every step size stable and damps the
stretch mode the real chain does not have. Measured numbers: docs/models.md.
"""

from __future__ import annotations

import math

import casadi as ca
from lvspc_cartpole import CONTROL_NAMES, DT, FORCE_SCALE, GRAVITY, RAIL_Y, smooth_max
from lvspc_core.contracts.specs import Parameter
from lvspc_tether import geometry

#: Rest length (m) of the spring: the rig's tether, pivot to mass centre.
REST_LENGTH = geometry.TETHER_LENGTH
#: Width (m) of the spring's C² onset: 1/50 of a 5 cm pixel; at k = 1e5 a 0.5 kg mass hangs 0.4 mm taut.
ONSET_WIDTH = 1e-3
#: When the integrator's Jacobian holds the full stiffness k (and c): from JACOBIAN_LEAD short of taut, the
#: stretch looked ahead over JACOBIAN_LOOKAHEAD substeps at the current outward speed. A Rosenbrock step is stable
#: for the stiffness its Jacobian holds, and within one substep a slack mass can arrive at the stiff spring
#: (a mass at 10 m/s covers 8 cm in a 8.3 ms substep); past ONSET_WIDTH the local stiffness k·gate(s) is below
#: k, where over-counting it only damps the stretch mode harder.
JACOBIAN_LEAD = 0.01
JACOBIAN_LOOKAHEAD = 2.0
#: Implicit tension per unit end mass (m/s²) above which the Jacobian holds all of k; at or below 0 it holds
#: none, and the tether lets go.
TENSION_SCALE = 1.0
#: Substeps that start slack by more than 2·POLAR_LEAD are exact free flight (the cart under its force, the
#: mass under gravity), from POLAR_LEAD short of taut the polar ROS2 step, blended smoothly in between. Polar
#: coordinates put the stiff spring along one coordinate whatever the swing does (Cartesian ones rotate the
#: stiff direction within a step, which cost 96% of the swing's energy in 2 s at the stiff corner), but they
#: are singular at the pivot, which a slack mass can fly past.
POLAR_LEAD = 0.1
#: Width of the smooth floor on the polar step's distance (m, around half the rest length) and of the
#: smooth max(ḋ, 0) in the Jacobian's look-ahead (m/s).
LEVER_SMOOTHING = 1e-3
#: Regulariser of |p_mass − p_pivot| so the direction n is finite when the mass is on the pivot (slack there).
DIRECTION_EPS = 1e-6
#: ROS2 substeps per control period: the slow swing, not the stiff spring, sets it (docs/models.md).
SUBSTEPS = 6
#: ROS2's γ = 1 + 1/√2 (the L-stable choice).
ROS2_GAMMA = 1.0 + 1.0 / math.sqrt(2.0)

STATE_NAMES: tuple[str, ...] = ("p_x_cart", "p_x_mass", "p_y_mass", "v_x_cart", "v_x_mass", "v_y_mass")

#: ρ = [mass_cart, mass_end, stiffness, damping_ratio]. The masses mean what the cart-pole's mass_cart and
#: mass_pole mean, with the same nominal values and boxes (a 1 kg slider, a 0.5 kg end mass). The stiffness
#: box is the one docs/results/select.md assumed; the rig's chain is inextensible, so its nominal sits high
#: (1e4 N/m: the hanging mass stretches it 0.5 mm, 1/100 of a pixel). The damping ratio is at least 1 (critical):
#: a chain pulled taut does not bounce back, and an under-damped bungee is also what data collection cannot
#: keep in view: at the corner 0.3 kg cart, 1.5 kg end, k = 1e2 N/m, ζ = 0 only 2.2% of the candidate rollouts
#: stayed in view for 1 s, and 0.48% at every corner at once (ζ ≥ 0.3: 4.1%; ζ ≥ 1: 11.8%; the cart-pole: 11%).
PARAMETERS: tuple[Parameter, ...] = (
    Parameter("mass_cart", 1.0, 0.3, 5.0, "cart (slider) mass, kg"),
    Parameter("mass_end", 0.5, 0.05, 1.5, "point mass at the tether's end, kg"),
    Parameter("stiffness", 1e4, 1e2, 1e5, "spring constant of the taut tether, N/m"),
    Parameter("damping_ratio", 1.0, 1.0, 2.0, "damping ratio of the taut tether's stretch mode, c = 2 zeta sqrt(k m_end)"),
)

__all__ = [
    "CONTROL_NAMES",
    "DT",
    "ONSET_WIDTH",
    "PARAMETERS",
    "REST_LENGTH",
    "STATE_NAMES",
    "SUBSTEPS",
    "elastic_pendulum_dynamics",
    "gate",
    "stretch",
]


def smoothstep(x: ca.SX) -> ca.SX:
    """3x² − 2x³ of x clipped to [0, 1]: a C¹ switch from 0 to 1, flat at both ends."""
    x = ca.fmin(ca.fmax(x, 0.0), 1.0)
    return x * x * (3.0 - 2.0 * x)


def stretch(s: ca.SX) -> ca.SX:
    """The spring's effective extension: 0 when slack, ε(x³ − x⁴/2) over the onset (x = s/ε), s − ε/2 beyond it."""
    x = ca.fmin(ca.fmax(s / ONSET_WIDTH, 0.0), 1.0)
    return ONSET_WIDTH * x**3 * (1.0 - 0.5 * x) + ca.fmax(s - ONSET_WIDTH, 0.0)


def gate(s: ca.SX) -> ca.SX:
    """``stretch'(s)``: from 0 (slack) to 1 (taut past the onset)."""
    return smoothstep(s / ONSET_WIDTH)


def jacobian_gate(s: ca.SX) -> ca.SX:
    """Share of k (and c) the integrator's Jacobian holds at (looked-ahead) stretch s: 0 up to
    s = −JACOBIAN_LEAD, 1 from s = 0."""
    return smoothstep(s / JACOBIAN_LEAD + 1.0)


def release_gate(x: ca.SX) -> ca.SX:
    """Share of the Jacobian kept at implicit tension x (per unit mass, in TENSION_SCALE): 0 below 0, 1 above 1."""
    return smoothstep(x)


def polar_gate(s: ca.SX) -> ca.SX:
    """Weight of the polar step against free flight: 0 for s ≤ −2·POLAR_LEAD, 1 from s = −POLAR_LEAD."""
    return smoothstep(s / POLAR_LEAD + 2.0)


def elastic_pendulum_dynamics(z: ca.SX, u: ca.SX, rho: ca.SX, substeps: int = SUBSTEPS, dt: float = DT) -> ca.SX:
    """``z' = f̂_ρ(z, u)`` one control period later (``substeps`` steps); SX or MX inputs."""
    force = FORCE_SCALE * u[0]
    m_cart, m_end, stiffness, zeta = rho[0], rho[1], rho[2], rho[3]
    damping = 2.0 * zeta * ca.sqrt(stiffness * m_end)
    h = dt / substeps
    gh = ROS2_GAMMA * h
    free_acc = (force / m_cart, 0.0, -GRAVITY)

    def free_flight(q: list[ca.SX], v: list[ca.SX]) -> tuple[list[ca.SX], list[ca.SX]]:
        """The exact substep of a slack tether: the cart under its force, the mass under gravity."""
        return [q[i] + h * v[i] + 0.5 * h * h * free_acc[i] for i in range(3)], [v[i] + h * free_acc[i] for i in range(3)]

    def polar_step(q: list[ca.SX], v: list[ca.SX]) -> tuple[list[ca.SX], list[ca.SX]]:
        """One ROS2 substep in polar coordinates about the pivot, (x, φ, d, ẋ, θ̇, ḋ), θ = θ0 + φ from the
        downward vertical (θ0 never formed, as in the cart-pole). The distance is floored at half the rest
        length, where this step is never used (free flight is), so that it stays finite there."""
        dx, dy = q[1] - q[0], q[2] - RAIL_Y
        radius = smooth_max(ca.sqrt(dx**2 + dy**2 + DIRECTION_EPS**2), 0.5 * REST_LENGTH, LEVER_SMOOTHING)
        sin0, cos0 = dx / radius, -dy / radius
        rel_vx, rel_vy = v[1] - v[0], v[2]

        def direction(phi: ca.SX) -> tuple[ca.SX, ca.SX]:
            cos_phi, sin_phi = ca.cos(phi), ca.sin(phi)
            return sin0 * cos_phi + cos0 * sin_phi, cos0 * cos_phi - sin0 * sin_phi

        def rhs(y: list[ca.SX], s: ca.SX, c: ca.SX) -> tuple[list[ca.SX], list[ca.SX], ca.SX, ca.SX]:
            """(ẏ, w = −∂(ẍ, θ̈, d̈)/∂T, the Jacobian's gate, T) at y, its direction (sin θ, cos θ) = (s, c)."""
            _, _, d, v_cart, w_ang, d_dot = y
            stretch_now = d - REST_LENGTH
            tension = stiffness * stretch(stretch_now) + damping * d_dot * gate(stretch_now)
            acc_cart = (force + tension * s) / m_cart
            acc_theta = -(GRAVITY * s + acc_cart * c + 2.0 * d_dot * w_ang) / d
            acc_d = d * w_ang**2 + GRAVITY * c - tension / m_end - acc_cart * s
            w = [-s / m_cart, s * c / (m_cart * d), 1.0 / m_end + s * s / m_cart]
            ahead = stretch_now + JACOBIAN_LOOKAHEAD * h * smooth_max(d_dot, 0.0, LEVER_SMOOTHING)
            return [v_cart, w_ang, d_dot, acc_cart, acc_theta, acc_d], w, jacobian_gate(ahead), tension

        def implicit_tension(w: list[ca.SX], on: ca.SX, f: list[ca.SX]) -> tuple[ca.SX, ca.SX]:
            """(ΔT, β): the tension the linear solve adds to the explicit one, kv = a(T + ΔT), and its β."""
            k_s, k_v = stiffness * on, damping * on
            beta = gh * (gh * k_s + k_v)
            r_d = f[5] - gh * k_s * f[2] * w[2]
            return gh * k_s * f[2] + beta * r_d / (1.0 + beta * w[2]), beta

        def solve(w: list[ca.SX], on: ca.SX, f: list[ca.SX]) -> list[ca.SX]:
            """(I − γhJ)⁻¹ f for the stiff Jacobian J = −w (k·∂T/∂d, c·∂T/∂ḋ) (rank one), by Sherman–Morrison:
            the explicit velocity increments less w·ΔT."""
            added, _ = implicit_tension(w, on, f)
            kv = [f[3 + i] - w[i] * added for i in range(3)]
            return [f[i] + gh * kv[i] for i in range(3)] + kv

        y = [q[0], 0.0, radius, v[0], (cos0 * rel_vx + sin0 * rel_vy) / radius, sin0 * rel_vx - cos0 * rel_vy]
        f1, w, near, tension = rhs(y, sin0, cos0)
        # The spring is one-sided, its linearisation is not: a Jacobian holding k holds a mass at the rest
        # length that the swing or the cart's jerk is pulling inwards (a rigid pole). So near the rest length
        # the Jacobian holds k only while the tension the implicit step would apply stays positive; stretched
        # past the onset (gate(s) = 1) it always does, or a rebounding stiff spring would be explicit.
        probe, _ = implicit_tension(w, near, f1)
        pulling = release_gate((tension + probe) / (m_end * TENSION_SCALE))
        stretched = gate(y[2] - REST_LENGTH)
        on = near * (1.0 - (1.0 - pulling) * (1.0 - stretched))
        k1 = solve(w, on, f1)
        f2, _, _, _ = rhs([y[i] + h * k1[i] for i in range(6)], *direction(h * k1[1]))
        k2 = solve(w, on, [f2[i] - 2.0 * k1[i] for i in range(6)])
        x, phi, d, v_cart, w_ang, d_dot = (y[i] + h * (1.5 * k1[i] + 0.5 * k2[i]) for i in range(6))
        s, c = direction(phi)
        return [x, x + d * s, RAIL_Y - d * c], [v_cart, v_cart + d_dot * s + d * w_ang * c, -d_dot * c + d * w_ang * s]

    q = [z[0], z[1], z[2]]
    v = [z[3], z[4], z[5]]
    for _ in range(substeps):
        distance = ca.sqrt((q[1] - q[0]) ** 2 + (q[2] - RAIL_Y) ** 2 + DIRECTION_EPS**2)
        taut = polar_gate(distance - REST_LENGTH)
        q_free, v_free = free_flight(q, v)
        q_polar, v_polar = polar_step(q, v)
        q = [q_free[i] + taut * (q_polar[i] - q_free[i]) for i in range(3)]
        v = [v_free[i] + taut * (v_polar[i] - v_free[i]) for i in range(3)]
    return ca.vertcat(*q, *v)
