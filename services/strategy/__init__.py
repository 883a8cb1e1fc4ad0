"""Strategy (package ``services.strategy``): one team's match, as a bus service.

``pickbus strategy --team blue|red --policy static|periodic|predictive [--duration S]`` plays the
Pick and Place Challenge for one robot: the four static blocks first (the report's two-stage
method), then the turntable with the chosen policy, stacking everything on the team's goal
platform. It never reads ground truth (``sim/truth`` or anything under ``pickbus/<cell>/sim/``).

Inputs (``<cell>``, ``<arm>`` = the team):

- ``pickbus/<cell>/clock`` (sim time: every timeout and the match clock are bus time)
- ``pickbus/<cell>/robot/<arm>/joint_state`` (q; ``effort_ext`` -> TCP force for guarded moves),
  ``.../motion_state``, ``.../command_result``, ``.../gripper_state``
- ``pickbus/<cell>/perception/<arm>/detections`` (BlockDetections), ``.../turntable``
  (TurntableTrack: omega, centre), ``.../predict`` (queryable PredictRequest -> PredictResponse)
- ``pickbus/<cell>/kinematics/plan`` (joint-waypoint plans of the periodic policy)
- ``pickbus/<cell>/gripper/<arm>/command`` (queryable), ``.../events``

Outputs:

- ``pickbus/<cell>/robot/<arm>/joint_target``, ``.../joint_trajectory``, ``.../stop`` (motions)
- gripper commands through the gripper service
- ``pickbus/<cell>/strategy-<arm>/status`` (ServiceStatus, 1 Hz): phase = the state machine state;
  counters: ``state_<state>`` (transitions into it), ``grasp_ok``, ``grasp_failed``,
  ``grasp_retries``, ``grasp_blocked``, ``dynamic_grasp_ok`` / ``_failed``, ``placed``,
  ``recentred``, ``calibrated``, ``stack_confirmed`` / ``stack_toppled`` / ``stack_unseen``, ``det_rejected_<reason>``
  (malformed detections skipped), ``predict_refused``, ``motion_failed_<code>``, ``recoveries``,
  ``periodic_cycles``, ``periodic_captures``, ``stack`` (blocks believed on the stack).
- Logs: every transition ``FROM -> TO (why)`` (field ``event=transition``), and at the end one
  ``strategy summary`` record (``event=summary``) with the outcome figures and counters.

Modules (one job each): :mod:`.geometry` (nominal cell geometry, poses), :mod:`.motion` (bus
motions, DLS lines, guarded moves, TCP force), :mod:`.observe` (fused looks, tracks and
predictions over :class:`pickbus.client.Detections`, which validates every detection),
:mod:`.calibration` (camera mounting error fitted to arm-made truth), :mod:`.handeye` (the
calibration procedure with the first block), :mod:`.stacking` (stack model, guarded placing,
re-measuring, recentring), :mod:`.static` (static picks), :mod:`.turntable` (disk model),
:mod:`.periodic` and :mod:`.predictive` (the turntable policies' moves), :mod:`.policies` (the
policy registry), :mod:`.model` (the match model: what the team believes, one dataclass every
handler shares), :mod:`.states` and :mod:`.match_fsm` (the state machine over the model),
:mod:`.escalate` (a failed placement's ladder), :mod:`.resume` (the RESUME state), :mod:`.state_msg`
(the published StrategyState and the match window), :mod:`.service`
(entry), :mod:`.bench` (``pickbus bench match``).
"""
