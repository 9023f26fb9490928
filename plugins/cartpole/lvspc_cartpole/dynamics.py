"""Cart-pole dynamics in the paper's position coordinates, written once in CasADi.

State ``z = [p_x_cart, p_x_mass, p_y_mass, ṗ_x_cart, θ̇]`` (the paper's choice: the first three are what an
image shows, so ``y = z[:3]``). θ is the pole angle from the downward vertical, so the mass sits at
``p_mass = (p_cart, RAIL_Y) + L (sin θ, −cos θ)``. There is no length in ρ: a tether is longer or shorter
depending on how slack it is, so the pole length ``L = |p_mass − (p_cart, RAIL_Y)|`` is read from the state
and carried by it. The integrator propagates ``(x_cart, θ, ẋ, θ̇)`` (RK4 for force and gravity, the exact
exponential flow for the pivot damping, Strang-split) and maps back to positions by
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

from lvspc_core.contracts.specs import Parameter

#: Control period of the tether env (s).
DT = 0.05
#: Newtons per unit of normalised command, the same factor the tether env applies to its slider.
FORCE_SCALE = 20.0
#: Gravity along −y (m/s²).
GRAVITY = 9.81
#: Height of the rail (the prismatic joint's line) in the world frame.
RAIL_Y = 0.0
#: RK4 substeps per control period. Each substep adds ~170 elementwise ops to the generated torch dynamics
#: (MPPI evaluates them 40 times per command), so as few as accuracy allows: at nominal ρ, 4 substeps
#: (h = 12.5 ms) conserve energy to ~2e-6 over 10 s (2 substeps: 5e-5); at the stiffest corner of the
#: parameter box (mass/cart ratio 5) the drift stays below 1e-2 over 10 s (tests/test_cartpole_dynamics.py).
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

#: ρ = [mass_cart, mass_pole, angular_damping]. Nominal values are the tether rig's: a 1 kg slider and a
#: 0.5 kg mass on a 0.1 kg, 1 m chain whose hinges are nearly frictionless (a taut chain barely bends, so its
#: per-hinge damping hardly acts on the swing). System identification lands wherever the slider's mass plus
#: the chain's share of inertia put it, so the box is wide around them: cart 0.3–5 kg (÷3 to ×5), end mass
#: 0.05–1.5 kg (÷10 to ×2.7), damping 0–2 N·m·s (at the lightest mass an over-damped pendulum). The box
#: excludes the singular m → 0 and caps the mass/cart ratio at 5: past that the light cart is flung about
#: at high frequency and RK4 at SUBSTEPS per period stops conserving energy (ratio 10: 10% over 10 s).
PARAMETERS: tuple[Parameter, ...] = (
    Parameter("mass_cart", 1.0, 0.3, 5.0, "cart (slider) mass, kg"),
    Parameter("mass_pole", 0.5, 0.05, 1.5, "point mass at the pole's end, kg"),
    Parameter("angular_damping", 0.01, 0.0, 2.0, "viscous pivot torque per unit angular velocity, N·m·s/rad"),
)


def smooth_max(a: ca.SX, b: float, width: float) -> ca.SX:
    """A C∞ max(a, b): ½(a + b + √((a − b)² + width²)); equals max(a, b) to within width²/(4|a − b|)."""
    return 0.5 * (a + b + ca.sqrt((a - b) ** 2 + width**2))


def cartpole_dynamics(z: ca.SX, u: ca.SX, rho: ca.SX, substeps: int = SUBSTEPS, dt: float = DT) -> ca.SX:
    """``z' = f̂_ρ(z, u)`` one control period later (``substeps`` split RK4 substeps); SX or MX inputs."""
    x_cart, x_mass, y_mass, v_cart, omega = (z[i] for i in range(5))
    force = FORCE_SCALE * u[0]
    m_cart, m_pole, damping = rho[0], rho[1], rho[2]

    dx = x_mass - x_cart
    dy = y_mass - RAIL_Y
    radius = ca.sqrt(dx**2 + dy**2 + DIRECTION_EPS**2)
    length = smooth_max(radius, MIN_LENGTH, LENGTH_SMOOTHING)
    sin0 = dx / radius
    cos0 = -dy / radius

    def direction(phi: ca.SX) -> tuple[ca.SX, ca.SX]:
        # θ = θ0 + φ, expanded so θ0 itself (an atan2 of the state) is never formed.
        cos_phi, sin_phi = ca.cos(phi), ca.sin(phi)
        return sin0 * cos_phi + cos0 * sin_phi, cos0 * cos_phi - sin0 * sin_phi

    def conservative(phi: ca.SX, v: ca.SX, w: ca.SX) -> tuple[ca.SX, ca.SX, ca.SX, ca.SX]:
        """(ẋ, φ̇, ẍ, θ̈) under force and gravity, without the damping torque."""
        s, c = direction(phi)
        acc = (force + m_pole * s * (length * w**2 + GRAVITY * c)) / (m_cart + m_pole * s**2)
        return v, w, acc, -(c * acc + GRAVITY * s) / length

    def damp(phi: ca.SX, v: ca.SX, w: ca.SX, duration: float) -> tuple[ca.SX, ca.SX]:
        """The exact flow of the damping torque alone over ``duration`` (positions frozen).

        The torque is internal, so horizontal momentum M v + m_p L c θ̇ is conserved while θ̇ decays as
        exp(−k t), k = b M / (m_p L² (m_c + m_p s²)). Integrated exactly (not by RK4) because k reaches
        ~1e4 1/s for a light mass on a short pole: explicit steps would explode, this one cannot.
        """
        s, c = direction(phi)
        total = m_cart + m_pole
        rate = damping * total / (m_pole * length**2 * (m_cart + m_pole * s**2))
        w_next = w * ca.exp(-rate * duration)
        return v - m_pole * length * c * (w_next - w) / total, w_next

    # Strang splitting per substep: damping h/2, RK4 of the conservative part over h, damping h/2; the
    # damping halves of consecutive substeps act at the same positions, so they merge into one full step.
    h = dt / substeps
    x, phi, v, w = x_cart, 0.0 * x_cart, v_cart, omega
    v, w = damp(phi, v, w, 0.5 * h)
    for i in range(substeps):
        k1 = conservative(phi, v, w)
        k2 = conservative(phi + 0.5 * h * k1[1], v + 0.5 * h * k1[2], w + 0.5 * h * k1[3])
        k3 = conservative(phi + 0.5 * h * k2[1], v + 0.5 * h * k2[2], w + 0.5 * h * k2[3])
        k4 = conservative(phi + h * k3[1], v + h * k3[2], w + h * k3[3])
        x = x + h / 6.0 * (k1[0] + 2 * k2[0] + 2 * k3[0] + k4[0])
        phi = phi + h / 6.0 * (k1[1] + 2 * k2[1] + 2 * k3[1] + k4[1])
        v = v + h / 6.0 * (k1[2] + 2 * k2[2] + 2 * k3[2] + k4[2])
        w = w + h / 6.0 * (k1[3] + 2 * k2[3] + 2 * k3[3] + k4[3])
        v, w = damp(phi, v, w, h if i + 1 < substeps else 0.5 * h)

    # Rotate the cart-to-mass vector by φ: the new mass position keeps exactly the old length.
    cos_phi, sin_phi = ca.cos(phi), ca.sin(phi)
    dx_next = dx * cos_phi - dy * sin_phi
    dy_next = dx * sin_phi + dy * cos_phi
    return ca.vertcat(x, x + dx_next, RAIL_Y + dy_next, v, w)

