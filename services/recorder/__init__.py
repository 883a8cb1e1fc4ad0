"""The MCAP recorder and player: every session leaves a file Foxglove opens, and any file can be
played back onto the bus.

Inputs
    The bus: every sample on ``pickbus/<cell>/**`` (or ``pickbus record --keys``), decoded only as
    far as its ``Header`` (seq, stamp); the bus clock ``pickbus/<cell>/clock`` for receive times.
    Optional world config YAML, seed and strategy (flags or ``PICKBUS_WORLD``, ``PICKBUS_SEED``,
    ``PICKBUS_STRATEGY``) for the metadata.

Outputs
    ``pickbus record`` writes one MCAP file (or a rotated series): one channel per key, message
    encoding ``protobuf``, schema = FileDescriptorSet with dependencies, log time = receive time on
    the bus clock, publish time = ``header.stamp_ns``, sequence = ``header.seq``, zstd chunks, all
    indexes and the summary, metadata records ``pickbus`` (software version, git revision, ...),
    ``session`` (seed, strategy), ``world`` (if given), and at close ``sequence_gaps`` and
    ``recorder_stats``; plus derived ``foxglove/...`` channels (images, calibration, frame
    transforms, scene cubes, logs; see :mod:`pickbus.viz.foxglove`, shared with ``pickbus view``).
    Status (counters: received, written, dropped, queue bytes, gaps, ...) on
    ``pickbus/<cell>/recorder/status``; liveliness token ``pickbus/<cell>/alive/recorder``.

    ``pickbus play`` republishes a file onto the bus with the recorded encodings and original
    relative timing (``--rate``), optionally the bus clock (``--clock``), without the outputs of
    ``--replace`` services, and re-serves latched keys to late subscribers.

    ``pickbus inspect`` summarises a file; ``pickbus mcap recover IN OUT`` rewrites a file cut off
    by a crash with a summary; ``pickbus bench recorder`` measures throughput, losses and playback
    timing.

Modules (the services on the MCAP library :mod:`pickbus.mcap`: writer, reader, recover, inspect,
check, channel metadata, sequence gaps): recording: :mod:`services.recorder.service`
(``pickbus record``), :mod:`services.recorder.recorder` (queue -> writer thread -> files),
:mod:`services.recorder.recv_clock` (receive times), :mod:`services.recorder.byte_queue`,
:mod:`services.recorder.options`, :mod:`services.recorder.provenance` (git revision);
derived channels: :mod:`pickbus.viz.foxglove`; playback: :mod:`services.recorder.play`
(``pickbus play``), :mod:`services.recorder.player`, :mod:`services.recorder.play_reader`
(read-ahead child process), :mod:`services.recorder.play_timing`,
:mod:`services.recorder.play_lease`, :mod:`services.recorder.play_follow`,
:mod:`services.recorder.progress`; file verbs: :mod:`services.recorder.inspect`
(``pickbus inspect``), :mod:`services.recorder.mcap_cli` (``pickbus mcap``);
its benchmark is :mod:`pickbus.bench.recorder`. Types, encodings and headers come from
:mod:`pickbus.bus.wire`; the bench's traffic from :mod:`pickbus.testing.traffic`.
"""
