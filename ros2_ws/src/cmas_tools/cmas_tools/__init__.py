"""The ``cmas`` command and its subcommands, the scenario format, the launcher, bags and analysis."""
