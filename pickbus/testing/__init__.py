"""Test and benchmark rigs shipped with the library (the way dora ships a mock node).

The benchmarks (:mod:`pickbus.bench`) and the tests import from here; production code under
``pickbus/``, ``services/`` and ``bridge/`` never does (an architecture test checks it).

- :mod:`.sim_rig`: :class:`~.sim_rig.SimRig`, a seeded sim cell with IK-driven camera viewpoints,
  renders with truth (:class:`~.sim_rig.View`).
- :mod:`.sim_motion`: the strategy's motions run in process on a sim cell.
- :mod:`.arm_client`: :class:`~.arm_client.ArmClient`, one arm over the bus (sim bridge or gateway).
- :mod:`.franky`: franky-sim (the libfranka protocol peer) as a process, from its own venv.
- :mod:`.procs`: real service processes (:func:`~.procs.start_proc`, :class:`~.procs.Proc`) and
  the environment that points one at a test bus (:func:`~.procs.proc_env`).
- :mod:`.traffic`: synthetic bus traffic and frames for the recorder's tests and bench.
- :mod:`.faults`: arming the fault points production code declares (:mod:`pickbus.faults`).
- :mod:`.match_runner`: :class:`~.match_runner.MatchRunner`, the one way to run a ``pickbus``
  command (``pickbus match`` ...) as a child process for its last-line JSON result; a match in the
  background (:class:`~.match_runner.MatchProcess`).
- :mod:`.fault_injection`: the faults a match survives (:data:`~.fault_injection.FAULTS`,
  :func:`~.fault_injection.inject`) and what its recording shows of them; :mod:`.observer`: the
  bus observer that judges them; :mod:`.link`: the cable between two routers (Toxiproxy), to shape or cut.
- :mod:`.replay`: a recorded sim match replayed onto a gateway (:mod:`.replay_outcomes`: what
  became of each motion); :mod:`.burners`: CPU burners beside a match; :mod:`.match_stats`:
  figures over match results.

Modules are imported on demand (``from pickbus.testing.sim_rig import SimRig``): importing this
package loads no sim or bus code.
"""
