# pickbus deployment: one service per container, all on one Zenoh router. The single description of
# the deployment: `docker compose` (the plugin) and Debian's `docker-compose` 1.29 run it in
# containers; the local launcher (pickbus/launch/: `pickbus up`, `pickbus match`, `pickbus demo`, the
# tests) runs the same commands and environments as local processes, with the same depends_on
# conditions, healthchecks and restart policies (PICKBUS_ROUTER / PICKBUS_LISTEN may point at a
# loopback port of its own).
#
# Profiles (`.env` sets COMPOSE_PROFILES=sim, so a bare `docker compose up` starts a working cell;
# naming any --profile replaces that default):
#   (none)  router, kinematics, gripper: in every deployment
#   sim     the MuJoCo bridge, paced by the wall clock (PICKBUS_SPEED, default 1 = real time)
#   real    the libfranka gateway (`pickbus gateway`: PICKBUS_ROBOT_IP, PICKBUS_ROBOT_MODEL) instead of
#           the sim, speaking the same keys, and the real camera (`pickbus camera`: PICKBUS_CAMERA_SOURCE,
#           the calibration file in PICKBUS_CONFIG_DIR, default ./config/camera.yaml; a USB camera also
#           needs `devices: [/dev/video0]` in an override file)
#   match   one match: a sim that holds sim time until every player is alive (start barrier), that
#           stops an arm whose strategy dies (lease) and waits for each camera frame's detections
#           (pacing), plus perception, strategy and the referee, which exits after the final score
#           (`docker compose --profile match up --exit-code-from referee`)
#   red     the red team as well (with --profile match and PICKBUS_TEAMS=red,blue)
#   record  the recorder: a new MCAP file per start in ${PICKBUS_RUNS:-./runs} (below)
#   view    the live Foxglove WebSocket view (`pickbus view`): ws://127.0.0.1:8765 for the Foxglove app
#   secure  `certs`, a one-shot that makes the secrets (a CA, a certificate and password per service,
#           the router's ACL generated from the key table) in the `secrets` volume:
#           `docker compose --profile secure run --rm certs`; then any profile with
#           PICKBUS_SECRETS=/run/pickbus-secrets runs authenticated (user/password + mutual TLS) under
#           the ACL (README: Security). Secrets live only in that volume, never in the repository.
# The project is named by COMPOSE_PROJECT_NAME in `.env` (docker-compose 1.29 rejects a top-level
# `name:`). Every container uses the host's network (loopback endpoints, no multicast scouting), so
# a port here is the same port of the host in both worlds, and a service's identity is its name
# here in both (the launcher sets PICKBUS_NAME to it; in a container each verb's default name is it).
#
# Paths in both worlds: commands and environments name container paths (/runs/, /run/pickbus-secrets,
# /run/pickbus-config); each is the target of one of the service's volumes, and the local launcher
# (pickbus/launch/mounts.py) puts that volume's host folder in its place:
#   ${PICKBUS_RUNS:-./runs}:/runs                  recordings. docker: ./runs beside this file (create
#                                                  it first: a folder docker creates is root's);
#                                                  `pickbus up`: ./runs under its working directory
#   ${PICKBUS_CONFIG_DIR:-./config}:/run/pickbus-config   the same rule (read-only)
#   secrets:/run/pickbus-secrets                   a named volume in docker; locally the folder its
#                                                  x-pickbus-local names (./secrets, `pickbus certs`')
# From the checkout's root both worlds name the same folders. A value that is a path below no
# mount target (an absolute PICKBUS_SECRETS of the host, say) is passed as it is.
# compose.zenoh-router.yaml swaps `pickbus router` for the official eclipse/zenoh router image.

# The deployments `pickbus graph --check` checks (tests/unit/test_graph.py: each passes, every profile
# is in one): the profiles started together, as COMPOSE_PROFILES spells them, with the variables the
# deployment needs; `only`: a one-shot run (`docker compose run`). A started service's every required
# input (the WIRING declared beside its entry point: pickbus/launch/wiring.py) must be some started
# service's output. Compose ignores `x-` keys.
x-pickbus-deployments:
  - profiles: [sim]
  - profiles: [sim, record]
  - profiles: [sim, view]
  - profiles: [real]
  - profiles: [match]
  - profiles: [match, red]
    environment: {PICKBUS_TEAMS: "red,blue"}
  - profiles: [match, record, view]
  - only: [certs]

x-pickbus-base: &base
  image: pickbus:latest
  build:
    context: .
    dockerfile: docker/Dockerfile
    network: host      # apt and pip reach their registries through the host's network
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
    PICKBUS_SECRETS: ${PICKBUS_SECRETS:-}   # the secure profile: the mounted secrets folder (empty: plain)
    # time: realtime (a real robot, a real camera) or lockstep (sim time advances only when every
    # participant below is done with the present: a match is a function of its seed)
    PICKBUS_CLOCK: ${PICKBUS_CLOCK:-realtime}
    PICKBUS_LOCKSTEP_PARTICIPANTS: "gripper,referee,perception-{arm},strategy-{arm}"
  volumes: ["secrets:/run/pickbus-secrets:ro"]

# A service's probe: `pickbus health NAME` (exit 0: liveliness token up, ServiceStatus RUNNING).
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
  router:
    <<: *base
    restart: unless-stopped
    environment:
      <<: *env
      PICKBUS_LISTEN: tcp/127.0.0.1:7447
    command: ["pickbus", "router"]
    healthcheck:
      <<: *health
      interval: 5s    # every other service waits for this one
      test: ["CMD", "pickbus", "health", "router", "--timeout", "4"]

  sim:
    <<: *pickbus
    profiles: ["sim"]
    environment:
      <<: *env
      PICKBUS_TEAMS: ${PICKBUS_TEAMS:-blue}
      PICKBUS_SEED: ${PICKBUS_SEED:-0}
      PICKBUS_SPEED: ${PICKBUS_SPEED:-1}
      PICKBUS_PACE: none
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

  camera-blue:           # the real eye-in-hand camera beside the gateway (the sim renders its own)
    <<: *pickbus
    profiles: ["real"]
    environment:
      <<: *env
      PICKBUS_ARM: blue
      PICKBUS_CAMERA_SOURCE: ${PICKBUS_CAMERA_SOURCE:-0}     # a device index, a video file or a stream URL
      PICKBUS_CAMERA_CALIBRATION: ${PICKBUS_CAMERA_CALIBRATION:-/run/pickbus-config/camera.yaml}
    volumes: ["secrets:/run/pickbus-secrets:ro", "${PICKBUS_CONFIG_DIR:-./config}:/run/pickbus-config:ro"]
    command: ["pickbus", "camera"]
    healthcheck:
      <<: *health
      test: ["CMD", "pickbus", "health", "camera-blue", "--timeout", "10"]

  kinematics:
    <<: *pickbus
    command: ["pickbus", "kinematics"]
    healthcheck:
      <<: *health
      test: ["CMD", "pickbus", "health", "kinematics", "--timeout", "10"]

  gripper:
    <<: *pickbus
    environment:
      <<: *env
      PICKBUS_TEAMS: ${PICKBUS_TEAMS:-blue}
    command: ["pickbus", "gripper"]
    healthcheck:
      <<: *health
      test: ["CMD", "pickbus", "health", "gripper", "--timeout", "10"]

  # The match's sim: the same bridge, with the match wiring. Its instance name stays `sim`.
  sim-match:
    <<: *pickbus
    profiles: ["match"]
    environment:
      <<: *env
      PICKBUS_NAME: sim
      PICKBUS_TEAMS: ${PICKBUS_TEAMS:-blue}
      PICKBUS_SEED: ${PICKBUS_SEED:-0}
      PICKBUS_SPEED: ${PICKBUS_SPEED:-max}
      PICKBUS_PACE: perception                 # pacing: each frame waits for the previous one's detections
      # auto: under lockstep the sim renders only the frames perception's clients look at
      PICKBUS_CAMERA_DEMAND: ${PICKBUS_CAMERA_DEMAND:-auto}
      PICKBUS_STATE_DECIMATION: ${PICKBUS_STATE_DECIMATION:-1}   # joint state every N steps (match: 5 under lockstep)
      PICKBUS_LEASE: "strategy-{arm}"          # lease: an arm whose strategy dies stops smoothly
      # start barrier: sim time stays at 0 until these are alive ({arm}: each simulated arm)
      PICKBUS_WAIT_FOR: "kinematics,gripper,referee,perception-{arm},strategy-{arm}"
    command: ["pickbus", "sim"]
    healthcheck:
      <<: *health
      test: ["CMD", "pickbus", "health", "sim", "--timeout", "10"]

  perception-blue:
    <<: *pickbus
    profiles: ["match"]
    command: ["pickbus", "perception", "--arm", "blue"]
    healthcheck:
      <<: *health
      test: ["CMD", "pickbus", "health", "perception-blue", "--timeout", "10"]

  strategy-blue:
    <<: *pickbus
    profiles: ["match"]
    environment:
      <<: *env
      PICKBUS_POLICY: ${PICKBUS_POLICY_BLUE:-predictive}
      PICKBUS_DURATION: ${PICKBUS_DURATION:-240}
    command: ["pickbus", "strategy", "--team", "blue"]
    healthcheck:
      <<: *health
      test: ["CMD", "pickbus", "health", "strategy-blue", "--timeout", "10"]

  perception-red:
    <<: *pickbus
    profiles: ["red"]
    command: ["pickbus", "perception", "--arm", "red"]
    healthcheck:
      <<: *health
      test: ["CMD", "pickbus", "health", "perception-red", "--timeout", "10"]

  strategy-red:
    <<: *pickbus
    profiles: ["red"]
    environment:
      <<: *env
      PICKBUS_POLICY: ${PICKBUS_POLICY_RED:-periodic}
      PICKBUS_DURATION: ${PICKBUS_DURATION:-240}
    command: ["pickbus", "strategy", "--team", "red"]
    healthcheck:
      <<: *health
      test: ["CMD", "pickbus", "health", "strategy-red", "--timeout", "10"]

  referee:
    <<: *pickbus
    profiles: ["match"]
    restart: "no"       # it ends the match: exits 0 a few seconds after the final score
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
    profiles: ["record"]
    # in docker the image's user (uid 10001) writes the files; PICKBUS_RUN_AS=$(id -u):$(id -g) makes
    # them yours (locally they are the launching user's)
    user: ${PICKBUS_RUN_AS:-pickbus}
    environment:
      <<: *env
      PICKBUS_SEED: ${PICKBUS_SEED:-0}
      # a folder: each start writes a new <cell>-<UTC time>.mcap, so a restart never meets its own
      # file (`pickbus match --record` points this elsewhere)
      PICKBUS_RECORD_OUTPUT: /runs/
    volumes: ["${PICKBUS_RUNS:-./runs}:/runs", "secrets:/run/pickbus-secrets:ro"]
    command: ["pickbus", "record"]
    healthcheck:
      <<: *health
      test: ["CMD", "pickbus", "health", "recorder", "--timeout", "10"]

  view:
    <<: *pickbus
    profiles: ["view"]
    command: ["pickbus", "view", "--port", "8765"]
    healthcheck:
      <<: *health
      test: ["CMD", "pickbus", "health", "view", "--timeout", "10"]

  # the secure profile's secrets (one-shot: `docker compose --profile secure run --rm certs`)
  certs:
    <<: *base
    profiles: ["secure"]
    restart: "no"
    volumes: ["secrets:/run/pickbus-secrets"]
    command: ["pickbus", "certs", "--out", "/run/pickbus-secrets"]
    healthcheck:   # a one-shot: nothing waits for it
      <<: *health
      test: ["CMD", "pickbus", "health", "certs", "--timeout", "10"]

volumes:
  secrets:                       # docker keeps the secrets in this volume, never in the checkout;
    x-pickbus-local: ./secrets   # the local launcher in this folder (`pickbus certs`' default --out)
