"""Perception (package ``services.perception``): blocks from an arm's camera images,
and the turntable's motion. Never reads ``sim/truth`` (only the benchmark and tests do, to score).

Inputs (per arm ``<arm>`` = red | blue, cell ``<cell>``):

- ``pickbus/<cell>/robot/<arm>/camera/image`` (``pickbus.v1.CameraImage``, RGB8 / JPEG / PNG with
  intrinsics; stamp = exposure time, bus clock).
- ``pickbus/<cell>/robot/<arm>/joint_state`` (``pickbus.v1.JointState``, >= 500 Hz): kept in a
  history and interpolated at each image's stamp.

Outputs:

- ``pickbus/<cell>/perception/<arm>/detections`` (``pickbus.v1.BlockDetections``, per image):
  block name (e.g. ``static_blue_2``, ``dynamic_5``), tag ids used, ``T_base_block`` pose in
  ``<arm>/panda_link0`` (m, quaternion), up face, static / dynamic by location, confidence 0..1,
  image stamp.
- ``pickbus/<cell>/perception/<arm>/turntable`` (``pickbus.v1.TurntableTrack``, 10 Hz bus time once
  tracking): angular velocity (rad/s, CCW +) with 1-sigma, phase, estimated centre (base frame),
  newest pose of each tracked turntable block (each stamped with its image time).
- ``pickbus/<cell>/perception/<arm>/predict`` (queryable ``PredictRequest -> PredictResponse``):
  pose of turntable block ``block_id`` (name or id) at bus time ``time_ns`` (0 = now), with a 6x6
  covariance; ``image_stamp_ns`` of the answer = the predicted-for time.
- ``pickbus/<cell>/perception/<arm>/debug_image`` (``foxglove.CompressedImage`` JPEG, 5 Hz bus time):
  tags outlined with ids, block axes (x red, y green, z blue), names, up faces.
- ``pickbus/<cell>/perception-<arm>/status`` (``pickbus.v1.ServiceStatus``, 1 Hz): counters
  ``images``, ``processed``, ``rejected``, ``rejected_<reason>`` (reasons in
  :data:`.detector.REJECT_REASONS` and :data:`.state_buffer.LOOKUP_REASONS`), ``tags``, ``blocks``,
  ``predictions``, ``predict_refused``, ...; ``last_error`` names the last rejection.

Modules: :mod:`.detector` (image -> tag poses), :mod:`.blocks` (tags -> fused block poses),
:mod:`.state_buffer` (joint history), :mod:`.tracker` (turntable), :mod:`.service` (bus entry
``run``), :mod:`.bench` (``pickbus bench perception``).
"""
