# `make demo`: the attention loop as separate processes (MMIA, lockstep) on the shipped
# synthetic clip, recorded to MCAP and viewed live into a .rrd file.
#
#   stare run pipelines/demo.yaml [--set recorder.out=DIR --set viewer.save=FILE.rrd]
#
# As pipelines/virat-annotations.yaml, plus the recorder (every message, into
# recorder.out) and the viewer (saving viewer.save); the source waits until both are
# live, so step 0 is recorded and shown. Paths in this file, outputs included, are
# relative to this file (out/demo/ at the repository root, gitignored); paths given
# with --set are relative to the working directory. To use another source later (the
# pixel pipeline), replace the annotations node and keep the rest, or replay a
# recording into it: stare run pipelines/demo.yaml --replay FILE.mcap.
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
      start_timeout: 60.0
      wait_for: [attention, simdetector, parser, recorder, viewer]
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
      max_states: 64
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

  - id: recorder
    service: recorder
    parameters:
      out: ../out/demo
      instance: recorder-cam0
    reads:
      - stare/**

  - id: viewer
    service: viewer
    parameters:
      save: ../out/demo/demo.rrd
    reads:
      - stare/cam0/tracks
      - stare/cam0/attention
      - stare/cam0/belief/*
      - stare/cam0/ended
