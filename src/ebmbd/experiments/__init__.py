"""Reproductions of the paper's tables and figures, one module per command.

Each module exposes ``add_arguments(parser)`` and ``main(args) -> int`` and
is listed in ``REPRODUCERS``; ``ebmbd reproduce NAME`` runs it.
"""

REPRODUCERS: dict[str, str] = {
    "table1": "ebmbd.experiments.table1",
    "table2": "ebmbd.experiments.table2",
    "comparison": "ebmbd.experiments.comparison",
    "figures": "ebmbd.experiments.figures",
    "suite": "ebmbd.experiments.suite",
    "mpc": "ebmbd.experiments.mpc",
}
