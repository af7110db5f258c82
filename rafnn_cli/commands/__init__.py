"""What the commands do between parsing their options and printing, one module per command.

:mod:`rafnn_cli.cli` declares each command's options and calls one function here (or, for
``report``, ``bench``, ``plot`` and ``export``, the engine itself). A module here loads and
checks the inputs, calls the engines (:mod:`rafnn_cli.runner`, :mod:`rafnn_cli.analysis`,
:mod:`rafnn_cli.logs`, :mod:`rafnn_cli.tuning`), renders the result through
:mod:`rafnn_cli._output` and raises ``typer.Exit(1)`` when a gate fails or a run diverges.
"""
