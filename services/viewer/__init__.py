"""Live view (package ``services.viewer``): ``pickbus view`` serves the live bus to the
Foxglove app over Foxglove's WebSocket protocol (``foxglove-sdk``), default ``ws://127.0.0.1:8765``.

Inputs (subscribed, never ``sim/truth``): ``pickbus/<cell>/robot/<arm>/joint_state``,
``.../camera/image``, ``.../command_result``, ``.../status``; ``pickbus/<cell>/perception/<arm>/
detections`` and ``debug_image``; ``pickbus/<cell>/strategy/<arm>/tf`` (a course script's
frames); ``pickbus/<cell>/referee/score`` and ``events``;
``pickbus/<cell>/<service>/status``; the bus clock.

Outputs: WebSocket channels with protobuf schemas, the recorder's derived channels from the same
code (:mod:`pickbus.viz.foxglove`): ``foxglove/tf/...`` (world -> base -> links, TCP -> camera,
detected blocks), ``foxglove/image/...`` (JPEG) and ``foxglove/calibration/...`` of each arm
camera, ``foxglove/scene/perception/<arm>/detections`` (cubes), ``foxglove/log`` (score, referee
events, refusals, service state changes); plus the score and perception's annotated image unchanged
and a course script's frames on their bus keys. The layout ``foxglove/pickbus-layout.json`` shows them. Status counters
(received, published, dropped, image_skipped, clients) on ``pickbus/<cell>/view/status``;
liveliness token ``pickbus/<cell>/alive/view``.

Modules: :mod:`.service` (the verb), :mod:`.live` (queue, worker, SDK channels).
"""
