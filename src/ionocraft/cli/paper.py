"""``ionocraft paper``: the reproduction of sections II-III."""

from __future__ import annotations

COMMAND = "paper"
HELP = "reproduce sections II-III of the source paper"
ORDER = 10


def add_arguments(parser):
    parser.add_argument("--json", action="store_true",
                        help="print the rank table (rank against alpha and C) as JSON")


def run(args):
    if args.json:
        from ..analysis.paper import rank_table
        from .common import print_json

        print_json({"rank_table": rank_table()})
        return 0
    from ..analysis.paper import paper_report

    print(paper_report())
    return 0
