"""The subcommands of ``cmas``: one module each, with ``main(argv) -> int``."""
