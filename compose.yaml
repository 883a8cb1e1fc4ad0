# pickbus deployment: one service per container, all on one Zenoh router.
# This file is also the service graph of the local launcher (`pickbus up`, `pickbus demo`), which
# runs the same commands as local processes with PICKBUS_ROUTER / PICKBUS_LISTEN pointed at loopback.
# Swap one service at a time: e.g. replace `sim` with a real-robot gateway publishing the same keys.
name: pickbus

x-pickbus: &pickbus
  image: pickbus:latest
  build:
    context: .
    dockerfile: docker/Dockerfile
  init: true
  stop_signal: SIGTERM
  stop_grace_period: 10s
  network_mode: host   # loopback endpoints, no multicast scouting
  environment: &env
    PICKBUS_ROUTER: tcp/127.0.0.1:7447
    PICKBUS_CELL: ${PICKBUS_CELL:-default}
    PICKBUS_LOG_FORMAT: json
    MUJOCO_GL: egl
    PYOPENGL_PLATFORM: egl
  depends_on: [router]

services:
  router:
    <<: *pickbus
    depends_on: []
    environment:
      <<: *env
      PICKBUS_LISTEN: tcp/127.0.0.1:7447
    command: ["pickbus", "router"]

  sim:
    <<: *pickbus
    environment:
      <<: *env
      PICKBUS_TEAMS: ${PICKBUS_TEAMS:-blue}
      PICKBUS_SEED: ${PICKBUS_SEED:-0}
      PICKBUS_SPEED: ${PICKBUS_SPEED:-1}
      PICKBUS_PACE: ${PICKBUS_PACE:-none}
    command: ["pickbus", "sim"]

  kinematics:
    <<: *pickbus
    command: ["pickbus", "kinematics"]

  gripper:
    <<: *pickbus
    environment:
      <<: *env
      PICKBUS_TEAMS: ${PICKBUS_TEAMS:-blue}
    command: ["pickbus", "gripper"]

  perception-blue:
    <<: *pickbus
    profiles: ["blue", "match"]
    command: ["pickbus", "perception", "--arm", "blue"]

  perception-red:
    <<: *pickbus
    profiles: ["red", "match"]
    command: ["pickbus", "perception", "--arm", "red"]

  strategy-blue:
    <<: *pickbus
    profiles: ["blue", "match"]
    environment:
      <<: *env
      PICKBUS_POLICY: ${PICKBUS_POLICY_BLUE:-predictive}
    command: ["pickbus", "strategy", "--team", "blue"]

  strategy-red:
    <<: *pickbus
    profiles: ["red", "match"]
    environment:
      <<: *env
      PICKBUS_POLICY: ${PICKBUS_POLICY_RED:-periodic}
    command: ["pickbus", "strategy", "--team", "red"]

  referee:
    <<: *pickbus
    profiles: ["match"]
    environment:
      <<: *env
      PICKBUS_TEAMS: ${PICKBUS_TEAMS:-blue}
      PICKBUS_DURATION: ${PICKBUS_DURATION:-240}
    command: ["pickbus", "referee"]

  recorder:
    <<: *pickbus
    profiles: ["record"]
    volumes: ["./runs:/runs"]
    command: ["pickbus", "record", "--output", "/runs/session.mcap"]
