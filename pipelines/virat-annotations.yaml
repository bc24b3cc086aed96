# The attention loop on VIRAT annotations with a simulated detector, in lockstep.
#
#   stare run pipelines/virat-annotations.yaml --set annotations.annotations=DIR
#
# Relative paths are relative to this file (in --set: to the working directory).
# The detector reads the same annotation files (its ground truth): `${node.param}` is the
# value of another node's parameter, after the --set overrides. Each node is
# one process (`python -m services.SERVICE` with the parameters as flags); the run ends
# when the source (annotations) has played the clip and exits 0.
#
# The loop, one step t at a time:
#   annotations --tracks(t)--> attention --attention(t)--> simdetector --actions(t)--> parser
#   parser --belief(t)--> attention;  parser --beliefs-done(t)--> annotations (next step)
camera: cam0
source: annotations
nodes:
  - id: annotations
    service: annotations
    parameters:
      annotations: ../recordings/synthetic/SYNTH_7_000
      step_frames: 15
      lockstep: true
      parser_shards: 1
      step_timeout: 10.0
    reads:
      - stare/cam0/beliefs-done
    writes:
      - stare/cam0/tracks

  - id: attention
    service: attention
    parameters:
      policy: mmia
      budget: 1
      min_mi: 0.0
      seed: 0
    reads:
      - stare/cam0/tracks
      - stare/cam0/belief/*
    writes:
      - stare/cam0/attention

  - id: simdetector
    service: simdetector
    parameters:
      annotations: ${annotations.annotations}
      step_frames: ${annotations.step_frames}
      seed: 0
      substitution_rate: 0.2
    reads:
      - stare/cam0/tracks
      - stare/cam0/attention
    writes:
      - stare/cam0/actions/*

  - id: parser
    service: parser
    parameters:
      grammars: virat/grammars-durations   # learnt durations: make grammars
      shard: 0/1
      prune: 1.0e-12
      confusion: detector
      substitution_rate: 0.2
      observation: report   # the confusion row of each report: the update the MI assumes
    reads:
      - stare/cam0/tracks
      - stare/cam0/attention
      - stare/cam0/actions/*
    writes:
      - stare/cam0/belief/*
      - stare/cam0/ended
      - stare/cam0/beliefs-done
