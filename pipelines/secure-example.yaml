# The attention loop of virat-annotations.yaml with access control: mutual TLS, a
# user and password per node, and an ACL on the router (see docs/deployment.md).
#
#   stare run pipelines/secure-example.yaml --set annotations.annotations=DIR
#
# It expects the certificates and secrets in ../secrets/ (relative to this file; keep
# that directory out of version control); docs/deployment.md shows how to make them. `stare run`
# checks every file before it starts anything, gives the router `--security` this file
# and each node its `--user`, `--password-file` and `--tls-*` flags. Only the password
# *file* is ever named on a command line.
camera: cam0
source: annotations

security:
  tls:  # the router listens on tls/127.0.0.1:PORT; every certificate is from this CA
    root_ca_certificate: ../secrets/ca.pem
    listen_certificate: ../secrets/router.pem   # SAN: the router's address
    listen_private_key: ../secrets/router.key
    connect_certificate: ../secrets/node.pem    # the services' (mTLS)
    connect_private_key: ../secrets/node.key
    enable_mtls: true
  auth:  # Zenoh user/password: the router refuses a session that does not log in
    dictionary_file: ../secrets/users.txt       # `user:password` lines, for the router only
    users:  # node id -> its user and the file holding its password (mode 0600)
      annotations: {user: annotations, password_file: ../secrets/annotations.password}
      attention: {user: attention, password_file: ../secrets/attention.password}
      simdetector: {user: detector, password_file: ../secrets/detector.password}
      parser: {user: parser, password_file: ../secrets/parser.password}
  acl:  # default deny; every name listed here may use the stare keys, except:
    subscribe:  # kind -> the only users that may receive it
      frames: [eptz, detector, recorder]
      crops: [eptz, detector, recorder]
      preview: [eptz, detector, recorder]
    publish:  # kind -> the only users that may publish it
      tracks: [annotations]
      attention: [attention]
      actions: [detector]
      belief: [parser]
      track_ended: [parser]
      beliefs_done: [parser]
    roles: nodes  # each node sends only on its `writes:` keys and its own service's
                  # heartbeat, stats and liveliness keys (only the parser: beliefs)

nodes:
  - id: annotations
    service: annotations
    parameters:
      annotations: ../recordings/synthetic/SYNTH_7_000
      step_frames: 15
      lockstep: true
      parser_shards: 1
      step_timeout: 10.0
    reads: [stare/cam0/beliefs-done]
    writes: [stare/cam0/tracks]

  - id: attention
    service: attention
    parameters: {policy: mmia, budget: 1, min_mi: 0.0, seed: 0}
    reads: [stare/cam0/tracks, stare/cam0/belief/*]
    writes: [stare/cam0/attention]

  - id: simdetector
    service: simdetector
    parameters:
      annotations: ${annotations.annotations}
      step_frames: ${annotations.step_frames}
      seed: 0
      substitution_rate: 0.2
    reads: [stare/cam0/tracks, stare/cam0/attention]
    writes: [stare/cam0/actions/*]

  - id: parser
    service: parser
    parameters:
      grammars: virat/grammars-durations   # learnt durations: make grammars
      shard: 0/1
      prune: 1.0e-12
      confusion: detector
      substitution_rate: 0.2
      observation: report   # the confusion row of each report: the update the MI assumes
    reads: [stare/cam0/tracks, stare/cam0/attention, stare/cam0/actions/*]
    writes: [stare/cam0/belief/*, stare/cam0/ended, stare/cam0/beliefs-done]
