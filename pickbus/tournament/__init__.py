"""``pickbus tournament``: course scripts and built-in strategies played against each other.

One job per module:

- :mod:`.entries`: ``[NAME=]builtin:POLICY`` or ``[NAME=]PATH/final.py`` -> :class:`~.entries.Entry`.
- :mod:`.pairing`: entries and seeds -> the matches to play (round robin, or a bracket's rounds).
- :mod:`.limits`: the resource limits an entry runs under (an exec wrapper calling ``setrlimit``).
- :mod:`.play`: one match (red against blue on one bus, one sim, lockstep) -> its result JSON.
- :mod:`.standings`: match results -> the standings (points 3/1/0, ranking), JSON and Markdown.
- :mod:`.report`: standings and match results -> a self-contained ``index.html``.
- :mod:`.run`: the whole tournament (resume, progress, outputs) -> its summary.
"""
