"""Fail fast: what ``lvspc run`` verifies before it collects data or trains anything.

A model whose dynamics return the wrong shape, an env without an info key, or images the CNN cannot take
would otherwise surface minutes into a run, after the perception ensemble was trained. The contract suite
already knows how to find each of these, so the pre-flight runs its checks on exactly the components the run
would wire (``lvspc check MODEL ENV``: the model, the env, the pairing, its renderer and its cost) and the
image-size rule of the perception CNN, and stops at the first problem with the check's own message.
"""

from __future__ import annotations

from lvspc_core.config import RunConfig
from lvspc_core.plugins import Registry


class PreflightError(ValueError):
    """A component the run would use fails a contract check; the message is the check's."""


def preflight(registry: Registry, config: RunConfig) -> None:
    """Raise :class:`PreflightError` if the run's model, renderer, env or cost breaks its contract."""
    from lvspc_core.perception.ensemble import check_image_size
    from lvspc_core.testing import check_registry

    failed = [r for r in check_registry(registry, [config.model, config.env]) if r.failed]
    if failed:
        more = f" (and {len(failed) - 1} more)" if len(failed) > 1 else ""
        raise PreflightError(
            f"{failed[0].line()}{more}; nothing was trained. Fix the component; "
            f"`lvspc check {config.model} {config.env}` lists every check"
        )
    renderer = registry.renderer_for(config.model, config.env)
    try:
        check_image_size(renderer.image_spec, config.perception)
    except ValueError as exc:
        raise PreflightError(f"renderer {renderer.name!r}: {exc}") from None
