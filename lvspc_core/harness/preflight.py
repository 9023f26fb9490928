"""Fail fast: what ``lvspc run`` verifies before it collects data or trains anything.

A model whose dynamics return the wrong shape, an env without an info key, or images the CNN cannot take
would otherwise surface minutes into a run, after the perception ensemble was trained. The contract suite
already knows how to find each of these, so the pre-flight runs its quick checks on exactly the components the
run would wire (``run_quick_checks``: the model, renderer, env and cost of the pairing) and the perception
CNN's image-size rule, and stops at the first problem with the check's own message.
"""

from __future__ import annotations

from lvspc_core.config import RunConfig
from lvspc_core.contracts.registry import Registry


class PreflightError(ValueError):
    """A component the run would use fails a contract check; the message is the check's, in one line."""


def preflight(registry: Registry, config: RunConfig) -> None:
    """Raise :class:`PreflightError` if the run's model, renderer, env or cost breaks its contract."""
    from lvspc_core.perception.ensemble import check_image_size
    from lvspc_core.testing import ContractError, run_quick_checks

    pairing = registry.pairing(config.model, config.env, config.cost)
    try:
        run_quick_checks(pairing)
    except ContractError as exc:
        raise PreflightError(f"{exc}; nothing was trained") from None
    try:
        check_image_size(pairing.renderer.image_spec, config.perception)
    except ValueError as exc:
        raise PreflightError(f"renderer {pairing.renderer.name!r}: {exc}") from None
