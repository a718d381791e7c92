"""``cmas bag reindex BAG``: make the bag folder of a killed recorder a complete bag again.

BAG is a bag folder whose ``.mcap`` a recorder killed with SIGKILL left without its summary,
footer and metadata (and with no ``metadata.yaml``). Every message that reached the disk (every
complete chunk) is written into a new complete ``.mcap`` (summary, indexes, statistics, the
``rosbag2`` metadata record) with its ``metadata.yaml``; the original file is kept beside it as
``<name>.mcap.orig``. Interrupted, it leaves the bag readable and finishes when run again
(:mod:`cmas_tools.bag.reindex`). Prints the messages recovered per topic. A complete bag is left
as it is.

Exit codes (:mod:`cmas_tools.usage`): 0 done, or nothing to do; 1 bad input: BAG is no bag folder
(missing, a file, no .mcap, not MCAP), is damaged (bytes changed after they were written: it is
left as it is), or the folder cannot be written.
"""

from __future__ import annotations

import sys
from pathlib import Path

from cmas_tools.bag.reader import BagError
from cmas_tools.bag.reindex import ReindexError, ReindexResult, reindex_bag
from cmas_tools.usage import ArgumentParser, UsageError, run_subcommand


def parse_args(argv: list[str]):
    parser = ArgumentParser(prog="cmas bag", description=__doc__.split("\n\n")[0])
    actions = parser.add_subparsers(dest="action", metavar="ACTION", required=True)
    reindex = actions.add_parser(
        "reindex",
        help="rebuild a complete bag (summary, indexes, metadata.yaml) from a killed recorder's folder",
        description=__doc__.split("\n\n")[1],
    )
    reindex.add_argument("bag", metavar="BAG", help="bag folder")
    return parser.parse_args(argv)


def describe(result: ReindexResult) -> list[str]:
    """The lines ``cmas bag reindex`` prints for ``result``."""
    total = sum(result.counts.values())
    where = result.folder
    if result.action == "complete":
        return [f"bag reindex: {where} is complete ({total} messages, summary and metadata.yaml): nothing changed"]
    if result.action == "metadata":
        lines = [f"bag reindex: {where}: {result.mcap_path.name} was complete; wrote its metadata.yaml"]
    else:
        assert result.original is not None
        read = f" ({result.truncation.describe()})" if result.truncation is not None else ""
        lines = [
            f"bag reindex: {where}: {result.mcap_path.name} was not finished{read}; rewrote it complete, "
            f"the original is kept as {result.original.name}"
        ]
    topics = len(result.counts)
    lines.append(f"bag reindex: recovered {total} messages on {topics} topic{'' if topics == 1 else 's'}:")
    width = max((len(topic) for topic in result.counts), default=0)
    lines += [f"  {topic:<{width}}  {count}" for topic, count in sorted(result.counts.items())]
    return lines


def command(argv: list[str]) -> int:
    """``cmas bag`` on ``argv``: its exit code; bad input raises :class:`UsageError`."""
    args = parse_args(argv)
    try:
        result = reindex_bag(Path(args.bag))
    except (BagError, ReindexError) as exc:
        raise UsageError(str(exc)) from None
    except OSError as exc:
        raise UsageError(f"{args.bag}: cannot rewrite the bag: {exc}") from None
    for line in describe(result):
        print(line)
    return 0


def main(argv: list[str] | None = None) -> int:
    """:func:`command` with the exit codes, errors and signals of :mod:`cmas_tools.usage`."""
    return run_subcommand("bag", command, argv)


if __name__ == "__main__":
    sys.exit(main())
