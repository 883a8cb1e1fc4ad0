"""A course script that times itself with the ``time`` module, a thread, an Event, a Queue and rospy
(tests/system/test_course_clock.py). Parameters: ``out`` (the JSON it writes), ``sleep`` (s, default 3),
``arm`` (make an ArmController before ENTER), ``bus`` (False: no bus, no rospy time, no ENTER).
"""
import datetime
import json
import queue
import threading
import time

import rospy

out = {"sleep_is_builtin": type(time.sleep).__name__ == "builtin_function_or_method", "pre": time.time()}
if rospy.has_param("arm"):
    from core.interfaces import ArmController
    calls = []
    arm = ArmController(on_state_callback=lambda state: calls.append(state["timestamp"]["secs"]))
    out["q_before_enter"] = [float(v) for v in arm.get_positions()]
BUS = rospy.get_param("bus", True)   # False: no bus to talk to (the wall-clock check runs the host alone)
rospy_time = rospy.get_time if BUS else time.time
if BUS:
    input("\nWaiting for start... Press ENTER to begin!\n")
w0 = datetime.datetime.now().timestamp()   # C reads the system clock: wall time
t0, m0, p0, n0, r0 = time.time(), time.monotonic(), time.perf_counter(), time.monotonic_ns(), rospy_time()
SLEEP = float(rospy.get_param("sleep", 3.0))
time.sleep(SLEEP)
t1, m1, p1, n1, r1 = time.time(), time.monotonic(), time.perf_counter(), time.monotonic_ns(), rospy_time()
w1 = datetime.datetime.now().timestamp()
out.update(t0=t0, slept_time=t1 - t0, slept_monotonic=m1 - m0, slept_perf=p1 - p0, slept_ns=n1 - n0,
           slept_rospy=r1 - r0, slept_wall=w1 - w0)



def compute(cpu_s=0.2):
    """Busy for cpu_s of CPU time (not patched); returns the sim time that passed meanwhile."""
    a, c = time.monotonic(), time.process_time()
    while time.process_time() - c < cpu_s:
        sum(i * i for i in range(1000))
    return time.monotonic() - a


out["main_compute"] = compute()
done = threading.Event()
got = {}


def worker():
    got["worker_compute"] = compute()
    a = time.monotonic()
    time.sleep(0.5)
    got["worker_slept"] = time.monotonic() - a
    done.set()


th = threading.Thread(target=worker)
a = time.monotonic()
th.start()
out["event_set"] = done.wait(30.0)
out["event_waited"] = time.monotonic() - a
th.join()
out.update(got)
a = time.monotonic()
out["event_timed_out"] = not threading.Event().wait(0.25)
out["event_timeout"] = time.monotonic() - a
a = time.monotonic()
try:
    queue.Queue().get(timeout=0.2)
except queue.Empty:
    out["queue_timeout"] = time.monotonic() - a
if BUS:
    a = rospy_time()
    rospy.sleep(0.25)
    out["rospy_slept"] = rospy_time() - a
if BUS:   # a busy wait on the clock, as course scripts wrote them: sim time steps through it
    from core.utils import time_in_seconds
    a = time.time()
    while time.time() < a + 0.3:
        pass
    out["spun_time"] = time.time() - a
    a = time_in_seconds()
    while time_in_seconds() < a + 0.2:
        pass
    out["spun_utils"] = time_in_seconds() - a
out["end"] = time.time()
if rospy.has_param("arm"):
    out["state_callbacks"], out["last_callback_s"] = len(calls), calls[-1] if calls else None
with open(rospy.get_param("out"), "w") as f:
    json.dump(out, f)
print("clock script done", out)
