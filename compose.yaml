# The attention loop of pipelines/virat-annotations.yaml as containers: the same nodes
# with the same parameters (tests/test_compose.py keeps the two in step), meeting at a
# Zenoh router from the official image. Recordings are mounted read-only.
#
#   docker compose up --build          # then: docker compose logs -f attention
#
# Paths inside the containers: the project is /app, recordings are /app/recordings.
# The live viewer is optional (`docker compose --profile viewer up`): its web and gRPC
# ports are published on the host's loopback only.
name: stare
# The pipeline file these services mirror (tests/test_compose.py compares the two).
x-pipeline: pipelines/virat-annotations.yaml

x-service: &service
  build: .
  image: stare:latest
  depends_on: [router]
  volumes:
    - ./recordings:/app/recordings:ro
  restart: on-failure

services:
  router:
    image: eclipse/zenoh:1.10.2
    # Explicit endpoint, no multicast scouting and no gossip: services find the router by
    # name on the compose network; its port is exposed to them, not published on the host.
    command: ["--listen", "tcp/0.0.0.0:7447", "--no-multicast-scouting",
              "--cfg=scouting/gossip/enabled:false"]
    expose: ["7447"]

  annotations:
    <<: *service
    restart: "no"  # the source ends with the clip
    command: ["python", "-m", "services.annotations", "--connect", "tcp/router:7447",
              "--annotations", "/app/recordings/synthetic/SYNTH_7_000",
              "--step-frames", "15", "--lockstep", "--parser-shards", "1",
              "--step-timeout", "10.0", "--camera", "cam0"]

  attention:
    <<: *service
    command: ["python", "-m", "services.attention", "--connect", "tcp/router:7447",
              "--policy", "mmia", "--budget", "1", "--min-mi", "0.0", "--seed", "0",
              "--camera", "cam0"]

  simdetector:
    <<: *service
    command: ["python", "-m", "services.simdetector", "--connect", "tcp/router:7447",
              "--annotations", "/app/recordings/synthetic/SYNTH_7_000",
              "--step-frames", "15", "--seed", "0", "--substitution-rate", "0.2",
              "--camera", "cam0"]

  parser:
    <<: *service
    command: ["python", "-m", "services.parser", "--connect", "tcp/router:7447",
              "--grammars", "/app/pipelines/virat/grammars", "--shard", "0/1",
              "--prune", "1e-12", "--confusion", "detector", "--substitution-rate", "0.2",
              "--camera", "cam0"]

  viewer:  # not a pipeline node: an optional observer (profile "viewer")
    <<: *service
    profiles: [viewer]
    command: ["python", "-m", "services.viewer", "--connect", "tcp/router:7447", "--serve",
              "--web-port", "9090", "--grpc-port", "9876", "--camera", "cam0"]
    ports: ["127.0.0.1:9090:9090", "127.0.0.1:9876:9876"]
