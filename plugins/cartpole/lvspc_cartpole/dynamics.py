"""Cart-pole dynamics in the paper's position coordinates, written once in CasADi.

State ``z = [p_x_cart, p_x_mass, p_y_mass, ṗ_x_cart, θ̇]`` (the paper's choice: the first three are what an
image shows, so ``y = z[:3]``). θ is the pole angle from the downward vertical, so the mass sits at
``p_mass = (p_cart, RAIL_Y) + L (sin θ, −cos θ)``. There is no length in ρ: a tether is longer or shorter
depending on how slack it is, so the pole length ``L = |p_mass − (p_cart, RAIL_Y)|`` is read from the state
and carried by it. The integrator propagates ``(x_cart, θ, ẋ, θ̇)`` with RK4 and maps back to positions by
*rotating* the cart-to-mass vector by the integrated angle increment, so L is preserved exactly and no
``atan2`` (undefined at L = 0) is needed.

Physics: a point mass ``mass_pole`` on a massless pole on a cart ``mass_cart`` sliding frictionlessly on a
horizontal rail under the force ``FORCE_SCALE · u`` (u is the normalised command in [−1, 1], mapped to a force
exactly as the tether env maps it to its slider), with a viscous torque ``−angular_damping · θ̇`` at the
pivot. From the Lagrangian (M = m_c + m_p, s = sin θ, c = cos θ):

    M ẍ + m_p L c θ̈ − m_p L s θ̇² = F
    m_p L c ẍ + m_p L² θ̈ + m_p g L s = −b θ̇

which gives ``ẍ = (F + m_p s (L θ̇² + g c) + b c θ̇ / L) / (m_c + m_p s²)`` and
``θ̈ = −(c ẍ + g s) / L − b θ̇ / (m_p L²)``.
"""

from __future__ import annotations

import casadi as ca

from lvspc_core.specs import Parameter

#: Control period of the tether env (s).
DT = 0.05
#: Newtons per unit of normalised command, the same factor the tether env applies to its slider.
FORCE_SCALE = 20.0
#: Gravity along −y (m/s²).
GRAVITY = 9.81
#: Height of the rail (the prismatic joint's line) in the world frame.
RAIL_Y = 0.0
#: RK4 substeps per control period. The stiffest corner of the parameter box (light cart, light mass,
#: damping 2, L = 0.7) decays at ~120 1/s; 4 substeps (h = 12.5 ms) keep h·λ ≈ 1.5 inside RK4's stability
#: region (2.78) and the pendulum phase error ~1e-6 per step, while keeping the generated torch code short.
SUBSTEPS = 4

#: Below this length the pendulum terms (1/L, 1/L²) would blow up. A tethered mass can come close to its
#: pivot (a slack tether) and the filter's sigma points or a noisy CNN estimate can put the mass on the
#: cart, so the length used in the equations is smoothly clipped from below (smooth so that system
#: identification and the filter's Jacobians stay finite and continuous).
MIN_LENGTH = 0.05
#: Width of the smooth max around MIN_LENGTH; at L ≥ 0.7 it changes the length by < 1e-6 m.
LENGTH_SMOOTHING = 1e-3
#: Regulariser of |p_mass − p_cart| so the direction (sin θ, cos θ) is finite when the mass is on the cart.
DIRECTION_EPS = 1e-6

STATE_NAMES: tuple[str, ...] = ("p_x_cart", "p_x_mass", "p_y_mass", "v_x_cart", "omega")
CONTROL_NAMES: tuple[str, ...] = ("force",)

#: ρ = [mass_cart, mass_pole, angular_damping]. Nominal values are those of a 1 kg slider carrying a 0.5 kg
#: mass on a 1 m tether with little joint friction. System identification on the MuJoCo tethered mass lands
#: wherever the slider's mass plus armature and the tether's share of inertia put it: the box is wide
#: (cart 0.1–5 kg, end mass 0.05–3 kg: a factor ~10 around the nominal each way; damping up to 2 N·m·s,
#: which at the lightest mass is already an over-damped pendulum) yet excludes the singular m → 0.
PARAMETERS: tuple[Parameter, ...] = (
    Parameter("mass_cart", 1.0, 0.1, 5.0, "cart (slider) mass, kg"),
    Parameter("mass_pole", 0.5, 0.05, 3.0, "point mass at the pole's end, kg"),
    Parameter("angular_damping", 0.05, 0.0, 2.0, "viscous pivot torque per unit angular velocity, N·m·s/rad"),
)


def smooth_max(a: ca.SX, b: float, width: float) -> ca.SX:
    """A C∞ max(a, b): ½(a + b + √((a − b)² + width²)); equals max(a, b) to within width²/(4|a − b|)."""
    return 0.5 * (a + b + ca.sqrt((a - b) ** 2 + width**2))


def cartpole_dynamics(z: ca.SX, u: ca.SX, rho: ca.SX, substeps: int = SUBSTEPS, dt: float = DT) -> ca.SX:
    """``z' = f̂_ρ(z, u)`` one control period later (RK4 with ``substeps`` substeps); SX or MX inputs."""
    x_cart, x_mass, y_mass, v_cart, omega = (z[i] for i in range(5))
    force = FORCE_SCALE * u[0]
    m_cart, m_pole, damping = rho[0], rho[1], rho[2]

    dx = x_mass - x_cart
    dy = y_mass - RAIL_Y
    radius = ca.sqrt(dx**2 + dy**2 + DIRECTION_EPS**2)
    length = smooth_max(radius, MIN_LENGTH, LENGTH_SMOOTHING)
    sin0 = dx / radius
    cos0 = -dy / radius

    def derivative(phi: ca.SX, v: ca.SX, w: ca.SX) -> tuple[ca.SX, ca.SX, ca.SX, ca.SX]:
        # θ = θ0 + φ, expanded so θ0 itself (an atan2 of the state) is never formed.
        s = sin0 * ca.cos(phi) + cos0 * ca.sin(phi)
        c = cos0 * ca.cos(phi) - sin0 * ca.sin(phi)
        acc = (force + m_pole * s * (length * w**2 + GRAVITY * c) + damping * c * w / length) / (
            m_cart + m_pole * s**2
        )
        alpha = -(c * acc + GRAVITY * s) / length - damping * w / (m_pole * length**2)
        return v, w, acc, alpha

    h = dt / substeps
    x, phi, v, w = x_cart, 0.0 * x_cart, v_cart, omega
    for _ in range(substeps):
        k1 = derivative(phi, v, w)
        k2 = derivative(phi + 0.5 * h * k1[1], v + 0.5 * h * k1[2], w + 0.5 * h * k1[3])
        k3 = derivative(phi + 0.5 * h * k2[1], v + 0.5 * h * k2[2], w + 0.5 * h * k2[3])
        k4 = derivative(phi + h * k3[1], v + h * k3[2], w + h * k3[3])
        x = x + h / 6.0 * (k1[0] + 2 * k2[0] + 2 * k3[0] + k4[0])
        phi = phi + h / 6.0 * (k1[1] + 2 * k2[1] + 2 * k3[1] + k4[1])
        v = v + h / 6.0 * (k1[2] + 2 * k2[2] + 2 * k3[2] + k4[2])
        w = w + h / 6.0 * (k1[3] + 2 * k2[3] + 2 * k3[3] + k4[3])

    # Rotate the cart-to-mass vector by φ: the new mass position keeps exactly the old length.
    cos_phi, sin_phi = ca.cos(phi), ca.sin(phi)
    dx_next = dx * cos_phi - dy * sin_phi
    dy_next = dx * sin_phi + dy * cos_phi
    return ca.vertcat(x, x + dx_next, RAIL_Y + dy_next, v, w)


def casadi_function(substeps: int = SUBSTEPS, dt: float = DT) -> ca.Function:
    """A numeric ``casadi.Function`` of the dynamics (for this plugin's own open-loop action design)."""
    z, u, rho = ca.SX.sym("z", 5), ca.SX.sym("u", 1), ca.SX.sym("rho", 3)
    return ca.Function("cartpole_f", [z, u, rho], [cartpole_dynamics(z, u, rho, substeps, dt)])

