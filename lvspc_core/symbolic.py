"""One CasADi definition of a simple model's dynamics, two uses.

A plugin writes ``z' = f̂(z, u, ρ)`` once with CasADi ``SX`` expressions (:class:`~lvspc_core.contracts.specs.SimpleModel`).
:class:`SymbolicDynamics` turns it into

* ``function`` — a ``casadi.Function`` for nonlinear programs (system identification with IPOPT), and
  ``jacobian_function`` for its exact derivatives;
* a batched torch function ``dyn(z, u, rho)`` for the filter, MPPI and the GP, with autograd, on any device
  and dtype.

The torch version is *generated code*: the SX function's instruction list (already common-subexpression
eliminated by CasADi) is translated into a straight-line Python function of torch operations on the columns
of the inputs, compiled once with :func:`compile`. Each instruction becomes one elementwise torch op on a
``[...]`` tensor, so a rollout costs what the same formula written by hand costs (``docs/performance.md``,
*Symbolic dynamics*). Walking the graph at call time, or wrapping CasADi's numeric evaluation in an autograd
Function, would pay a Python or copy cost per sample instead.
"""

from __future__ import annotations

import functools
import math
import warnings
from collections.abc import Callable
from dataclasses import dataclass

import casadi as ca
import torch

from lvspc_core.contracts.specs import SimpleModel

# op code → (torch expression template, numpy-free constant folder). "{0}", "{1}" are operands.
_UNARY: dict[int, tuple[str, Callable[[float], float]]] = {
    ca.OP_NEG: ("(-{0})", lambda a: -a),
    ca.OP_SQ: ("({0} * {0})", lambda a: a * a),
    ca.OP_TWICE: ("(2.0 * {0})", lambda a: 2.0 * a),
    ca.OP_INV: ("(1.0 / {0})", lambda a: 1.0 / a),
    ca.OP_ASSIGN: ("{0}", lambda a: a),
    ca.OP_SQRT: ("torch.sqrt({0})", math.sqrt),
    ca.OP_EXP: ("torch.exp({0})", math.exp),
    ca.OP_LOG: ("torch.log({0})", math.log),
    ca.OP_SIN: ("torch.sin({0})", math.sin),
    ca.OP_COS: ("torch.cos({0})", math.cos),
    ca.OP_TAN: ("torch.tan({0})", math.tan),
    ca.OP_ASIN: ("torch.asin({0})", math.asin),
    ca.OP_ACOS: ("torch.acos({0})", math.acos),
    ca.OP_ATAN: ("torch.atan({0})", math.atan),
    ca.OP_SINH: ("torch.sinh({0})", math.sinh),
    ca.OP_COSH: ("torch.cosh({0})", math.cosh),
    ca.OP_TANH: ("torch.tanh({0})", math.tanh),
    ca.OP_ASINH: ("torch.asinh({0})", math.asinh),
    ca.OP_ACOSH: ("torch.acosh({0})", math.acosh),
    ca.OP_ATANH: ("torch.atanh({0})", math.atanh),
    ca.OP_FABS: ("torch.abs({0})", abs),
    ca.OP_SIGN: ("torch.sign({0})", lambda a: float((a > 0) - (a < 0))),
    ca.OP_FLOOR: ("torch.floor({0})", lambda a: float(math.floor(a))),
    ca.OP_CEIL: ("torch.ceil({0})", lambda a: float(math.ceil(a))),
    ca.OP_ERF: ("torch.erf({0})", math.erf),
    ca.OP_LOG1P: ("torch.log1p({0})", math.log1p),
    ca.OP_EXPM1: ("torch.expm1({0})", math.expm1),
    ca.OP_NOT: ("_as({0} == 0)", lambda a: float(a == 0)),
}

_BINARY: dict[int, tuple[str, Callable[[float, float], float]]] = {
    ca.OP_ADD: ("({0} + {1})", lambda a, b: a + b),
    ca.OP_SUB: ("({0} - {1})", lambda a, b: a - b),
    ca.OP_MUL: ("({0} * {1})", lambda a, b: a * b),
    ca.OP_DIV: ("({0} / {1})", lambda a, b: a / b),
    ca.OP_POW: ("torch.pow({0}, {1})", lambda a, b: a**b),
    ca.OP_CONSTPOW: ("torch.pow({0}, {1})", lambda a, b: a**b),
    ca.OP_LT: ("_as({0} < {1})", lambda a, b: float(a < b)),
    ca.OP_LE: ("_as({0} <= {1})", lambda a, b: float(a <= b)),
    ca.OP_EQ: ("_as({0} == {1})", lambda a, b: float(a == b)),
    ca.OP_NE: ("_as({0} != {1})", lambda a, b: float(a != b)),
    ca.OP_AND: ("_as(({0} != 0) & ({1} != 0))", lambda a, b: float(bool(a) and bool(b))),
    ca.OP_OR: ("_as(({0} != 0) | ({1} != 0))", lambda a, b: float(bool(a) or bool(b))),
    ca.OP_IF_ELSE_ZERO: ("torch.where({0} != 0, {1}, 0.0)", lambda a, b: b if a != 0 else 0.0),
    ca.OP_ATAN2: ("torch.atan2({0}, {1})", math.atan2),
    ca.OP_FMIN: ("torch.minimum({0}, {1})", min),
    ca.OP_FMAX: ("torch.maximum({0}, {1})", max),
    ca.OP_HYPOT: ("torch.hypot({0}, {1})", math.hypot),
    ca.OP_COPYSIGN: ("torch.copysign({0}, {1})", math.copysign),
    ca.OP_FMOD: ("torch.fmod({0}, {1})", math.fmod),
}

# Ops whose torch form needs tensors on both sides: a folded constant operand is materialised first.
_NEEDS_TENSORS = {
    ca.OP_ATAN2,
    ca.OP_FMIN,
    ca.OP_FMAX,
    ca.OP_HYPOT,
    ca.OP_COPYSIGN,
    ca.OP_FMOD,
    ca.OP_IF_ELSE_ZERO,
    ca.OP_AND,
    ca.OP_OR,
}
_OP_NAMES = {getattr(ca, name): name for name in dir(ca) if name.startswith("OP_")}


class UnsupportedOperation(ValueError):
    """The dynamics use a CasADi operation with no torch translation."""


def generate_torch_source(function: ca.Function, name: str = "dynamics") -> str:
    """Python source of a torch function equivalent to the SX ``function`` (inputs/outputs are vectors).

    The generated function takes one tensor ``[..., size_i]`` per input and returns ``[..., size_out]``
    for the single output; leading dimensions broadcast as in torch.
    """
    if not function.is_a("SXFunction"):
        raise TypeError("generate_torch_source needs an SX casadi.Function")
    if function.n_out() != 1:
        raise ValueError("generate_torch_source expects a single-output function")
    n_in = function.n_in()
    args = [f"x{i}" for i in range(n_in)]
    lines = [f"def {name}({', '.join(args)}):"]
    lines += [f"    c{i} = {a}.unbind(-1)" for i, a in enumerate(args)]
    lines.append("    _ref = x0")
    lines.append("    _as = lambda b: b.to(_ref.dtype)")
    lines.append("    _t = lambda v: torch.tensor(v, dtype=_ref.dtype, device=_ref.device)")
    const: dict[int, float] = {}  # work register → folded constant currently held
    out_size = function.size1_out(0) * function.size2_out(0)
    outputs: list[str | float] = [0.0] * out_size

    def operand(reg: int, as_tensor: bool) -> str:
        if reg in const:
            return f"_t({const[reg]!r})" if as_tensor else repr(const[reg])
        return f"w{reg}"

    for k in range(function.n_instructions()):
        op = function.instruction_id(k)
        ins = function.instruction_input(k)
        outs = function.instruction_output(k)
        if op == ca.OP_INPUT:
            lines.append(f"    w{outs[0]} = c{ins[0]}[{ins[1]}]")
            const.pop(outs[0], None)
        elif op == ca.OP_OUTPUT:
            src = ins[0]
            outputs[outs[1]] = const[src] if src in const else f"w{src}"
            if src not in const:  # registers are reused: keep the value, not the name
                lines.append(f"    o{outs[1]} = w{src}")
                outputs[outs[1]] = f"o{outs[1]}"
        elif op == ca.OP_CONST:
            const[outs[0]] = float(function.instruction_constant(k))
        elif op in _UNARY or op in _BINARY:
            template, fold = _UNARY[op] if op in _UNARY else _BINARY[op]
            dst = outs[0]
            if all(r in const for r in ins):
                const[dst] = float(fold(*(const[r] for r in ins)))
                continue
            needs_tensor = op in _NEEDS_TENSORS
            rendered = [operand(r, needs_tensor) for r in ins]
            if op == ca.OP_POW and ins[0] in const:
                rendered[0] = operand(ins[0], True)
            lines.append(f"    w{dst} = {template.format(*rendered)}")
            const.pop(dst, None)
        else:
            raise UnsupportedOperation(
                f"CasADi operation {_OP_NAMES.get(op, op)} has no torch translation; "
                "rewrite the dynamics with elementwise operations"
            )
    lines.append(f"    _shape = torch.broadcast_shapes({', '.join(f'{a}.shape[:-1]' for a in args)})")
    rendered_out = [
        f"torch.full(_shape, {o!r}, dtype=_ref.dtype, device=_ref.device)" if isinstance(o, float) else f"{o}.expand(_shape)"
        for o in outputs
    ]
    lines.append(f"    return torch.stack([{', '.join(rendered_out)}], -1)")
    return "\n".join(lines) + "\n"


def compile_torch(function: ca.Function, name: str = "dynamics") -> Callable[..., torch.Tensor]:
    return _exec_source(generate_torch_source(function, name), name)


def _fresh_copy(fn: Callable[..., torch.Tensor]) -> Callable[..., torch.Tensor]:
    """A new function object, with its own code object, from the source of a generated function."""
    return _exec_source(fn.__lvspc_source__, fn.__name__)  # type: ignore[attr-defined]


def _exec_source(source: str, name: str) -> Callable[..., torch.Tensor]:
    namespace: dict[str, object] = {"torch": torch}
    exec(compile(source, f"<lvspc generated {name}>", "exec"), namespace)  # noqa: S102 - our own generated code
    fn = namespace[name]
    fn.__lvspc_source__ = source  # type: ignore[attr-defined]
    return fn  # type: ignore[return-value]


def _compile(fn: Callable[..., torch.Tensor]) -> Callable[..., torch.Tensor]:
    return torch.compile(fn, dynamic=True)


def _call_kind(z: torch.Tensor, u: torch.Tensor, rho: torch.Tensor) -> tuple[object, ...]:
    """What dynamo's guards on a call of the generated function mostly tell apart (see ``fused``)."""
    return (
        torch.is_inference_mode_enabled(),
        torch.is_grad_enabled(),
        torch.get_num_threads(),
        z.dtype,
        z.device,
        z.dim(),
        rho.dim(),
        z.requires_grad or u.requires_grad or rho.requires_grad,
        z.is_inference(),
    )


@dataclass(frozen=True, eq=False)
class SymbolicDynamics:
    """The CasADi and torch forms of one simple model's dynamics."""

    model: SimpleModel
    function: ca.Function
    jacobian_function: ca.Function
    _torch: Callable[..., torch.Tensor]

    @classmethod
    def from_model(cls, model: SimpleModel) -> SymbolicDynamics:
        """Build (once per model; cached) the symbolic and torch dynamics of ``model``."""
        return _build(model)

    @property
    def torch_source(self) -> str:
        """The generated torch code (for reading and debugging)."""
        return self._torch.__lvspc_source__  # type: ignore[attr-defined]

    def __call__(self, z: torch.Tensor, u: torch.Tensor, rho: torch.Tensor) -> torch.Tensor:
        """``z[..., n], u[..., k], rho[p] or rho[..., p] → z'[..., n]`` with autograd."""
        return self._torch(*self._inputs(z, u, rho))

    @functools.cached_property
    def fused(self) -> Callable[[torch.Tensor, torch.Tensor, torch.Tensor], torch.Tensor]:
        """:meth:`__call__` through ``torch.compile``: the instructions fused into a few kernels.

        Each generated instruction is one small torch op, so an eager call pays torch's per-op overhead once per
        instruction; fused, a 1000 × 40 cart-pole rollout takes ~3× less and its backward ~5× less
        (``docs/performance.md``, *Symbolic dynamics*). The price: compiling once per process and input kind
        (rank, dtype, autograd or not), 15–75 s cold and a few seconds from inductor's on-disk cache. Where
        inductor cannot compile (no C++ compiler on CPU, ...), it warns once and falls back to the eager
        function: the numbers are the same either way, only slower.

        Every kind (:func:`_call_kind`) gets its own copy of the generated function, so its own dynamo cache:
        dynamo keeps at most ``recompile_limit`` (8) graphs per code object and runs every later kind
        eagerly. A run's filter, MPPI, evaluation and GP fit (inference mode or not, with or without
        autograd, float32 or float64, 1 to 4 dimensions, 1 or 2 threads, and sizes of 1, which dynamo
        specialises) needed 7 to 9 graphs, so some tether sweeps hit the limit.
        """
        compiled: dict[tuple[object, ...], Callable[..., torch.Tensor]] = {}
        state = {"eager": False}

        def call(z: torch.Tensor, u: torch.Tensor, rho: torch.Tensor) -> torch.Tensor:
            args = self._inputs(z, u, rho)
            if not state["eager"]:
                kind = _call_kind(*args)
                if kind not in compiled:
                    compiled[kind] = _compile(_fresh_copy(self._torch))
                try:
                    return compiled[kind](*args)
                except torch._dynamo.exc.BackendCompilerFailed as exc:
                    cause = getattr(exc, "inner_exception", None) or exc
                    warnings.warn(
                        f"{self.model.name}: torch.compile could not compile the dynamics "
                        f"({type(cause).__name__}: {str(cause).strip().splitlines()[0]}); using the eager "
                        "dynamics instead (same numbers, ~3x slower rollouts). Install a C++ compiler, or set "
                        "compile_dynamics=false to skip the attempt.",
                        RuntimeWarning,
                        stacklevel=2,
                    )
                    state["eager"] = True
            return self._torch(*args)

        return call

    def _inputs(self, z: torch.Tensor, u: torch.Tensor, rho: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Checked, dtype-matched arguments of the generated function (a dummy ρ column when p = 0)."""
        n, k, p = self.model.state_dim, self.model.control_dim, self.model.parameter_dim
        if z.shape[-1] != n or u.shape[-1] != k or rho.shape[-1] != p:
            raise ValueError(
                f"{self.model.name}: expected z[..., {n}], u[..., {k}], rho[..., {p}]; got "
                f"{tuple(z.shape)}, {tuple(u.shape)}, {tuple(rho.shape)}"
            )
        u = u.to(dtype=z.dtype)
        rho = rho.to(dtype=z.dtype)
        if p == 0:  # unbind of an empty last axis yields nothing; give the generated code a column to ignore
            rho = torch.zeros((*rho.shape[:-1], 1), dtype=z.dtype, device=z.device)
        return z, u, rho

    def rollout(self, z0: torch.Tensor, controls: torch.Tensor, rho: torch.Tensor) -> torch.Tensor:
        """The states ``[..., T+1, n]`` visited from ``z0`` under ``controls``, ``z0`` first.

        Shapes: ``z0[..., n]``, ``controls[..., T, k]`` (T ≥ 0 steps), ``rho[p]`` or ``rho[..., p]``. The leading
        dimensions ``...`` of the three (for ``controls``, those before ``T``) broadcast as in torch, and the
        result has their broadcast shape: one start under K control sequences is ``z0[n]``,
        ``controls[K, T, k]`` → ``[K, T+1, n]``; B starts each under its own sequence and its own ρ are
        ``z0[B, n]``, ``controls[B, T, k]``, ``rho[B, p]`` → ``[B, T+1, n]``; ``z0[B, 1, n]`` with
        ``controls[K, T, k]`` gives every pair, ``[B, K, T+1, n]``. Step t applies ``controls[..., t, :]``;
        dtype and device are ``z0``'s (controls and ρ are converted), and autograd flows through every step.
        """
        lead = torch.broadcast_shapes(z0.shape[:-1], controls.shape[:-2], rho.shape[:-1])
        states = [z0.expand(*lead, z0.shape[-1])]
        for t in range(controls.shape[-2]):
            states.append(self(states[-1], controls[..., t, :], rho))
        return torch.stack(states, -2)


@functools.lru_cache(maxsize=64)
def _build(model: SimpleModel) -> SymbolicDynamics:
    n, k, p = model.state_dim, model.control_dim, model.parameter_dim
    z = ca.SX.sym("z", n)
    u = ca.SX.sym("u", k)
    rho = ca.SX.sym("rho", p)
    z_next = model.dynamics(z, u, rho)
    if not isinstance(z_next, ca.SX):
        z_next = ca.SX(z_next)
    if z_next.numel() != n:
        raise ValueError(f"{model.name}: dynamics returned shape {z_next.shape}, expected ({n}, 1)")
    z_next = ca.cse(ca.densify(ca.reshape(z_next, n, 1)))  # one torch op per distinct subexpression
    # The generated torch code always receives a rho column (a dummy one when p = 0).
    rho_torch = rho if p > 0 else ca.SX.sym("rho_unused", 1)
    function = ca.Function(f"{model.name}_f", [z, u, rho], [z_next], ["z", "u", "rho"], ["z_next"])
    jac = ca.Function(
        f"{model.name}_jac",
        [z, u, rho],
        [ca.jacobian(z_next, z), ca.jacobian(z_next, u), ca.jacobian(z_next, rho)],
        ["z", "u", "rho"],
        ["dz", "du", "drho"],
    )
    torch_fn = compile_torch(ca.Function("g", [z, u, rho_torch], [z_next]), name=f"{model.name}_dynamics")
    return SymbolicDynamics(model, function, jac, torch_fn)
