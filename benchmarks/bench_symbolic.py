"""Generated torch dynamics versus the same cart-pole written by hand in torch: a 1000 × 40 rollout.

    ./dev python -m benchmarks.bench_symbolic [--samples 1000] [--horizon 40] [--repeats 30] [--threads 1 2] [--write]

The hand-written version below follows the cart-pole plugin's equations (exact damping flow split around RK4,
4 substeps, rotation of the cart-to-mass vector), so both compute the same numbers (checked before timing).
The generated function is also timed through torch.compile (``SymbolicDynamics.fused``, ``compile_dynamics``;
compiled before timing), and everything at each torch thread count. ``--write`` records the
result in docs/performance.md (section "Symbolic dynamics").
"""

from __future__ import annotations

import argparse
import os

import torch

from benchmarks._timing import median_seconds, rollout
from benchmarks._report import publish
from lvspc_core.contracts.registry import load_plugins
from lvspc_core.symbolic import SymbolicDynamics

FORCE_SCALE, GRAVITY, MIN_LENGTH, SMOOTH, EPS, SUBSTEPS, DT = 20.0, 9.81, 0.05, 1e-3, 1e-6, 4, 0.05


def cartpole_by_hand(z: torch.Tensor, u: torch.Tensor, rho: torch.Tensor) -> torch.Tensor:
    """The cart-pole step as a person would write it in torch (same maths as lvspc_cartpole.dynamics:
    Strang splitting of an exact damping flow and RK4 of the conservative part, 4 substeps)."""
    x_cart, x_mass, y_mass, v, w = z.unbind(-1)
    force = FORCE_SCALE * u[..., 0]
    m_cart, m_pole, damping = rho.unbind(-1)
    total = m_cart + m_pole
    dx, dy = x_mass - x_cart, y_mass
    radius = torch.sqrt(dx * dx + dy * dy + EPS * EPS)
    length = 0.5 * (radius + MIN_LENGTH + torch.sqrt((radius - MIN_LENGTH) ** 2 + SMOOTH * SMOOTH))
    sin0, cos0 = dx / radius, -dy / radius

    def direction(phi):
        cp, sp = torch.cos(phi), torch.sin(phi)
        return sin0 * cp + cos0 * sp, cos0 * cp - sin0 * sp

    def conservative(phi, v, w):
        s, c = direction(phi)
        acc = (force + m_pole * s * (length * w * w + GRAVITY * c)) / (m_cart + m_pole * s * s)
        return v, w, acc, -(c * acc + GRAVITY * s) / length

    def damp(phi, v, w, duration):
        s, c = direction(phi)
        rate = damping * total / (m_pole * length * length * (m_cart + m_pole * s * s))
        w_next = w * torch.exp(-rate * duration)
        return v - m_pole * length * c * (w_next - w) / total, w_next

    h = DT / SUBSTEPS
    x, phi = x_cart, torch.zeros_like(x_cart)
    v, w = damp(phi, v, w, 0.5 * h)
    for i in range(SUBSTEPS):
        k1 = conservative(phi, v, w)
        k2 = conservative(phi + 0.5 * h * k1[1], v + 0.5 * h * k1[2], w + 0.5 * h * k1[3])
        k3 = conservative(phi + 0.5 * h * k2[1], v + 0.5 * h * k2[2], w + 0.5 * h * k2[3])
        k4 = conservative(phi + h * k3[1], v + h * k3[2], w + h * k3[3])
        x = x + h / 6 * (k1[0] + 2 * k2[0] + 2 * k3[0] + k4[0])
        phi = phi + h / 6 * (k1[1] + 2 * k2[1] + 2 * k3[1] + k4[1])
        v = v + h / 6 * (k1[2] + 2 * k2[2] + 2 * k3[2] + k4[2])
        w = w + h / 6 * (k1[3] + 2 * k2[3] + 2 * k3[3] + k4[3])
        v, w = damp(phi, v, w, h if i + 1 < SUBSTEPS else 0.5 * h)
    cp, sp = torch.cos(phi), torch.sin(phi)
    return torch.stack([x, x + dx * cp - dy * sp, dx * sp + dy * cp, v, w], -1)




def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--samples", type=int, default=1000)
    parser.add_argument("--horizon", type=int, default=40)
    parser.add_argument("--repeats", type=int, default=30)
    parser.add_argument("--threads", type=int, nargs="+", default=[1, 2], help="torch intra-op thread counts")
    parser.add_argument("--write", action="store_true", help="record the result in docs/performance.md")
    args = parser.parse_args()

    load_before = os.getloadavg()[0]
    model = load_plugins(strict=True).model("cartpole")
    dyn = SymbolicDynamics.from_model(model)
    gen = torch.Generator().manual_seed(0)
    rows = []
    for threads in args.threads:
        torch.set_num_threads(threads)
        for dtype in (torch.float32, torch.float64):
            z0 = torch.tensor([0.0, 0.3, -0.95, 0.0, 0.0], dtype=dtype).repeat(args.samples, 1)
            z0 = z0 + 0.1 * torch.randn(z0.shape, generator=gen, dtype=dtype)
            controls = torch.rand((args.samples, args.horizon, 1), generator=gen, dtype=dtype) * 2 - 1
            rho = torch.as_tensor(model.nominal_parameters, dtype=dtype)
            generated = rollout(dyn, z0, controls, rho)
            by_hand = rollout(cartpole_by_hand, z0, controls, rho)
            err = (generated - by_hand).abs().max().item()
            tol = 1e-9 if dtype == torch.float64 else 1e-3
            if not err <= tol:
                raise SystemExit(f"generated and hand-written dynamics disagree by {err:g} in {dtype}")
            with torch.inference_mode():
                fused_err = (rollout(dyn.fused, z0, controls, rho) - generated).abs().max().item()
                t_gen = median_seconds(lambda: rollout(dyn, z0, controls, rho), args.repeats)
                t_hand = median_seconds(lambda: rollout(cartpole_by_hand, z0, controls, rho), args.repeats)
                t_fused = median_seconds(lambda: rollout(dyn.fused, z0, controls, rho), args.repeats)
            zg = z0.clone().requires_grad_(True)
            backward_repeats = max(5, args.repeats // 3)
            t_grad = median_seconds(lambda: rollout(dyn, zg, controls, rho).sum().backward(), backward_repeats)
            t_fused_grad = median_seconds(lambda: rollout(dyn.fused, zg, controls, rho).sum().backward(), backward_repeats)
            row = (threads, str(dtype).replace("torch.", ""), t_gen, t_hand, t_fused, t_grad, t_fused_grad, err, fused_err)
            rows.append(row)
            print(row, flush=True)

    instructions = dyn.function.n_instructions()
    lines = [
        f"Rollout of the `cartpole` model, {args.samples} samples × {args.horizon} steps (split RK4, 4 substeps per step; "
        f"CasADi SX function of {instructions} instructions), median of {args.repeats} runs, under `torch.inference_mode()` "
        "(forward+backward: with autograd). *fused*: the generated function through torch.compile "
        "(`SymbolicDynamics.fused`), compiled before timing; its difference is to the eager generated rollout.",
        "",
        "| torch threads | dtype | generated (ms) | hand-written (ms) | ratio | fused (ms) | generated, fwd+bwd (ms) | fused, fwd+bwd (ms) | max abs diff, generated vs hand-written | max abs diff, fused vs generated |",
        "|---:|---|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    lines += [
        f"| {th} | {d} | {1e3 * g:.1f} | {1e3 * h:.1f} | {g / h:.2f}× | {1e3 * f:.1f} | {1e3 * b:.1f} | {1e3 * fb:.1f} | {e:.1e} | {fe:.1e} |"
        for th, d, g, h, f, b, fb, e, fe in rows
    ]
    publish("Symbolic dynamics (CasADi → torch)", lines, "performance.md", load_before, args.write)


if __name__ == "__main__":
    main()
