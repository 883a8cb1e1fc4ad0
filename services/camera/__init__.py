"""A real camera (package ``services.camera``): ``pickbus camera --source 0|FILE|URL
--calibration FILE`` publishes an arm's eye-in-hand images from OpenCV ``VideoCapture`` as the sim
does, so perception consumes them unchanged.

Inputs: a video source (a device index, a video file, a stream URL) and a calibration file
(:mod:`.calibration`: size, camera matrix, OpenCV distortion, ``T_ee_camera``).

Outputs:

- ``pickbus/<cell>/robot/<arm>/camera/image`` (``pickbus.v1.CameraImage``: RGB8 / JPEG / PNG, the
  calibration's intrinsics + distortion and ``T_ee_camera`` as extrinsics; stamp = exposure time on
  the bus clock, wall time on a real cell, the clock of the gateway's joint states).
- ``pickbus/<cell>/camera-<arm>/status`` (``ServiceStatus``, 1 Hz: phase opening | streaming | lost |
  ended, FAULT with the reason while the source is lost; counters ``frames``, ``size_mismatch``,
  ``source_errors``, ``reopens``, ``loops``) and the liveliness token ``alive/camera-<arm>``.

Modules: :mod:`.calibration` (the file), :mod:`.source` (VideoCapture, stamps), :mod:`.service`
(the bus entry ``run``).
"""
