"""The arm camera on demand for a course script.

Under lockstep the sim renders an arm camera only for frames someone asked for (camera demand,
``pickbus sim --camera-demand auto``): a frame nobody reads costs a render, a perception pass and a
barrier round trip. A course script reads the camera two ways, and each asks for what it reads:

- ``ObjectDetector.get_detections()`` (:func:`fresh_detections`): asks perception for the next
  processed frame after now and, under lockstep once the match runs, waits for it on the bus clock
  (the next camera slot: at most a camera period, 33 ms at 30 Hz, of sim time; compute is free), so
  it returns the blocks of a frame taken at the call, where the course returned those of the newest
  frame (taken up to a period and its processing before). Outside lockstep it only asks (the cameras
  stream there) and returns at once.
- A ``rospy.Subscriber`` on the arm camera's image or calibration (:class:`CameraStream`): a standing
  demand of every frame for as long as it is subscribed (from the match's start), renewed every
  :data:`STREAM_RENEW_S` bus s of frames, as they arrive.
"""

from __future__ import annotations

import threading

from pickbus.course.session import CourseSession

__all__ = ["fresh_detections", "CameraStream", "DEMAND_WAIT_S", "STREAM_WINDOW_S", "STREAM_RENEW_S"]

#: how long ``get_detections`` waits for the frame it asked for (bus s; a frame comes a camera period later)
DEMAND_WAIT_S = 0.5
#: a standing demand's window (bus s; at most 1,000 frames: 30 s at 30 Hz) and how often it is renewed
STREAM_WINDOW_S = 30.0
STREAM_RENEW_S = 20.0


def fresh_detections(s: CourseSession) -> None:
    """Ask for the next processed frame of ``s``'s arm camera after now; under lockstep, once the match
    runs, wait for it (see the module doc). Before ENTER no time passes under lockstep: no wait."""
    clock = s.node.clock
    if clock.lockstep:
        if s.started:
            s.detections.collect(1, after_s=clock.now(), timeout_s=DEMAND_WAIT_S)
    elif clock.source == "sim":   # (bus time is sim time: the demand's window is in it)
        now = clock.now()
        s.detections.demand(1, after_s=now, until_s=now + DEMAND_WAIT_S)


class CameraStream:
    """A standing demand of every frame of ``s``'s arm camera until :meth:`close` (requester
    ``<service>:stream``, apart from the detector's own demands): sent when the match starts (before
    it bus time is not sim time yet, and under lockstep nothing renders), renewed from the frames
    themselves (:meth:`seen`) every :data:`STREAM_RENEW_S` bus s of them, so no thread of its own."""

    def __init__(self, s: CourseSession) -> None:
        self._s = s
        self.requester = f"{s.node.service}:stream"
        self._lock = threading.Lock()
        self._closed = False
        self._renew_ns: int | None = None   # the frame stamp at which the demand is renewed
        s.on_start(self._renew)

    def _put(self, frames: int, window_s: float) -> int:
        now_ns = self._s.node.clock.now_ns()
        self._s.detections.demand_ns(frames, after_ns=now_ns, until_ns=now_ns + int(window_s * 1e9),
                                     requester="stream")
        return now_ns

    def _renew(self) -> None:
        with self._lock:
            if not self._closed:
                self._renew_ns = self._put(1000, STREAM_WINDOW_S) + int(STREAM_RENEW_S * 1e9)

    def seen(self, stamp_ns: int) -> None:
        """A frame stamped ``stamp_ns`` came: renew the demand once its window is partly used."""
        due = self._renew_ns
        if due is not None and stamp_ns >= due:
            self._renew()

    def close(self) -> None:
        """Withdraw the demand."""
        with self._lock:
            if self._closed:
                return
            self._closed = True
            if self._renew_ns is not None:
                self._put(0, 0.0)
