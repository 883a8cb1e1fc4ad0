"""MCAP as a library: the file format logic behind ``pickbus record``, ``pickbus play``,
``pickbus inspect`` and ``pickbus mcap`` (the services that use it live in ``services/recorder/``).

Inputs: MCAP files (read) and records to write. Outputs: MCAP files, summaries and reports.

Modules: :mod:`pickbus.mcap.writer` (the crash-tolerant writer), :mod:`pickbus.mcap.recover` (scan a
file without trusting its end, rewrite it with a summary), :mod:`pickbus.mcap.inspect` (a file's
summary), :mod:`pickbus.mcap.seq_stats` (sequence gaps per channel).
"""
