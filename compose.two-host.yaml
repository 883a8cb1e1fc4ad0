# pickbus across two hosts: one Zenoh router on each host, connected to the other one (Zenoh routes
# between routers; PICKBUS_ROUTER_PEERS is the router's connect list, retried forever, so either
# router can restart and the mesh heals). Every service talks only to the router of its own host
# (tcp/127.0.0.1:7447), exactly as on one machine; compose.yaml stays the single-host deployment.
#
#   robot host   (next to the arm):   router + the sim (or the libfranka gateway) + the gripper
#   compute host (GPU / big CPU box): router + kinematics, perception, strategy, referee, recorder
#
# On each host, from the repository (PICKBUS_HOST names this host's role, PICKBUS_PEER the other
# host's router):
#   robot:   PICKBUS_HOST=robot   PICKBUS_PEER=tcp/<compute-ip>:7447 \
#              docker compose -f compose.two-host.yaml --profile robot up
#   compute: PICKBUS_HOST=compute PICKBUS_PEER=tcp/<robot-ip>:7447 \
#              docker compose -f compose.two-host.yaml --profile compute up --exit-code-from referee
# (`--profile real` instead of `robot`: the gateway instead of the sim.) The routers listen on
# PICKBUS_ROUTER_LISTEN (default every interface, port 7447: open it between the two hosts only);
# the routers are named router-robot and router-compute (`pickbus health router-compute`).
# tests/system/test_two_hosts.py runs this file with the local launcher: two routers on two loopback
# ports, a static match split between them, the compute host's router killed and restarted.

x-pickbus-base: &base
  image: pickbus:latest
  build:
    context: .
    dockerfile: docker/Dockerfile
    network: host
    args:
      BASE: ${PICKBUS_BASE_IMAGE:-python:3.11-slim-bookworm}
  init: true
  stop_signal: SIGTERM
  stop_grace_period: 10s
  network_mode: host
  restart: on-failure
  environment: &env
    PICKBUS_ROUTER: tcp/127.0.0.1:7447
    PICKBUS_CELL: ${PICKBUS_CELL:-default}
    PICKBUS_LOG_FORMAT: json
    MUJOCO_GL: egl
    PYOPENGL_PLATFORM: egl

x-health: &health
  interval: 30s
  timeout: 15s
  retries: 3
  start_period: 120s

x-pickbus: &pickbus
  <<: *base
  depends_on:
    router:
      condition: service_healthy

services:
  # on both hosts
  router:
    <<: *base
    restart: unless-stopped
    environment:
      <<: *env
      PICKBUS_NAME: router-${PICKBUS_HOST:?set PICKBUS_HOST to robot or compute}
      PICKBUS_LISTEN: ${PICKBUS_ROUTER_LISTEN:-tcp/0.0.0.0:7447}
      PICKBUS_ROUTER_PEERS: ${PICKBUS_PEER:?set PICKBUS_PEER to the other host's router, tcp/HOST:7447}
      # a link that stalls (TCP still open, nothing arrives) is closed after 1 s, not Zenoh's 10 s:
      # the far host's tokens vanish with it, so the arm's lease holder is gone and the arm brakes
      PICKBUS_LINK_LEASE_MS: ${PICKBUS_LINK_LEASE_MS:-1000}
    command: ["pickbus", "router"]
    healthcheck:
      <<: *health
      interval: 5s
      test: ["CMD", "pickbus", "health", "router-${PICKBUS_HOST}", "--timeout", "4"]

  # robot host
  sim:
    <<: *pickbus
    profiles: ["robot"]
    environment:
      <<: *env
      PICKBUS_TEAMS: ${PICKBUS_TEAMS:-blue}
      PICKBUS_SEED: ${PICKBUS_SEED:-0}
      PICKBUS_SPEED: ${PICKBUS_SPEED:-max}
      PICKBUS_PACE: perception
      PICKBUS_LEASE: "strategy-{arm}"
      # the images cross the link between the hosts: JPEG (about 1/60 of raw RGB8's bytes at quality 80:
      # two 30 Hz cameras fit a 10 Mbit/s link; perception's accuracy is unchanged, docs/results.md)
      PICKBUS_CAMERA_ENCODING: ${PICKBUS_CAMERA_ENCODING:-jpeg}
      PICKBUS_JPEG_QUALITY: ${PICKBUS_JPEG_QUALITY:-80}
      # sim time stays at 0 until the players on both hosts are alive (tokens cross the routers)
      PICKBUS_WAIT_FOR: "kinematics,gripper,referee,perception-{arm},strategy-{arm}"
    command: ["pickbus", "sim"]
    healthcheck:
      <<: *health
      test: ["CMD", "pickbus", "health", "sim", "--timeout", "10"]

  gateway:
    <<: *pickbus
    profiles: ["real"]
    environment:
      <<: *env
      PICKBUS_TEAMS: ${PICKBUS_TEAMS:-blue}
    command: ["pickbus", "gateway"]
    healthcheck:
      <<: *health
      test: ["CMD", "pickbus", "health", "gateway", "--timeout", "10"]

  gripper:
    <<: *pickbus
    profiles: ["robot", "real"]
    environment:
      <<: *env
      PICKBUS_TEAMS: ${PICKBUS_TEAMS:-blue}
    command: ["pickbus", "gripper"]
    healthcheck:
      <<: *health
      test: ["CMD", "pickbus", "health", "gripper", "--timeout", "10"]

  # compute host
  kinematics:
    <<: *pickbus
    profiles: ["compute"]
    command: ["pickbus", "kinematics"]
    healthcheck:
      <<: *health
      test: ["CMD", "pickbus", "health", "kinematics", "--timeout", "10"]

  perception-blue:
    <<: *pickbus
    profiles: ["compute"]
    command: ["pickbus", "perception", "--arm", "blue"]
    healthcheck:
      <<: *health
      test: ["CMD", "pickbus", "health", "perception-blue", "--timeout", "10"]

  strategy-blue:
    <<: *pickbus
    profiles: ["compute"]
    environment:
      <<: *env
      PICKBUS_POLICY: ${PICKBUS_POLICY_BLUE:-predictive}
      PICKBUS_DURATION: ${PICKBUS_DURATION:-240}
      # across the link its lease heartbeats every 50 ms: the robot host brakes the arm 150 ms after
      # they stop, when a link stalls with its connection open (the transport lease takes 1 s)
      PICKBUS_LEASE_HEARTBEAT_MS: ${PICKBUS_LEASE_HEARTBEAT_MS:-50}
    command: ["pickbus", "strategy", "--team", "blue"]
    healthcheck:
      <<: *health
      test: ["CMD", "pickbus", "health", "strategy-blue", "--timeout", "10"]

  referee:
    <<: *pickbus
    profiles: ["compute"]
    restart: "no"
    environment:
      <<: *env
      PICKBUS_TEAMS: ${PICKBUS_TEAMS:-blue}
      PICKBUS_DURATION: ${PICKBUS_DURATION:-240}
      PICKBUS_EXIT_ON_FINAL: "1"
    command: ["pickbus", "referee"]
    healthcheck:
      <<: *health
      test: ["CMD", "pickbus", "health", "referee", "--timeout", "10"]

  recorder:
    <<: *pickbus
    profiles: ["compute"]
    user: ${PICKBUS_RUN_AS:-pickbus}      # compose.yaml's recorder: the same paths and user
    environment:
      <<: *env
      PICKBUS_SEED: ${PICKBUS_SEED:-0}
      PICKBUS_RECORD_OUTPUT: /runs/
    volumes: ["${PICKBUS_RUNS:-./runs}:/runs"]
    command: ["pickbus", "record"]
    healthcheck:
      <<: *health
      test: ["CMD", "pickbus", "health", "recorder", "--timeout", "10"]

