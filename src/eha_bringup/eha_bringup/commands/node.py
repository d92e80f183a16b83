"""`eha node list`: the nodes on the live graph (hidden '_' nodes only with --all)."""

from __future__ import annotations

import argparse

from eha_bringup.commands.discovery import DEFAULT_SPIN_TIME, SETTLE_S


def register(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = sub.add_parser("node", help="inspect nodes of the live graph: list")
    verbs = p.add_subparsers(dest="verb", metavar="VERB")
    verbs.required = True
    lst = verbs.add_parser("list", help="list the nodes on the graph")
    lst.add_argument("-a", "--all", action="store_true", help="also hidden nodes (a name part starts with '_')")
    lst.add_argument("-c", "--count-nodes", action="store_true", help="print only the number of nodes")
    lst.add_argument(
        "--spin-time",
        type=float,
        default=DEFAULT_SPIN_TIME,
        metavar="S",
        help=f"seconds of graph discovery before answering (default {DEFAULT_SPIN_TIME:g}); then until the graph "
        f"is unchanged for {SETTLE_S:g} s, at most as long again (docs/recording.md)",
    )
    lst.set_defaults(func=cmd_list)


def full_name(name: str, namespace: str) -> str:
    return f"{namespace.rstrip('/')}/{name}"


def is_hidden(fqn: str) -> bool:
    return any(part.startswith("_") for part in fqn.split("/") if part)


def cmd_list(args: argparse.Namespace) -> int:
    from eha_bringup.commands.discovery import graph_picture, settle
    from eha_bringup.errors import CommandError
    from eha_bringup.graph.session import graph_session

    if not args.spin_time >= 0:
        raise CommandError(f"--spin-time must be >= 0 s, got {args.spin_time}")
    with graph_session("node") as s:
        settle(lambda t: s.executor.spin_once(timeout_sec=t), lambda: graph_picture(s.node), args.spin_time)
        own = full_name(s.node.get_name(), s.node.get_namespace())
        names = sorted({full_name(n, ns) for n, ns in s.node.get_node_names_and_namespaces()} - {own})
        if not args.all:
            names = [n for n in names if not is_hidden(n)]
        if args.count_nodes:
            print(len(names))
        else:
            for n in names:
                print(n)
    return 0
