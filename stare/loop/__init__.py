"""The attention loop as plain classes: messages in, messages out, no Zenoh.

The service shells (`stare.services`) and the in-process evaluation
(`stare.evaluation`) drive these the same way. The loop order, track lifetime,
sharding and restart rules are documented in `handlers`.

Modules: `handlers` (annotation source, attention, simulated-detector handlers), `parser`
(one parser shard's beliefs), `base` (errors, sharding, counters), `steps` (per-frame
tracks grouped into steps), `cropper` (the ePTZ crops of the chosen windows),
`crop_detector` (crops to likelihoods with a trained detector), `simdetector` (the
thesis's noisy detector model), `inputs` (clips and grammars, checked).

May import: `stare.schemas` (this is the one library layer that builds wire messages),
`stare.grammar`, `stare.parsing`, `stare.belief`, `stare.attention`, `stare.virat`,
`stare.vision`.
"""
