# The pixel pipeline on a rendered parking-lot scene: video in, activity beliefs out.
#
#   stare run pipelines/virat-synthetic.yaml [--set ingest.source=VIDEO.mp4]
#
# Every node is its own process. The ingest renders a `stare synth` scene directly
# (or plays a file: --set ingest.source=DIR/SYNTH_2_000.mp4) and publishes previews and
# full-resolution frames (shared memory); the tracker turns previews into one StepTracks
# per step; the attention controller picks the windows to look at; the ePTZ cropper cuts
# those windows out of the full frames; the detector (models/svm-synthetic, trained by
# `stare train-detector` on `stare synth --seed 1` clips) turns each window's crops into
# likelihoods; the parsers update the beliefs, which feed the attention controller.
#
#   ingest --preview--> tracker --tracks(t)--> attention, eptz, detector, parser
#   ingest --frames--> eptz --crops(t)--> detector --actions(t)--> parser
#   parser --belief(t)--> attention --attention(t)--> eptz, detector, parser
#   parser --beliefs-done(t)--> tracker (publishes step t + 1: lockstep)
#
# Two parser shards (parser, parser1) split the tracks by id hash; the tracker waits
# for both BeliefsDone markers of a step. Put a shard on another host to add cores.
#
# The run ends when the tracker has published the final step (it is the source).
# The viewer node saves the live view (out/pixels/view.rrd; --without viewer: none).
#
# Lockstep without loss: the ingest publishes step s only after the tracker's step s - 2
# (max_ahead), so at most 4 steps of full frames (60) wait in the cropper for their
# attention decision and none is evicted (max_buffer_frames, frame_queue >= 60): a slow
# loop slows the video down instead of losing crops.
#
# The parser's detector model is the shipped model's confusion matrix measured on
# held-out clips (models/svm-synthetic/confusion.csv; docs/detectors.md).
camera: cam0
source: tracker
nodes:
  - id: ingest
    service: ingest
    parameters:
      source: synth:seed=2,seconds=60,size=1280x720,fps=30
      rate: realtime
      step_frames: 15
      preview_every: 2  # the tracker runs on every 2nd frame (docs/frontend.md)
      preview_quality: 95
      frames: shm
      frames_every: 1
      wait_for: [tracker, eptz, detector, parser, attention, recorder]
      start_timeout: 60.0
      max_ahead: 2
      lossless: [preview]  # for the recorder: reliable, blocking (see the recorder node)
    writes:
      - stare/cam0/preview
      - stare/cam0/frames

  - id: tracker
    service: tracker
    parameters:
      tracking: live
      person_model: ../models/person-windows  # `make person-model` (docs/tracking.md)
      step_frames: ${ingest.step_frames}
      lockstep: true
      parser_shards: 2
    reads:
      - stare/cam0/preview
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

  - id: eptz
    service: eptz
    parameters:
      crop_size: 128x128
      crop_encoding: jpeg
      crop_every: 1
      max_buffer_frames: 64
      frame_queue: 64
      lossless: [crops]  # for the recorder: reliable, blocking (see the recorder node)
    reads:
      - stare/cam0/tracks
      - stare/cam0/attention
      - stare/cam0/frames
    writes:
      - stare/cam0/crops/*

  - id: detector
    service: detector
    parameters:
      model: ../models/svm-synthetic
      step_frames: ${ingest.step_frames}
      crop_every: ${eptz.crop_every}
    reads:
      - stare/cam0/crops/*
      - stare/cam0/attention
      - stare/cam0/tracks
    writes:
      - stare/cam0/actions/*

  - id: parser
    service: parser
    parameters:
      grammars: virat/grammars
      shard: 0/2
      prune: 1.0e-12
      max_states: 64
      confusion_file: ../models/svm-synthetic/confusion.csv
    reads:
      - stare/cam0/tracks
      - stare/cam0/attention
      - stare/cam0/actions/*
    writes:
      - stare/cam0/belief/*
      - stare/cam0/ended
      - stare/cam0/beliefs-done

  - id: parser1
    service: parser
    parameters:
      grammars: virat/grammars
      shard: 1/2
      prune: 1.0e-12
      max_states: 64
      confusion_file: ../models/svm-synthetic/confusion.csv
    reads:
      - stare/cam0/tracks
      - stare/cam0/attention
      - stare/cam0/actions/*
    writes:
      - stare/cam0/belief/*
      - stare/cam0/ended
      - stare/cam0/beliefs-done

  # The live view: plots, boxes, the preview and the attended crops. It saves a .rrd
  # (out/pixels/ at the repository root); watch live instead with
  # --set viewer.save=null --set viewer.serve=true (web viewer on 127.0.0.1:9090),
  # or leave it out with --without viewer. Nothing waits for it (it is optional, as in
  # compose.yaml, where it is the "viewer" profile).
  - id: viewer
    service: viewer
    parameters:
      save: ../out/pixels/view.rrd
    reads:
      - stare/cam0/tracks
      - stare/cam0/attention
      - stare/cam0/belief/*
      - stare/cam0/ended
      - stare/cam0/preview
      - stare/cam0/crops/*

  # Everything but the full frames (83 MB/s of raw pixels): the previews and crops are
  # what a replay feeds the tracker and the detector. Lossless by construction: the
  # ingest and the cropper send previews and crops reliably with blocking congestion
  # control (their `lossless`), and the recorder's queues of them wait for room instead
  # of dropping, so a recorder that falls behind slows the loop down rather than lose
  # any. Every message is numbered by its publisher: should anything be lost all the
  # same (a stall past the lease), the launcher's report says exactly what
  # (docs/operations.md).
  - id: recorder
    service: recorder
    parameters:
      out: ../out/pixels
      instance: recorder-cam0
      keys: [stare/cam0/tracks, stare/cam0/attention, stare/cam0/actions/*,
             stare/cam0/belief/*, stare/cam0/ended, stare/cam0/beliefs-done,
             stare/cam0/preview, stare/cam0/crops/*, "stare/@stats/*/*",
             "stare/@heartbeat/*/*"]
      queue_droppable: 1024
      lossless: [preview, crops, frames]  # frames too, when recorder.keys takes them
    reads:
      - stare/cam0/preview
      - stare/cam0/crops/*
