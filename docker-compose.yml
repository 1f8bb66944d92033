# Multi-machine demo: the official Zenoh router, and recorder + fusion + three UAVs of our image.
# Every service connects to the router by its service name; on several machines replace
# "router" with the router host's address (see README, "Across several machines").
version: "3.8"

x-swarm: &swarm
  image: ${SWARM_IMAGE:-uav-swarm-rss:latest}
  build: .
  depends_on: [router]
  restart: "no"
  environment:
    RUST_LOG: ${RUST_LOG:-warn}

services:
  router:
    image: eclipse/zenoh:${ZENOH_VERSION:-1.10.2}
    command: ["--listen", "tcp/0.0.0.0:7447", "--no-multicast-scouting"]
    ports:
      - "7447:7447"

  recorder:
    <<: *swarm
    command: ["record", "--run-id", "${RUN_ID:-demo}", "--connect", "tcp/router:7447",
              "--publish-truth", "--output", "/runs/${RUN_ID:-demo}.mcap"]
    volumes:
      - ./runs:/runs
    stop_signal: SIGINT

  fusion:
    <<: *swarm
    depends_on: [router, recorder]
    command: ["fusion", "--run-id", "${RUN_ID:-demo}", "--connect", "tcp/router:7447",
              "--expect", "3", "--wait-recorder", "30", "--pace", "${PACE:-0.5}"]

  uav1:
    <<: *swarm
    command: ["uav", "--id", "1", "--run-id", "${RUN_ID:-demo}", "--connect", "tcp/router:7447"]

  uav2:
    <<: *swarm
    command: ["uav", "--id", "2", "--run-id", "${RUN_ID:-demo}", "--connect", "tcp/router:7447"]

  uav3:
    <<: *swarm
    command: ["uav", "--id", "3", "--run-id", "${RUN_ID:-demo}", "--connect", "tcp/router:7447"]
