"""MCAP as a library: the file format logic behind ``pickbus record``, ``pickbus play``,
``pickbus inspect`` and ``pickbus mcap`` (the services and verbs that use it live in
``services/recorder/``).

Inputs: MCAP files (read) and records to write. Outputs: MCAP files, summaries and reports. No
bus session: the services bring the Zenoh side (samples in, publishers out).

Modules: :mod:`pickbus.mcap.writer` (the crash-tolerant writer, protobuf schemas from the type
registry of :mod:`pickbus.bus.wire`), :mod:`pickbus.mcap.recover` (scan a file without trusting its
end, rewrite it with a summary), :mod:`pickbus.mcap.inspect` (a file's summary, from the index
where there is one), :mod:`pickbus.mcap.check` (verify a file end to end),
:mod:`pickbus.mcap.seq_stats` (sequence gaps per channel and the ``sequence_gaps`` record),
:mod:`pickbus.mcap.channels` (what a channel's metadata says: encoding, derived, latched),
:mod:`pickbus.mcap.reader` (an indexed recording opened for replay).
"""
