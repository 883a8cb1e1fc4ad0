"""The ``pickbus`` command line: one module per verb, listed in :data:`pickbus.cli.main.VERBS`."""
