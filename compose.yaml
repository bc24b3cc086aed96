# The pixel pipeline of pipelines/virat-synthetic.yaml as containers: the same nodes
# with the same parameters (tests/test_compose.py keeps the two in step), meeting at a
# Zenoh router from the official image. Models are mounted read-only; full frames travel
# in shared memory, so the router, the ingest and the ePTZ cropper share one IPC
# namespace (the router's) and its /dev/shm.
#
#   docker compose up --build                      # then: docker compose logs -f attention
#   docker compose --profile viewer up --build     # plus the live viewer on 127.0.0.1:9090
#
# Paths inside the containers: the project is /app, models are /app/models.
name: stare
# The pipeline file these services mirror (tests/test_compose.py compares the two).
x-pipeline: pipelines/virat-synthetic.yaml

x-service: &service
  build: .
  image: stare:latest
  depends_on: [router]
  restart: on-failure

services:
  router:
    image: eclipse/zenoh:1.10.2
    # Explicit endpoint, no multicast scouting and no gossip: services find the router by
    # name on the compose network; its port is exposed to them, not published on the host.
    command: ["--listen", "tcp/0.0.0.0:7447", "--no-multicast-scouting",
              "--cfg=scouting/gossip/enabled:false"]
    expose: ["7447"]
    ipc: shareable
    shm_size: 512m

  ingest:
    <<: *service
    ipc: "service:router"
    command: ["python", "-m", "stare.services.ingest", "--connect", "tcp/router:7447", "--source", "synth:seed=2,seconds=60,size=1280x720,fps=30", "--rate", "realtime", "--step-frames", "15", "--preview-every", "2", "--preview-quality", "95", "--frames", "shm", "--frames-every", "1", "--wait-for", "tracker", "--wait-for", "eptz", "--wait-for", "detector", "--wait-for", "parser", "--wait-for", "attention", "--wait-for", "recorder", "--start-timeout", "60.0", "--max-ahead", "2", "--lossless", "preview", "--camera", "cam0"]

  tracker:
    <<: *service
    restart: "no"  # the source ends with the stream
    volumes:
      - ./models:/app/models:ro
    command: ["python", "-m", "stare.services.tracker", "--connect", "tcp/router:7447", "--tracking", "live", "--person-model", "/app/models/person-windows", "--step-frames", "15", "--lockstep", "--parser-shards", "2", "--camera", "cam0"]

  attention:
    <<: *service
    command: ["python", "-m", "stare.services.attention", "--connect", "tcp/router:7447", "--policy", "mmia", "--budget", "1", "--min-mi", "0.0", "--seed", "0", "--camera", "cam0"]

  eptz:
    <<: *service
    ipc: "service:router"
    command: ["python", "-m", "stare.services.eptz", "--connect", "tcp/router:7447", "--crop-size", "128x128", "--crop-encoding", "jpeg", "--crop-every", "1", "--max-buffer-frames", "64", "--frame-queue", "64", "--lossless", "crops", "--camera", "cam0"]

  detector:
    <<: *service
    volumes:
      - ./models:/app/models:ro
    command: ["python", "-m", "stare.services.detector", "--connect", "tcp/router:7447", "--model", "/app/models/svm-synthetic", "--step-frames", "15", "--crop-every", "1", "--camera", "cam0"]

  parser:
    <<: *service
    volumes:
      - ./models:/app/models:ro
    command: ["python", "-m", "stare.services.parser", "--connect", "tcp/router:7447", "--grammars", "/app/pipelines/virat/grammars", "--shard", "0/2", "--prune", "1e-12", "--max-states", "64", "--confusion-file", "/app/models/svm-synthetic/confusion.csv", "--camera", "cam0"]

  parser1:
    <<: *service
    volumes:
      - ./models:/app/models:ro
    command: ["python", "-m", "stare.services.parser", "--connect", "tcp/router:7447", "--grammars", "/app/pipelines/virat/grammars", "--shard", "1/2", "--prune", "1e-12", "--max-states", "64", "--confusion-file", "/app/models/svm-synthetic/confusion.csv", "--camera", "cam0"]

  recorder:
    <<: *service
    volumes:
      - ./out:/app/out
    command: ["python", "-m", "stare.services.recorder", "--connect", "tcp/router:7447", "--out", "/app/out/pixels", "--instance", "recorder-cam0", "--keys", "stare/cam0/tracks", "--keys", "stare/cam0/attention", "--keys", "stare/cam0/actions/*", "--keys", "stare/cam0/belief/*", "--keys", "stare/cam0/ended", "--keys", "stare/cam0/beliefs-done", "--keys", "stare/cam0/preview", "--keys", "stare/cam0/crops/*", "--keys", "stare/@stats/*/*", "--keys", "stare/@heartbeat/*/*", "--queue-droppable", "1024", "--lossless", "preview", "--lossless", "crops", "--lossless", "frames", "--camera", "cam0"]

  viewer:  # the pipeline's optional viewer node, serving here (profile "viewer")
    <<: *service
    profiles: [viewer]
    command: ["python", "-m", "stare.services.viewer", "--connect", "tcp/router:7447", "--serve",
              "--web-port", "9090", "--grpc-port", "9876", "--camera", "cam0"]
    ports: ["127.0.0.1:9090:9090", "127.0.0.1:9876:9876"]
