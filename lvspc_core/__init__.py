"""lvspc: Learned Visual Similarity Predictive Control (Power & Berenson, RA-L 2021) as a plugin framework.

Importing this package discovers nothing: call :func:`lvspc_core.plugins.load_plugins` when you need plugins.
"""

from lvspc_core.hookspecs import hookimpl, hookspec

__all__ = ["hookimpl", "hookspec", "__version__"]
__version__ = "0.1.0"
