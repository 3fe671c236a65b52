"""Optional peer planners (installed by the ``[peers]`` extra): the one-line error when one is missing."""

from __future__ import annotations

import importlib.util

from gcpgp_opt.errors import UserError

PEERS_EXTRA = "pip install gcpgp-opt[peers]"
"""How to install every peer (from a checkout: ``scripts/setup_peers.sh``, see ``docs/peers.md``)."""


class PeerMissing(UserError, ImportError):
    """A peer planner's package is not installed (the message is one line naming the extra)."""


def require_peer(planner: str, module: str, package: str) -> None:
    """Raise :class:`PeerMissing` unless ``module`` (from PyPI package ``package``) can be imported."""
    try:
        found = importlib.util.find_spec(module) is not None
    except (ImportError, ValueError):
        found = False
    if not found:
        raise PeerMissing(f"planner {planner!r} needs {package}, which is not installed: {PEERS_EXTRA}")
