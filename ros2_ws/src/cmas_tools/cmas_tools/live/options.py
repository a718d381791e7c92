"""The live view's command-line options, shared by ``cmas run`` and ``cmas replay``."""

from __future__ import annotations

from cmas_tools.live.foxglove_bridge import DEFAULT_HOST, DEFAULT_PORT, preflight
from cmas_tools.usage import UsageError


def add_foxglove_arguments(parser) -> None:
    """``--foxglove``, ``--foxglove-port``, ``--foxglove-host`` (``cmas run`` has the same)."""
    parser.add_argument(
        "--foxglove",
        action="store_true",
        help="serve the topics live over the Foxglove WebSocket protocol (foxglove-sdk), for Foxglove or Lichtblick "
        "with docs/foxglove-layout.json",
    )
    parser.add_argument(
        "--foxglove-port",
        type=int,
        default=DEFAULT_PORT,
        metavar="P",
        help=f"with --foxglove: the port (default {DEFAULT_PORT})",
    )
    parser.add_argument(
        "--foxglove-host",
        default=DEFAULT_HOST,
        metavar="ADDR",
        help=f"with --foxglove: the address to listen on (default {DEFAULT_HOST}: this machine only)",
    )


def check_foxglove_arguments(args) -> None:
    """With ``--foxglove``: foxglove-sdk installed and the port free, else one :class:`UsageError` line."""
    given = args.foxglove_port != DEFAULT_PORT or args.foxglove_host != DEFAULT_HOST
    if given and not args.foxglove:
        raise UsageError("--foxglove-port and --foxglove-host go with --foxglove")
    if not args.foxglove:
        return
    if not 0 <= args.foxglove_port <= 65535:
        raise UsageError(f"--foxglove-port: expected 0..65535, got {args.foxglove_port}")
    try:
        preflight(args.foxglove_host, args.foxglove_port)
    except OSError as exc:
        raise UsageError(f"--foxglove: {exc}") from None
