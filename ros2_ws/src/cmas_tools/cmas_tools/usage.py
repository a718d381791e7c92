"""Command-line usage errors shared by every cmas subcommand (ROS-free)."""

from __future__ import annotations

import argparse


class UsageError(Exception):
    """A bad command line: the subcommand prints it as one line and exits 1."""


class ArgumentParser(argparse.ArgumentParser):
    """argparse, but a bad argument raises :class:`UsageError` instead of exiting 2: exit 2 has
    a meaning of its own in some subcommands (no certificate, commands differ, a run failed)."""

    def error(self, message: str):
        raise UsageError(message)
