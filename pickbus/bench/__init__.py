"""The benchmarks: one module per ``pickbus bench <what>``, each with ``HELP``,
``add_arguments(parser)`` and ``run(args) -> int`` (the registry is
:data:`pickbus.cli.bench.BENCHES`).

Why a package inside ``pickbus/`` and not the top-level ``bench/`` folder: the benches ship in
the wheel, so ``pickbus bench <what>`` works from an installed package, not only from a checkout
(a top-level folder is not on ``sys.path`` once installed). The top-level ``bench/`` folder holds
only result data files (the JSON the runs printed).

Benchmarks are not production code: they stand on the test rigs of :mod:`pickbus.testing` (the
one :class:`~pickbus.testing.match_runner.MatchRunner`, the fault observer, the replay, the
burners ...), the same rigs the tests use, and they may reach into a service's internals
(perception's pipeline, the recorder) to measure it. Nothing else imports them: no production
module, no test (the tests import the rigs), no service; an architecture test checks it.
"""
